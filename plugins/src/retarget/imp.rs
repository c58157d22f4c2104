//! `retarget` implementation: an in-place BaseTransform around a [`ferncap_retarget::host`]
//! plugin instance.

use std::path::PathBuf;
use std::sync::{Arc, LazyLock, Mutex};

use ferncap_core::state::StateRecord;
use ferncap_retarget::abi::POSE_LEN;
use ferncap_retarget::host::{Error as PluginError, Instance, Plugin};
use gst::glib;
use gst::prelude::*;
use gst::subclass::prelude::*;
use gst_base::subclass::prelude::*;

use crate::common::{self, STATE_CAPS, lock};

static CAT: LazyLock<gst::DebugCategory> = LazyLock::new(|| {
    gst::DebugCategory::new(
        "retarget",
        gst::DebugColorFlags::empty(),
        Some("ferncap retargeting plugin host"),
    )
});

const DEFAULT_CONFIG: &str = "";

#[derive(Debug, Clone, Default)]
struct Settings {
    plugin: Option<PathBuf>,
    config: String,
}

/// What exists between `start()` and `stop()`.
struct State {
    plugin: Arc<Plugin>,
    config: String,
    /// The instance for the current source names (created on the first state).
    instance: Option<Instance>,
    /// Source names of `instance`, in record order.
    names: Vec<String>,
    /// Scratch: the record's weights in order.
    weights: Vec<f32>,
}

#[derive(Default)]
pub struct Retarget {
    settings: Mutex<Settings>,
    state: Mutex<Option<State>>,
    /// Name of the loaded plugin (read-only property), kept after stop.
    plugin_name: Mutex<Option<String>>,
}

#[glib::object_subclass]
impl ObjectSubclass for Retarget {
    const NAME: &'static str = "GstFerncapRetarget";
    type Type = super::Retarget;
    type ParentType = gst_base::BaseTransform;
}

impl ObjectImpl for Retarget {
    fn properties() -> &'static [glib::ParamSpec] {
        static PROPERTIES: LazyLock<Vec<glib::ParamSpec>> = LazyLock::new(|| {
            vec![
                glib::ParamSpecString::builder("plugin")
                    .nick("Plugin library")
                    .blurb(
                        "Path of the retargeting plugin, a shared library exporting the C ABI \
                         ferncap_retarget_v1 (for example libferncap_retarget_arkit.so); \
                         required. Loaded when the element starts: a missing file, a library \
                         without the symbol or of another ABI version fails the start",
                    )
                    .mutable_ready()
                    .build(),
                glib::ParamSpecString::builder("config")
                    .nick("Plugin configuration")
                    .blurb(
                        "Text handed to the plugin when it creates its instance; its syntax is \
                         the plugin's (the ARKit example takes blink-gain=1.1,brow-inner=max). \
                         A configuration the plugin refuses fails the first frame with the \
                         plugin's message",
                    )
                    .default_value(Some(DEFAULT_CONFIG))
                    .mutable_ready()
                    .build(),
                glib::ParamSpecString::builder("plugin-name")
                    .nick("Plugin name")
                    .blurb(
                        "Name the loaded plugin gives itself (read-only; empty until the \
                         element has started)",
                    )
                    .read_only()
                    .build(),
            ]
        });
        PROPERTIES.as_ref()
    }

    fn set_property(&self, _id: usize, value: &glib::Value, pspec: &glib::ParamSpec) {
        let mut settings = lock(&self.settings);
        match pspec.name() {
            "plugin" => {
                settings.plugin = common::path_from_value(value);
                gst::info!(CAT, imp = self, "plugin: {:?}", settings.plugin);
            }
            "config" => {
                settings.config = value
                    .get::<Option<String>>()
                    .expect("type checked upstream")
                    .unwrap_or_default();
                gst::info!(CAT, imp = self, "config: {:?}", settings.config);
            }
            other => {
                gst::warning!(CAT, imp = self, "no writable property {other:?}");
            }
        }
    }

    fn property(&self, _id: usize, pspec: &glib::ParamSpec) -> glib::Value {
        match pspec.name() {
            "plugin" => lock(&self.settings)
                .plugin
                .as_ref()
                .map(|p| p.display().to_string())
                .to_value(),
            "config" => lock(&self.settings).config.to_value(),
            "plugin-name" => lock(&self.plugin_name).clone().to_value(),
            other => {
                gst::warning!(CAT, imp = self, "no readable property {other:?}");
                pspec.default_value().clone()
            }
        }
    }
}

impl GstObjectImpl for Retarget {}

impl ElementImpl for Retarget {
    fn metadata() -> Option<&'static gst::subclass::ElementMetadata> {
        static ELEMENT_METADATA: LazyLock<gst::subclass::ElementMetadata> = LazyLock::new(|| {
            gst::subclass::ElementMetadata::new(
                "ferncap retarget",
                "Filter/Converter",
                "Turns the tracked rig's blend weights into another rig's controls (ARKit-52, \
                 PerfectSync, a studio rig) with a plugin loaded from a shared library (C ABI \
                 ferncap_retarget_v1); the head pose and every other field of the state pass \
                 unchanged",
                "ferncap developers",
            )
        });
        Some(&*ELEMENT_METADATA)
    }

    fn pad_templates() -> &'static [gst::PadTemplate] {
        static PAD_TEMPLATES: LazyLock<Vec<gst::PadTemplate>> = LazyLock::new(|| {
            let caps = gst::Caps::builder(STATE_CAPS).build();
            let mut templates = Vec::new();
            for (name, dir) in [
                ("sink", gst::PadDirection::Sink),
                ("src", gst::PadDirection::Src),
            ] {
                match gst::PadTemplate::new(name, dir, gst::PadPresence::Always, &caps) {
                    Ok(t) => templates.push(t),
                    Err(e) => gst::error!(CAT, "cannot create the {name} pad template: {e}"),
                }
            }
            templates
        });
        PAD_TEMPLATES.as_ref()
    }
}

/// The element error of a plugin that cannot be loaded.
fn load_error(e: &PluginError) -> gst::ErrorMessage {
    let kind = match e {
        PluginError::NotFound(_) => gst::ResourceError::NotFound,
        PluginError::Load(..) => gst::ResourceError::OpenRead,
        _ => gst::ResourceError::Settings,
    };
    gst::error_msg!(kind, ("{}", e))
}

impl Retarget {
    /// The instance for `rec`'s names, created (or re-created when the names changed).
    fn instance_for<'a>(
        &self,
        st: &'a mut State,
        rec: &StateRecord,
    ) -> Result<&'a mut Instance, PluginError> {
        let same = st.instance.is_some()
            && rec.weights.len() == st.names.len()
            && rec.weights.iter().zip(&st.names).all(|((n, _), m)| n == m);
        if !same {
            st.names = rec.names();
            st.instance = None;
            let inst = st.plugin.instantiate(&st.config, &st.names)?;
            gst::info!(
                CAT,
                imp = self,
                "frame {}: plugin {:?} maps {} blendshapes to {} targets",
                rec.frame,
                st.plugin.name(),
                st.names.len(),
                inst.targets().len()
            );
            st.instance = Some(inst);
        }
        st.instance
            .as_mut()
            .ok_or_else(|| PluginError::Input(st.plugin.name().into(), "no instance".into()))
    }

    /// The retargeted record: `rec` with its weights replaced by the plugin's targets.
    fn retarget(&self, mut rec: StateRecord) -> Result<StateRecord, PluginError> {
        let mut guard = lock(&self.state);
        let Some(st) = guard.as_mut() else {
            return Err(PluginError::Input("retarget".into(), "not started".into()));
        };
        let mut weights = std::mem::take(&mut st.weights);
        let inst = self.instance_for(st, &rec)?;
        weights.clear();
        weights.extend(rec.weights.iter().map(|(_, v)| *v));
        let mut pose = [0.0f32; POSE_LEN];
        pose[..4].copy_from_slice(&rec.rotation);
        pose[4..].copy_from_slice(&rec.translation_mm);
        let result = inst.process(&weights, &pose).map(|_| ());
        if result.is_ok() {
            let (names, values) = inst.output();
            rec.weights = names.iter().cloned().zip(values.iter().copied()).collect();
        }
        st.weights = weights;
        result.map(|()| rec)
    }
}

impl BaseTransformImpl for Retarget {
    const MODE: gst_base::subclass::BaseTransformMode =
        gst_base::subclass::BaseTransformMode::AlwaysInPlace;
    const PASSTHROUGH_ON_SAME_CAPS: bool = false;
    const TRANSFORM_IP_ON_PASSTHROUGH: bool = false;

    fn start(&self) -> Result<(), gst::ErrorMessage> {
        let settings = lock(&self.settings).clone();
        let Some(path) = settings.plugin else {
            return Err(gst::error_msg!(
                gst::ResourceError::NotFound,
                ("No plugin: set the plugin property to a ferncap_retarget_v1 shared library")
            ));
        };
        let plugin = Plugin::load(&path).map_err(|e| load_error(&e))?;
        gst::info!(
            CAT,
            imp = self,
            "loaded plugin {:?} from {}",
            plugin.name(),
            path.display()
        );
        *lock(&self.plugin_name) = Some(plugin.name().to_string());
        *lock(&self.state) = Some(State {
            plugin,
            config: settings.config,
            instance: None,
            names: Vec::new(),
            weights: Vec::new(),
        });
        Ok(())
    }

    fn stop(&self) -> Result<(), gst::ErrorMessage> {
        // The instance is destroyed before the library can be unloaded (it holds the plugin).
        *lock(&self.state) = None;
        Ok(())
    }

    fn transform_ip(&self, buf: &mut gst::BufferRef) -> Result<gst::FlowSuccess, gst::FlowError> {
        if buf.size() == 0 && buf.flags().contains(gst::BufferFlags::GAP) {
            gst::trace!(CAT, imp = self, "passing an empty gap buffer");
            return Ok(gst::FlowSuccess::Ok);
        }
        let rec = {
            let map = buf.map_readable().map_err(|_| {
                gst::element_imp_error!(self, gst::CoreError::Failed, ("Failed to map buffer"));
                gst::FlowError::Error
            })?;
            match common::parse_state_buffer(map.as_slice()) {
                Ok(r) => r,
                Err(why) => {
                    let summary = common::summarize_buffer(map.as_slice());
                    gst::element_imp_error!(
                        self,
                        gst::StreamError::Decode,
                        ("Buffer is not a valid face state line: {}", why),
                        ["buffer with PTS {}, {}", buf.pts().display(), summary]
                    );
                    return Err(gst::FlowError::Error);
                }
            }
        };
        let frame = rec.frame;
        match self.retarget(rec) {
            Ok(out) => {
                buf.replace_all_memory(gst::Memory::from_mut_slice(out.to_line().into_bytes()));
                Ok(gst::FlowSuccess::Ok)
            }
            Err(e) => {
                gst::element_imp_error!(
                    self,
                    gst::StreamError::Failed,
                    ("Frame {}: {}", frame, e),
                    ["buffer with PTS {}", buf.pts().display()]
                );
                Err(gst::FlowError::Error)
            }
        }
    }
}
