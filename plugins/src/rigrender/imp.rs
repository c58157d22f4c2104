//! `rigrender` implementation: settings, what is rendered, timestamps and the live clock.

use std::borrow::Cow;
use std::sync::{LazyLock, Mutex};

use ferncap_core::camera::CameraRig;
use ferncap_core::dataset::design::{Design, DesignKind};
use ferncap_core::dataset::performance::{Performance, PerformanceSpec};
use ferncap_core::regress::ShakeRange;
use ferncap_core::render::{Lighting, RenderSettings, Renderer};
use ferncap_core::rig::{DeformedMesh, Rig};
use ferncap_core::state::{FaceState, StateRecord};
use gst::glib;
use gst::prelude::*;
use gst::subclass::prelude::*;
use gst_base::prelude::*;
use gst_base::subclass::base_src::CreateSuccess;
use gst_base::subclass::prelude::*;

use crate::common::{self, RigInfo, VIEWS_FIELD, lock};

static CAT: LazyLock<gst::DebugCategory> = LazyLock::new(|| {
    gst::DebugCategory::new(
        "rigrender",
        gst::DebugColorFlags::empty(),
        Some("ferncap synthetic camera rig"),
    )
});

const DEFAULT_RIG: &str = "default";
const DEFAULT_CAMERAS: &str = "helmet-wide";
const DEFAULT_VIEWPOINTS: u32 = 72;
/// 0: the design's own (10 for lit, 1 otherwise).
const DEFAULT_ILLUMINATIONS: u32 = 0;
/// −1: the design's own (100 for extended, 0 otherwise).
const DEFAULT_COMBINATIONS: i32 = -1;
const DEFAULT_SEED: u64 = 1;
// Core's shake ranges, written nowhere else (tests/defaults.rs checks them).
const DEFAULT_ROTATION_DEG: f64 = ShakeRange::DEFAULT.rotation_deg as f64;
const DEFAULT_LATERAL_MM: f64 = ShakeRange::DEFAULT.lateral_mm as f64;
const DEFAULT_DEPTH_MM: f64 = ShakeRange::DEFAULT.depth_mm as f64;
/// 0: the whole performance.
const DEFAULT_FRAMES: u32 = 0;
const DEFAULT_IS_LIVE: bool = false;
const DEFAULT_FRAMERATE: gst::Fraction = gst::Fraction::from_integer(60);
/// The light of weights mode, as of designs and performances.
const DEFAULT_LIGHT: &str = "studio";
/// Designs append their validation renders by default.
const DEFAULT_VALIDATION: bool = true;
/// The sensor-noise seeds `ferncap eval` renders performances with.
const PERFORMANCE_NOISE_SEED: u64 = 0x5EED_0000;
/// −1: the design's own per-pair appearance variation (lit 0.5, others 0).
const DEFAULT_VARIATION: f64 = -1.0;
/// −1: the design's own share of drawn-light pairs rendering sampled combinations (lit 0.75,
/// others 0).
const DEFAULT_COMBINATION_SHARE: f64 = -1.0;
/// −1: the design's own share of drawn lights mixing two environments (lit 0, others 0).
const DEFAULT_LIGHT_MIX: f64 = -1.0;

#[derive(Debug, Clone)]
struct Settings {
    rig: String,
    cameras: String,
    lights: Option<String>,
    /// design=lit: the light of the first block (unset: studio).
    stage_light: Option<String>,
    design: Option<String>,
    viewpoints: u32,
    illuminations: u32,
    combinations: i32,
    steps: Option<String>,
    seed: u64,
    rotation_deg: f64,
    lateral_mm: f64,
    depth_mm: f64,
    performance: Option<String>,
    frames: u32,
    weights: Option<String>,
    framerate: gst::Fraction,
    /// The framerate was set explicitly (it then overrides a performance's fps).
    framerate_set: bool,
    render_options: Option<String>,
    /// design: append the held-out validation renders.
    validation: bool,
    /// design: per-pair appearance variation strength.
    variation: f64,
    /// design=lit: the share of drawn-light pairs rendering sampled combinations.
    combination_share: f64,
    /// design=lit: the share of drawn lights mixing two environments.
    light_mix: f64,
}

impl Default for Settings {
    fn default() -> Self {
        Settings {
            rig: DEFAULT_RIG.to_string(),
            cameras: DEFAULT_CAMERAS.to_string(),
            lights: None,
            stage_light: None,
            design: None,
            viewpoints: DEFAULT_VIEWPOINTS,
            illuminations: DEFAULT_ILLUMINATIONS,
            combinations: DEFAULT_COMBINATIONS,
            steps: None,
            seed: DEFAULT_SEED,
            rotation_deg: DEFAULT_ROTATION_DEG,
            lateral_mm: DEFAULT_LATERAL_MM,
            depth_mm: DEFAULT_DEPTH_MM,
            performance: None,
            frames: DEFAULT_FRAMES,
            weights: None,
            framerate: DEFAULT_FRAMERATE,
            framerate_set: false,
            render_options: None,
            validation: DEFAULT_VALIDATION,
            variation: DEFAULT_VARIATION,
            combination_share: DEFAULT_COMBINATION_SHARE,
            light_mix: DEFAULT_LIGHT_MIX,
        }
    }
}

/// What is rendered.
enum Source {
    /// A design's pairs, each with its illumination index.
    Design {
        pairs: Vec<(FaceState, usize)>,
        lightings: Vec<Lighting>,
        /// The design: its seed and each pair's appearance variation.
        design: Box<Design>,
        /// Held-out validation states, rendered after the pairs: under the first lighting,
        /// and for a design with drawn lights a second time under those in turn
        /// (`ferncap_core::dataset::design::validation_lighting`; see
        /// `ferncap_core::regress::observe`).
        validation: Vec<FaceState>,
    },
    Performance {
        perf: Performance,
        lighting: Lighting,
    },
    /// A fixed pose; the mesh in [`Started::mesh`] is deformed once, at start.
    Weights {
        state: FaceState,
        lighting: Lighting,
        seed: u64,
    },
}

impl Source {
    /// Frames in the stream; `None` when unbounded.
    fn len(&self) -> Option<u64> {
        match self {
            Source::Design {
                pairs, validation, ..
            } => Some((pairs.len() + validation.len()) as u64),
            Source::Performance { perf, .. } => Some(perf.len() as u64),
            Source::Weights { .. } => None,
        }
    }
}

/// What is rendered, and through what.
struct Scene {
    rig: Rig,
    cams: CameraRig,
    names: Vec<String>,
    source: Source,
}

impl Scene {
    /// The true state of frame `i`, the light it is rendered under and its noise seed;
    /// `None` past the end of the stream.
    fn frame(&self, i: u64) -> Option<(Cow<'_, FaceState>, &Lighting, u64)> {
        let k = usize::try_from(i).ok()?;
        match &self.source {
            Source::Design {
                pairs,
                lightings,
                design,
                validation,
                ..
            } => {
                if let Some(v) = k.checked_sub(pairs.len()) {
                    // As `render_validation_set` renders validation state v.
                    let state = validation.get(v)?;
                    let noise = ferncap_core::dataset::design::validation_seed(design.seed, v);
                    let li = ferncap_core::dataset::design::validation_lighting(
                        v,
                        validation.len(),
                        lightings.len(),
                    );
                    return Some((Cow::Borrowed(state), lightings.get(li)?, noise));
                }
                let (state, li) = pairs.get(k)?;
                // As `render_training_set` seeds the sensor noise of pair k.
                let noise = ferncap_core::dataset::design::training_seed(design.seed, k);
                Some((Cow::Borrowed(state), lightings.get(*li)?, noise))
            }
            Source::Performance { perf, lighting } => {
                if k >= perf.len() {
                    return None;
                }
                // As `ferncap eval` seeds the sensor noise of frame k.
                let noise = PERFORMANCE_NOISE_SEED.wrapping_add(i.wrapping_mul(7));
                Some((Cow::Owned(perf.state(k)), lighting, noise))
            }
            Source::Weights {
                state,
                lighting,
                seed,
            } => {
                let noise = seed.wrapping_mul(7919).wrapping_add(i.wrapping_mul(31));
                Some((Cow::Borrowed(state), lighting, noise))
            }
        }
    }
}

impl Scene {
    /// What frame `i`'s truth meta says of it: a held-out validation render of a design, or
    /// a training pair under a drawn light.
    fn truth_flags(&self, i: u64) -> common::TruthFlags {
        match &self.source {
            Source::Design { pairs, .. } => common::TruthFlags {
                validation: i >= pairs.len() as u64,
                drawn_light: usize::try_from(i)
                    .ok()
                    .and_then(|i| pairs.get(i))
                    .is_some_and(|p| p.1 != 0),
            },
            _ => common::TruthFlags::default(),
        }
    }
}

/// The renderer and its buffers, reused from frame to frame.
struct Work {
    renderer: Renderer,
    mesh: DeformedMesh,
    settings: RenderSettings,
    /// Tightly packed frame, used only when the output rows are padded.
    scratch: Vec<u8>,
}

/// Everything that exists between `start()` and `stop()`.
struct Started {
    scene: Scene,
    work: Work,
    /// Sent (stored as a sticky event) before the first buffer.
    rig_event: Option<gst::Event>,
    info: gst_video::VideoInfo,
    fps: gst::Fraction,
    /// Size of one view.
    width: usize,
    height: usize,
    views: usize,
    /// Index of the next frame.
    next: u64,
    /// Live: running time of frame 0's slot.
    live_start: Option<gst::ClockTime>,
    skipped: u64,
}

impl Started {
    /// Time of frame `i` from the start of the stream.
    fn frame_time(&self, i: u64) -> gst::ClockTime {
        let num = self.fps.numer().max(1) as u128;
        let den = self.fps.denom().max(1) as u128;
        let ns = i as u128 * 1_000_000_000u128 * den / num;
        gst::ClockTime::from_nseconds(u64::try_from(ns).unwrap_or(u64::MAX))
    }

    /// Index of the frame whose slot contains `elapsed` (time since frame 0's slot began).
    fn slot_of(&self, elapsed: gst::ClockTime) -> u64 {
        let num = self.fps.numer().max(1) as u128;
        let den = self.fps.denom().max(1) as u128;
        let i = elapsed.nseconds() as u128 * num / (1_000_000_000u128 * den);
        u64::try_from(i).unwrap_or(u64::MAX)
    }

    /// Renders frame `i` into `out` (a GRAY8 frame laid out as `info`) and returns its true
    /// state; `None` past the end of the stream.
    fn render(&mut self, i: u64, out: &mut [u8]) -> Option<FaceState> {
        let (state, lighting, noise) = self.scene.frame(i)?;
        let scene = &self.scene;
        let work = &mut self.work;
        if !matches!(scene.source, Source::Weights { .. }) {
            scene.rig.deform(&state.weights, &mut work.mesh);
        }
        let (w, h, views) = (self.width, self.height, self.views);
        let tight = w * h * views;
        let stride = usize::try_from(self.info.stride()[0]).unwrap_or(w);
        let pose = state.pose();
        // A design's training pair k: its own appearance, as `render_training_set` draws it.
        let settings = match &scene.source {
            Source::Design { design, pairs, .. } if (i as usize) < pairs.len() => {
                design.pair_settings(&work.settings, i as usize, pairs[i as usize].1)
            }
            _ => work.settings,
        };
        let target: &mut [u8] = if stride == w {
            &mut out[..tight]
        } else {
            work.scratch.resize(tight, 0);
            &mut work.scratch
        };
        work.renderer.render(
            &scene.rig,
            &work.mesh,
            &pose,
            &scene.cams,
            lighting,
            &settings,
            noise,
            target,
        );
        if stride != w {
            for (dst, src) in out.chunks_mut(stride).zip(work.scratch.chunks(w)) {
                dst[..w].copy_from_slice(src);
            }
        }
        Some(state.into_owned())
    }

    fn is_design(&self) -> bool {
        matches!(self.scene.source, Source::Design { .. })
    }
}

/// Lets `unlock()` cancel a live clock wait.
#[derive(Default)]
struct ClockWait {
    clock_id: Option<gst::SingleShotClockId>,
    flushing: bool,
}

#[derive(Default)]
pub struct RigRender {
    settings: Mutex<Settings>,
    state: Mutex<Option<Started>>,
    /// The output caps, fixed at start (kept apart from `state`, which rendering holds).
    caps: Mutex<Option<gst::Caps>>,
    clock_wait: Mutex<ClockWait>,
}

#[glib::object_subclass]
impl ObjectSubclass for RigRender {
    const NAME: &'static str = "GstFerncapRigRender";
    type Type = super::RigRender;
    type ParentType = gst_base::PushSrc;
}

impl ObjectImpl for RigRender {
    fn properties() -> &'static [glib::ParamSpec] {
        static PROPERTIES: LazyLock<Vec<glib::ParamSpec>> = LazyLock::new(|| {
            vec![
                glib::ParamSpecString::builder("rig")
                    .nick("Rig")
                    .blurb(
                        "Blendshape rig to render: default (the built-in actor) or a glTF 2.0 \
                         file (.glb/.gltf) with blendshapes; loaded at start",
                    )
                    .default_value(Some(DEFAULT_RIG))
                    .mutable_ready()
                    .build(),
                glib::ParamSpecString::builder("cameras")
                    .nick("Camera rig")
                    .blurb(
                        "Camera rig: a preset (mono-front, helmet-narrow, helmet-wide, \
                         helmet-oblique, static-stereo), a camera-rig JSON file, or \
                         comma-separated OpenCV calibration files; views are stacked top to \
                         bottom in camera order",
                    )
                    .default_value(Some(DEFAULT_CAMERAS))
                    .mutable_ready()
                    .build(),
                glib::ParamSpecString::builder("lights")
                    .nick("Lights")
                    .blurb(
                        "Illumination: a preset (studio, flat, overhead, side-left, side-right, \
                         dim) or an .exr/.hdr light probe; with design=lit, a comma-separated \
                         pool of environments to draw the illuminations from. Unset: the \
                         design's or the performance's own light (studio; lit: the stage \
                         light studio and a pool of the presets and the shared light probes)",
                    )
                    .mutable_ready()
                    .build(),
                glib::ParamSpecString::builder("stage-light")
                    .nick("Stage light")
                    .blurb(
                        "design=lit: the light the first block of expressions is rendered \
                         under, unrotated (the stage's own light: a preset or an .exr/.hdr \
                         light probe); the other blocks draw from `lights`. Unset: studio. \
                         Other modes take their one light from `lights`",
                    )
                    .mutable_ready()
                    .build(),
                glib::ParamSpecString::builder("render-options")
                    .nick("Render options")
                    .blurb(
                        "What real capture adds to the renderer, key=value items separated by \
                         commas, all off when unset: specular=F0 and roughness=R (a GGX lobe), \
                         subsurface=DEG, albedo-gain, albedo-contrast, occluder=hand|microphone|\
                         hair and occluder-scale, defocus=PX (disc radius), motion=PX and \
                         motion-angle=DEG, vignetting=FRACTION (corner loss), gamma (response), \
                         jpeg=QUALITY, and the sensor's exposure, gain, noise (DN), blur (px) \
                         and background (see the README)",
                    )
                    .mutable_ready()
                    .build(),
                glib::ParamSpecString::builder("design")
                    .nick("Training-set design")
                    .blurb(
                        "Render the pairs of a training-set design, then end the stream: basic \
                         (neutral, every blendshape at weight 1, and viewpoints sampled shake \
                         transforms, one light), lit (the same under several illuminations) or \
                         extended (basic plus sampled blendshape combinations). Exactly one of \
                         design, performance and weights must be set",
                    )
                    .mutable_ready()
                    .build(),
                glib::ParamSpecUInt::builder("viewpoints")
                    .nick("Viewpoints")
                    .blurb(
                        "design: NV, the number of pairs at sampled rig transforms (camera \
                         shake within the shake ranges), cycling through the expressions",
                    )
                    .maximum(1_000_000)
                    .default_value(DEFAULT_VIEWPOINTS)
                    .mutable_ready()
                    .build(),
                glib::ParamSpecUInt::builder("illuminations")
                    .nick("Illuminations")
                    .blurb(
                        "design=lit: NI, the number of blocks every expression is rendered \
                         in: the first under the stage light, each of the others with a light \
                         of its own drawn from the pool per pair (0: the design's default, 14; \
                         basic and extended have one)",
                    )
                    .maximum(10_000)
                    .default_value(DEFAULT_ILLUMINATIONS)
                    .mutable_ready()
                    .build(),
                glib::ParamSpecInt::builder("combinations")
                    .nick("Combinations")
                    .blurb(
                        "design=extended: NC, the number of sampled combinations of 2 to 4 \
                         blendshapes added to the expressions (-1: the design's default, 100)",
                    )
                    .minimum(-1)
                    .maximum(1_000_000)
                    .default_value(DEFAULT_COMBINATIONS)
                    .mutable_ready()
                    .build(),
                glib::ParamSpecString::builder("steps")
                    .nick("Stepped weights")
                    .blurb(
                        "design: extra expressions stepping single weights, name:steps,… \
                         (jawOpen:4 adds jawOpen at 0.25, 0.5 and 0.75; *: every blendshape; \
                         none: the extremes only); unset: the designs' default, *:2",
                    )
                    .mutable_ready()
                    .build(),
                glib::ParamSpecBoolean::builder("validation")
                    .nick("Validation renders")
                    .blurb(
                        "design: after the training pairs, render held-out validation frames \
                         (every blendshape alone at 0.5 and 1, two neutral faces, with new \
                         noise), flagged in their truth meta; ferntrain measures each \
                         blendshape's observability on them",
                    )
                    .default_value(DEFAULT_VALIDATION)
                    .mutable_ready()
                    .build(),
                glib::ParamSpecDouble::builder("variation")
                    .nick("Appearance variation")
                    .blurb(
                        "design: per-pair appearance variation strength, 0–1 (as ferncap train \
                         --variation): every training pair rendered with its own exposure, \
                         camera response, skin (albedo, specular, subsurface), blur, noise, \
                         JPEG and occluder, drawn from the seed; 0 renders \
                         every pair with render-options alone; -1: the design's own (lit 0.5, \
                         basic and extended 0)",
                    )
                    .minimum(-1.0)
                    .maximum(1.0)
                    .default_value(DEFAULT_VARIATION)
                    .mutable_ready()
                    .build(),
                glib::ParamSpecDouble::builder("combination-share")
                    .nick("Combination share")
                    .blurb(
                        "design=lit: the share, 0–1, of the pairs under drawn lights (blocks 2 \
                         to NI) whose expression is a sampled combination of 2 to 4 \
                         blendshapes at 1/4, 1/2, 3/4 or 1 instead of the block's own (as \
                         ferncap train --combination-share); 0: every block repeats the \
                         expressions; -1: the design's own (lit 0.75)",
                    )
                    .minimum(-1.0)
                    .maximum(1.0)
                    .default_value(DEFAULT_COMBINATION_SHARE)
                    .mutable_ready()
                    .build(),
                glib::ParamSpecDouble::builder("light-mix")
                    .nick("Light mix")
                    .blurb(
                        "design=lit: the share, 0–1, of the drawn lights that mix two \
                         environments of the pool, each under its own random rotation, \
                         weighted w and 1 − w with w in [0.3, 0.7], instead of one: a stage \
                         lit from several sides at once (as ferncap train --light-mix); -1: \
                         the design's own",
                    )
                    .minimum(-1.0)
                    .maximum(1.0)
                    .default_value(DEFAULT_LIGHT_MIX)
                    .mutable_ready()
                    .build(),
                glib::ParamSpecUInt64::builder("seed")
                    .nick("Seed")
                    .blurb(
                        "Seed of the design's sampled transforms, illuminations and \
                         combinations and of its sensor noise (as ferncap train --seed), and \
                         of the sensor noise in weights mode",
                    )
                    .default_value(DEFAULT_SEED)
                    .mutable_ready()
                    .build(),
                glib::ParamSpecDouble::builder("rotation-deg")
                    .nick("Rotation shake range")
                    .blurb(
                        "Rotation shake range, ± degrees about each axis: of the design's \
                         sampled transforms, and of a generated performance (which shakes \
                         within 70 % of it); sent downstream in the ferncap-rig event",
                    )
                    .minimum(0.0)
                    .maximum(45.0)
                    .default_value(DEFAULT_ROTATION_DEG)
                    .mutable_ready()
                    .build(),
                glib::ParamSpecDouble::builder("lateral-mm")
                    .nick("Lateral shake range")
                    .blurb(
                        "Lateral translation shake range, ± mm, across the rig's depth axis \
                         (design transforms and generated performances)",
                    )
                    .minimum(0.0)
                    .maximum(100.0)
                    .default_value(DEFAULT_LATERAL_MM)
                    .mutable_ready()
                    .build(),
                glib::ParamSpecDouble::builder("depth-mm")
                    .nick("Depth shake range")
                    .blurb(
                        "Depth translation range, ± mm, along the camera rig's mean viewing \
                         direction (design transforms and generated performances)",
                    )
                    .minimum(0.0)
                    .maximum(100.0)
                    .default_value(DEFAULT_DEPTH_MM)
                    .mutable_ready()
                    .build(),
                glib::ParamSpecString::builder("performance")
                    .nick("Performance")
                    .blurb(
                        "Render a test performance, then end the stream: a performance JSON \
                         file, seed=N (random sparse expressions with camera shake, 830 \
                         frames at 60 fps) or depth=N (the head moving along the rig's depth \
                         axis). Exactly one of design, performance and weights must be set",
                    )
                    .mutable_ready()
                    .build(),
                glib::ParamSpecUInt::builder("frames")
                    .nick("Performance frames")
                    .blurb(
                        "performance: the number of frames (a generated performance is \
                         generated that long, as ferncap eval --frames; a file is cut to it); \
                         0: the whole performance",
                    )
                    .default_value(DEFAULT_FRAMES)
                    .mutable_ready()
                    .build(),
                glib::ParamSpecString::builder("weights")
                    .nick("Fixed pose")
                    .blurb(
                        "Render a fixed pose at the identity rig transform until num-buffers: \
                         blend weights name=value,… (unnamed weights are 0; neutral for all \
                         zero). Exactly one of design, performance and weights must be set",
                    )
                    .mutable_ready()
                    .build(),
                glib::ParamSpecBoolean::builder("is-live")
                    .nick("Live")
                    .blurb(
                        "Act as a live stage camera rig: stamp frames with the running time of \
                         their slot at the frame rate and push them at its end, skipping the \
                         frames of a performance or pose that could not be rendered in time; \
                         otherwise render as fast as downstream takes frames",
                    )
                    .default_value(DEFAULT_IS_LIVE)
                    .mutable_ready()
                    .build(),
                gst::ParamSpecFraction::builder("framerate")
                    .nick("Frame rate")
                    .blurb(
                        "Frame rate of the output: the PTS spacing, and the pace when live. A \
                         performance plays at its own fps unless this is set",
                    )
                    .minimum(gst::Fraction::new(1, 1000))
                    .maximum(gst::Fraction::new(10_000, 1))
                    .default_value(DEFAULT_FRAMERATE)
                    .mutable_ready()
                    .build(),
            ]
        });
        PROPERTIES.as_ref()
    }

    fn set_property(&self, _id: usize, value: &glib::Value, pspec: &glib::ParamSpec) {
        // The values are type-checked by GObject before they reach here.
        let string = || {
            value
                .get::<Option<String>>()
                .ok()
                .flatten()
                .filter(|s| !s.trim().is_empty())
        };
        if pspec.name() == "is-live" {
            let live = value.get().unwrap_or(DEFAULT_IS_LIVE);
            self.obj().set_live(live);
            gst::info!(CAT, imp = self, "is-live: {live}");
            return;
        }
        let mut s = lock(&self.settings);
        match pspec.name() {
            "rig" => s.rig = string().unwrap_or_else(|| DEFAULT_RIG.to_string()),
            "cameras" => s.cameras = string().unwrap_or_else(|| DEFAULT_CAMERAS.to_string()),
            "lights" => s.lights = string(),
            "stage-light" => s.stage_light = string(),
            "render-options" => s.render_options = string(),
            "design" => s.design = string(),
            "viewpoints" => s.viewpoints = value.get().unwrap_or(DEFAULT_VIEWPOINTS),
            "illuminations" => s.illuminations = value.get().unwrap_or(DEFAULT_ILLUMINATIONS),
            "combinations" => s.combinations = value.get().unwrap_or(DEFAULT_COMBINATIONS),
            "steps" => s.steps = string(),
            "seed" => s.seed = value.get().unwrap_or(DEFAULT_SEED),
            "validation" => s.validation = value.get().expect("type checked upstream"),
            "variation" => s.variation = value.get().expect("type checked upstream"),
            "combination-share" => {
                s.combination_share = value.get().expect("type checked upstream")
            }
            "light-mix" => s.light_mix = value.get().expect("type checked upstream"),
            "rotation-deg" => s.rotation_deg = value.get().unwrap_or(DEFAULT_ROTATION_DEG),
            "lateral-mm" => s.lateral_mm = value.get().unwrap_or(DEFAULT_LATERAL_MM),
            "depth-mm" => s.depth_mm = value.get().unwrap_or(DEFAULT_DEPTH_MM),
            "performance" => s.performance = string(),
            "frames" => s.frames = value.get().unwrap_or(DEFAULT_FRAMES),
            "weights" => s.weights = string(),
            "framerate" => {
                s.framerate = value.get().unwrap_or(DEFAULT_FRAMERATE);
                s.framerate_set = true;
            }
            other => {
                gst::warning!(CAT, imp = self, "no writable property {other:?}");
                return;
            }
        }
        gst::info!(CAT, imp = self, "{}: {:?}", pspec.name(), value);
    }

    fn property(&self, _id: usize, pspec: &glib::ParamSpec) -> glib::Value {
        if pspec.name() == "is-live" {
            return self.obj().is_live().to_value();
        }
        let s = lock(&self.settings);
        match pspec.name() {
            "rig" => s.rig.to_value(),
            "cameras" => s.cameras.to_value(),
            "lights" => s.lights.to_value(),
            "stage-light" => s.stage_light.to_value(),
            "render-options" => s.render_options.to_value(),
            "design" => s.design.to_value(),
            "viewpoints" => s.viewpoints.to_value(),
            "illuminations" => s.illuminations.to_value(),
            "combinations" => s.combinations.to_value(),
            "steps" => s.steps.to_value(),
            "seed" => s.seed.to_value(),
            "validation" => s.validation.to_value(),
            "variation" => s.variation.to_value(),
            "combination-share" => s.combination_share.to_value(),
            "light-mix" => s.light_mix.to_value(),
            "rotation-deg" => s.rotation_deg.to_value(),
            "lateral-mm" => s.lateral_mm.to_value(),
            "depth-mm" => s.depth_mm.to_value(),
            "performance" => s.performance.to_value(),
            "frames" => s.frames.to_value(),
            "weights" => s.weights.to_value(),
            "framerate" => s.framerate.to_value(),
            other => {
                gst::warning!(CAT, imp = self, "no readable property {other:?}");
                pspec.default_value().clone()
            }
        }
    }

    fn constructed(&self) {
        self.parent_constructed();
        let obj = self.obj();
        obj.set_live(DEFAULT_IS_LIVE);
        obj.set_format(gst::Format::Time);
    }
}

impl GstObjectImpl for RigRender {}

impl ElementImpl for RigRender {
    fn metadata() -> Option<&'static gst::subclass::ElementMetadata> {
        static ELEMENT_METADATA: LazyLock<gst::subclass::ElementMetadata> = LazyLock::new(|| {
            gst::subclass::ElementMetadata::new(
                "ferncap synthetic camera rig",
                "Source/Video",
                "Renders an actor's blendshape rig through a calibrated camera rig into \
                 stacked multi-view GRAY8 frames carrying their true face state: a \
                 training-set design (for ferntrain), a test performance, or a fixed pose; \
                 as fast as possible or live at the frame rate",
                "ferncap developers",
            )
        });
        Some(&*ELEMENT_METADATA)
    }

    fn pad_templates() -> &'static [gst::PadTemplate] {
        static PAD_TEMPLATES: LazyLock<Vec<gst::PadTemplate>> = LazyLock::new(|| {
            match gst::PadTemplate::new(
                "src",
                gst::PadDirection::Src,
                gst::PadPresence::Always,
                &common::gray8_caps(),
            ) {
                Ok(t) => vec![t],
                Err(e) => {
                    gst::error!(CAT, "cannot create the src pad template: {e}");
                    Vec::new()
                }
            }
        });
        PAD_TEMPLATES.as_ref()
    }
}

/// A state-change error for bad settings.
fn settings_error(msg: String) -> gst::ErrorMessage {
    gst::error_msg!(gst::ResourceError::Settings, ("{}", msg))
}

/// A state-change error for a core error, as a file or settings problem.
fn core_error(what: &str, e: ferncap_core::Error) -> gst::ErrorMessage {
    match e {
        ferncap_core::Error::Io { .. } => {
            gst::error_msg!(gst::ResourceError::OpenRead, ("{}: {}", what, e))
        }
        e => gst::error_msg!(gst::ResourceError::Settings, ("{}: {}", what, e)),
    }
}

/// A frame rate from a performance's fps.
fn fps_fraction(fps: f32) -> Option<gst::Fraction> {
    let rounded = fps.round();
    if (fps - rounded).abs() < 1e-4 && rounded >= 1.0 {
        return Some(gst::Fraction::new(rounded as i32, 1));
    }
    // NTSC-style rates: 29.97 = 30000/1001
    let ntsc = fps * 1001.0 / 1000.0;
    if (ntsc - ntsc.round()).abs() < 1e-3 {
        return Some(gst::Fraction::new(ntsc.round() as i32 * 1000, 1001));
    }
    gst::Fraction::approximate_f32(fps)
}

/// The `lights` property as a list (empty when unset).
fn light_list(lights: &Option<String>) -> Vec<String> {
    lights
        .as_deref()
        .unwrap_or("")
        .split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .map(String::from)
        .collect()
}

/// One light for modes that render under one: the `lights` property or `fallback`.
fn single_light(lights: &Option<String>, fallback: &str) -> Result<Lighting, gst::ErrorMessage> {
    let list = light_list(lights);
    if list.len() > 1 {
        return Err(settings_error(format!(
            "lights: {} environments are given, but only design=lit renders under several; \
             give one preset or probe",
            list.len()
        )));
    }
    let spec = list.first().map(String::as_str).unwrap_or(fallback);
    Lighting::load(spec).map_err(|e| core_error("lights", e))
}

/// The stacked GRAY8 output of `cams` at `fps`: its caps and video info.
fn output_caps(
    cams: &CameraRig,
    fps: gst::Fraction,
) -> Result<(gst::Caps, gst_video::VideoInfo), gst::ErrorMessage> {
    let (w, h) = cams.view_size();
    let views = cams.len();
    let too_big = || {
        settings_error(format!(
            "cameras: {views} views of {w}×{h} make a frame too large to stack"
        ))
    };
    let width = i32::try_from(w).map_err(|_| too_big())?;
    let height = u32::try_from(views)
        .ok()
        .and_then(|v| v.checked_mul(h))
        .and_then(|v| i32::try_from(v).ok())
        .ok_or_else(too_big)?;
    let views_i = i32::try_from(views).map_err(|_| too_big())?;
    let caps = gst::Caps::builder("video/x-raw")
        .field("format", "GRAY8")
        .field("width", width)
        .field("height", height)
        .field("framerate", fps)
        .field("pixel-aspect-ratio", gst::Fraction::new(1, 1))
        .field(VIEWS_FIELD, views_i)
        .build();
    let info = gst_video::VideoInfo::from_caps(&caps)
        .map_err(|e| settings_error(format!("cannot describe the output caps {caps}: {e}")))?;
    Ok((caps, info))
}

impl RigRender {
    /// Loads everything `settings` names and builds what is rendered: the chosen source
    /// ([`Self::chosen_source`]), the rig and cameras, what is rendered
    /// ([`Self::design_source`], [`Self::performance_source`] or [`Self::weights_source`]),
    /// the output caps ([`output_caps`]) and the rig event.
    fn prepare(&self, s: &Settings) -> Result<Started, gst::ErrorMessage> {
        let source_desc = Self::chosen_source(s)?;

        let render_settings: RenderSettings = s
            .render_options
            .as_deref()
            .unwrap_or("")
            .parse()
            .map_err(|e| core_error("render-options", e))?;
        let rig = Rig::load(&s.rig).map_err(|e| core_error("rig", e))?;
        let cams =
            CameraRig::load(&s.cameras, rig.face_center()).map_err(|e| core_error("cameras", e))?;
        cams.validate().map_err(|e| core_error("cameras", e))?;
        let names = rig.blendshape_names();
        let shake = ShakeRange {
            rotation_deg: s.rotation_deg as f32,
            lateral_mm: s.lateral_mm as f32,
            depth_mm: s.depth_mm as f32,
        };
        let mut mesh = DeformedMesh::default();
        let mut fps = s.framerate;

        let source = if let Some(kind_name) = &s.design {
            self.design_source(s, kind_name, &rig, &cams, shake)?
        } else if let Some(spec) = &s.performance {
            self.performance_source(s, spec, &names, &cams, shake, &mut fps)?
        } else {
            Self::weights_source(s, &rig, &mut mesh)?
        };

        let (w, h) = cams.view_size();
        let views = cams.len();
        let (caps, info) = output_caps(&cams, fps)?;

        let frames = source.len();
        let event = RigInfo {
            rig: s.rig.clone(),
            // Compact JSON: the event shows in logs and in gst-launch -v.
            cameras: serde_json::to_string(&cams).unwrap_or_else(|_| cams.to_json()),
            blendshapes: names.clone(),
            shake,
            source: source_desc,
            frames: frames.or_else(|| {
                u64::try_from(self.obj().num_buffers())
                    .ok()
                    .filter(|&n| n > 0)
            }),
        }
        .to_event();

        gst::info!(
            CAT,
            imp = self,
            "rendering {} ({} blendshapes) through {} ({} views of {}×{}) at {}: {}",
            rig.name(),
            names.len(),
            cams.name,
            views,
            w,
            h,
            fps,
            match frames {
                Some(n) => format!("{n} frames"),
                None => "until num-buffers".to_string(),
            }
        );
        *lock(&self.caps) = Some(caps);
        Ok(Started {
            scene: Scene {
                rig,
                cams,
                names,
                source,
            },
            work: Work {
                renderer: Renderer::new(),
                mesh,
                settings: render_settings,
                scratch: Vec::new(),
            },
            rig_event: Some(event),
            info,
            fps,
            width: w as usize,
            height: h as usize,
            views,
            next: 0,
            live_start: None,
            skipped: 0,
        })
    }

    /// The one source the properties choose, as `key=value` (for the rig event): exactly one
    /// of design, performance and weights must be set.
    fn chosen_source(s: &Settings) -> Result<String, gst::ErrorMessage> {
        let modes: Vec<String> = [
            ("design", &s.design),
            ("performance", &s.performance),
            ("weights", &s.weights),
        ]
        .iter()
        .filter_map(|(k, v)| v.as_ref().map(|v| format!("{k}={v}")))
        .collect();
        if modes.is_empty() {
            return Err(settings_error(
                "rigrender needs one of design, performance or weights: design=basic renders \
                 a training set, performance=seed=1 a test performance, weights=jawOpen=0.5 a \
                 fixed pose"
                    .into(),
            ));
        }
        if modes.len() > 1 {
            return Err(settings_error(format!(
                "rigrender renders one thing at a time, but {} are all set: set only one of \
                 design, performance and weights",
                modes.join(" and ")
            )));
        }
        Ok(modes.join(""))
    }

    /// `design=KIND`: the training pairs and lightings of the design the properties describe,
    /// and (unless `validation=false`) the held-out validation states.
    fn design_source(
        &self,
        s: &Settings,
        kind_name: &str,
        rig: &Rig,
        cams: &CameraRig,
        shake: ShakeRange,
    ) -> Result<Source, gst::ErrorMessage> {
        let names = rig.blendshape_names();
        let kind: DesignKind = kind_name
            .trim()
            .parse()
            .map_err(|e| core_error("design", e))?;
        let mut d = Design::new(kind);
        d.viewpoints = s.viewpoints as usize;
        if s.illuminations > 0 {
            d.illuminations = s.illuminations as usize;
        }
        if s.combinations >= 0 {
            d.combinations = s.combinations as usize;
        }
        if let Some(steps) = &s.steps {
            d.steps = ferncap_core::dataset::design::parse_steps(steps)
                .map_err(|e| settings_error(e.to_string()))?;
        }
        d.rotation_deg = shake.rotation_deg;
        d.lateral_mm = shake.lateral_mm;
        d.depth_mm = shake.depth_mm;
        d.seed = s.seed;
        if s.variation >= 0.0 {
            d.variation = s.variation as f32;
        }
        if s.combination_share >= 0.0 {
            d.combination_share = s.combination_share as f32;
        }
        if s.light_mix >= 0.0 {
            d.light_mix = s.light_mix as f32;
        }
        d.validate().map_err(|e| core_error("design", e))?;
        let lights = light_list(&s.lights);
        match (&s.stage_light, kind) {
            (Some(l), DesignKind::Lit) => {
                let l = l.trim();
                if l.is_empty() || l.contains(',') {
                    return Err(settings_error(format!(
                        "stage-light: {l:?} is not one light (a preset or a light probe)"
                    )));
                }
                d.light = l.to_string();
            }
            (Some(_), _) => {
                return Err(settings_error(format!(
                    "stage-light applies to design=lit; design={} takes its light from lights",
                    kind_name.trim()
                )));
            }
            (None, _) => {}
        }
        if kind == DesignKind::Lit {
            d.light_pool = lights;
        } else if lights.len() > 1 {
            return Err(settings_error(format!(
                "lights: {} environments are given, but design={} renders under one \
                 (only design=lit draws from a pool)",
                lights.len(),
                kind_name.trim()
            )));
        } else if let Some(l) = lights.into_iter().next() {
            d.light = l;
        }
        let pairs = d.pairs(rig, cams).map_err(|e| core_error("design", e))?;
        let lightings = d.lightings(rig).map_err(|e| core_error("lights", e))?;
        gst::info!(
            CAT,
            imp = self,
            "design {:?}: {} pairs under {} illuminations",
            kind,
            pairs.len(),
            lightings.len()
        );
        let validation = if s.validation {
            ferncap_core::regress::observe::validation_states(names.len(), &d, cams.depth_axis())
        } else {
            Vec::new()
        };
        Ok(Source::Design {
            pairs,
            lightings,
            design: Box::new(d),
            validation,
        })
    }

    /// `performance=SPEC`: a generated (`seed=N`, `depth=N`) or loaded performance, at its
    /// own frame rate unless `framerate` was set (`fps` is updated).
    fn performance_source(
        &self,
        s: &Settings,
        spec: &str,
        names: &[String],
        cams: &CameraRig,
        shake: ShakeRange,
        fps: &mut gst::Fraction,
    ) -> Result<Source, gst::ErrorMessage> {
        let mut perf = match PerformanceSpec::parse(spec) {
            Some(mut p) => {
                if s.frames > 0 {
                    p.frames = s.frames as usize;
                }
                let mut d = Design::new(DesignKind::Basic);
                d.rotation_deg = shake.rotation_deg;
                d.lateral_mm = shake.lateral_mm;
                d.depth_mm = shake.depth_mm;
                Performance::generate(&p, names, &d, cams.depth_axis())
            }
            None => {
                let path = std::path::Path::new(spec);
                if !path.exists() {
                    return Err(settings_error(format!(
                        "performance {spec:?} is neither a performance JSON file nor \
                         seed=N or depth=N (N a whole number)"
                    )));
                }
                let p = Performance::load(path).map_err(|e| {
                    core_error(
                        &format!(
                            "performance {spec:?} (a performance JSON file, seed=N or \
                             depth=N)"
                        ),
                        e,
                    )
                })?;
                p.for_rig(names)
                    .map_err(|e| core_error(&format!("performance {spec:?}"), e))?
            }
        };
        if s.frames > 0 {
            perf.frames.truncate(s.frames as usize);
        }
        if perf.is_empty() {
            return Err(settings_error(format!(
                "performance {spec:?} has no frames"
            )));
        }
        let lighting = single_light(&s.lights, &perf.light)?;
        if !s.framerate_set {
            *fps = fps_fraction(perf.fps).ok_or_else(|| {
                settings_error(format!(
                    "performance {spec:?}: fps {} is not a usable frame rate",
                    perf.fps
                ))
            })?;
        } else {
            gst::info!(
                CAT,
                imp = self,
                "performance at {} fps plays at the framerate set, {}",
                perf.fps,
                s.framerate
            );
        }
        gst::info!(
            CAT,
            imp = self,
            "performance {}: {} frames at {}",
            perf.name,
            perf.len(),
            fps
        );
        Ok(Source::Performance { perf, lighting })
    }

    /// `weights=…`: one fixed pose (`neutral`, or blendshape weights), deformed once into
    /// `mesh`.
    fn weights_source(
        s: &Settings,
        rig: &Rig,
        mesh: &mut DeformedMesh,
    ) -> Result<Source, gst::ErrorMessage> {
        let names = rig.blendshape_names();
        let spec = s.weights.as_deref().unwrap_or("");
        let weights = if spec.trim() == "neutral" {
            vec![0.0; names.len()]
        } else {
            rig.parse_weights(spec)
                .map_err(|e| core_error("weights", e))?
        };
        let state = FaceState {
            weights,
            ..FaceState::neutral(names.len())
        };
        rig.deform(&state.weights, mesh);
        Ok(Source::Weights {
            state,
            lighting: single_light(&s.lights, DEFAULT_LIGHT)?,
            seed: s.seed,
        })
    }

    /// Live: waits until the clock reaches `until` (a running time). `Err(Flushing)` when
    /// `unlock()` cancels the wait.
    fn wait_until(&self, until: gst::ClockTime) -> Result<(), gst::FlowError> {
        let obj = self.obj();
        let (Some(clock), Some(base)) = (obj.clock(), obj.base_time()) else {
            return Ok(());
        };
        let id = {
            let mut cw = lock(&self.clock_wait);
            if cw.flushing {
                return Err(gst::FlowError::Flushing);
            }
            let id = clock.new_single_shot_id(base + until);
            cw.clock_id = Some(id.clone());
            id
        };
        let (res, jitter) = id.wait();
        lock(&self.clock_wait).clock_id = None;
        gst::log!(
            CAT,
            imp = self,
            "waited until {until}: {res:?}, jitter {jitter}"
        );
        if res == Err(gst::ClockError::Unscheduled) {
            return Err(gst::FlowError::Flushing);
        }
        Ok(())
    }

    /// The running time now, when live with a clock.
    fn running_time_now(&self) -> Option<gst::ClockTime> {
        let obj = self.obj();
        let clock = obj.clock()?;
        let base = obj.base_time()?;
        Some(clock.time().saturating_sub(base))
    }
}

impl BaseSrcImpl for RigRender {
    fn start(&self) -> Result<(), gst::ErrorMessage> {
        let settings = lock(&self.settings).clone();
        let started = self.prepare(&settings)?;
        lock(&self.clock_wait).flushing = false;
        *lock(&self.state) = Some(started);
        Ok(())
    }

    fn stop(&self) -> Result<(), gst::ErrorMessage> {
        if let Some(st) = lock(&self.state).take() {
            gst::info!(
                CAT,
                imp = self,
                "stopped after {} frames ({} skipped while live)",
                st.next,
                st.skipped
            );
        }
        *lock(&self.caps) = None;
        Ok(())
    }

    fn is_seekable(&self) -> bool {
        false
    }

    fn caps(&self, filter: Option<&gst::Caps>) -> Option<gst::Caps> {
        let caps = lock(&self.caps).clone().unwrap_or_else(common::gray8_caps);
        Some(match filter {
            Some(f) => f.intersect_with_mode(&caps, gst::CapsIntersectMode::First),
            None => caps,
        })
    }

    fn query(&self, query: &mut gst::QueryRef) -> bool {
        if let gst::QueryViewMut::Latency(q) = query.view_mut() {
            let live = self.obj().is_live();
            let latency = lock(&self.caps)
                .as_ref()
                .and_then(|c| gst_video::VideoInfo::from_caps(c).ok())
                .map(|info| {
                    let fps = info.fps();
                    gst::ClockTime::SECOND
                        .mul_div_floor(fps.denom().max(1) as u64, fps.numer().max(1) as u64)
                        .unwrap_or(gst::ClockTime::ZERO)
                });
            let Some(latency) = latency else {
                return false;
            };
            let latency = if live { latency } else { gst::ClockTime::ZERO };
            gst::debug!(CAT, imp = self, "latency: live {live}, {latency}");
            q.set(live, latency, Some(latency));
            return true;
        }
        BaseSrcImplExt::parent_query(self, query)
    }

    fn unlock(&self) -> Result<(), gst::ErrorMessage> {
        let mut cw = lock(&self.clock_wait);
        if let Some(id) = cw.clock_id.take() {
            id.unschedule();
        }
        cw.flushing = true;
        Ok(())
    }

    fn unlock_stop(&self) -> Result<(), gst::ErrorMessage> {
        lock(&self.clock_wait).flushing = false;
        Ok(())
    }
}

impl PushSrcImpl for RigRender {
    fn create(
        &self,
        provided: Option<&mut gst::BufferRef>,
    ) -> Result<CreateSuccess, gst::FlowError> {
        let live = self.obj().is_live();
        let now = if live { self.running_time_now() } else { None };

        let mut guard = lock(&self.state);
        let Some(st) = guard.as_mut() else {
            drop(guard);
            gst::element_imp_error!(self, gst::CoreError::Negotiation, ("Not started"));
            return Err(gst::FlowError::NotNegotiated);
        };

        if let Some(ev) = st.rig_event.take() {
            // Stored, not pushed: the pad sends it after the segment, before this buffer.
            if let Err(e) = self.obj().src_pad().store_sticky_event(&ev) {
                gst::debug!(CAT, imp = self, "cannot store the ferncap-rig event: {e:?}");
                return Err(e);
            }
        }

        // Live: the slot of this frame on the framerate grid.
        let mut base_rt = gst::ClockTime::ZERO;
        if let Some(now) = now {
            let start = *st.live_start.get_or_insert(now);
            base_rt = start;
            let slot = st.slot_of(now.saturating_sub(start));
            if slot > st.next {
                if st.is_design() {
                    gst::debug!(
                        CAT,
                        imp = self,
                        "frame {} is {} frames late (every design pair is rendered)",
                        st.next,
                        slot - st.next
                    );
                } else {
                    let skip = slot - st.next;
                    st.skipped += skip;
                    gst::debug!(
                        CAT,
                        imp = self,
                        "rendering is behind the clock: skipping {skip} frames to frame {slot} \
                         ({} skipped so far)",
                        st.skipped
                    );
                    st.next = slot;
                }
            }
        }

        let i = st.next;
        if st.scene.source.len().is_some_and(|n| i >= n) {
            gst::debug!(CAT, imp = self, "all {i} frames rendered: EOS");
            return Err(gst::FlowError::Eos);
        }
        let size = st.info.size();
        let mut owned = None;
        let buffer: &mut gst::BufferRef = match provided {
            Some(b) if b.size() >= size => b,
            _ => {
                let b = owned.insert(gst::Buffer::with_size(size).map_err(|_| {
                    gst::element_imp_error!(
                        self,
                        gst::CoreError::Failed,
                        ("Cannot allocate a {}-byte frame", size)
                    );
                    gst::FlowError::Error
                })?);
                b.make_mut()
            }
        };
        let state = {
            let mut map = buffer.map_writable().map_err(|_| {
                gst::element_imp_error!(self, gst::CoreError::Failed, ("Cannot map the frame"));
                gst::FlowError::Error
            })?;
            st.render(i, map.as_mut_slice())
        };
        let Some(state) = state else {
            return Err(gst::FlowError::Eos);
        };

        let pts = base_rt + st.frame_time(i);
        let duration = st.frame_time(i + 1) - st.frame_time(i);
        buffer.set_pts(pts);
        buffer.set_dts(pts);
        buffer.set_duration(duration);
        buffer.set_offset(i);
        buffer.set_offset_end(i + 1);
        let record = StateRecord::new(i, Some(pts.nseconds()), &st.scene.names, &state, 1.0, true);
        let flags = st.scene.truth_flags(i);
        if let Err(e) = common::set_truth_flagged(buffer, &record, flags) {
            drop(guard);
            gst::element_imp_error!(
                self,
                gst::CoreError::Failed,
                ("Cannot attach the ground-truth meta to frame {}: {}", i, e)
            );
            return Err(gst::FlowError::Error);
        }
        st.next = i + 1;
        let release = live.then(|| pts + duration);
        drop(guard);

        if let (Some(until), Some(_)) = (release, now) {
            self.wait_until(until)?;
        }
        gst::log!(CAT, imp = self, "frame {i} at {pts}");
        Ok(match owned {
            Some(b) => CreateSuccess::NewBuffer(b),
            None => CreateSuccess::FilledBuffer,
        })
    }
}
