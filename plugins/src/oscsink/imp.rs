//! `oscsink` implementation: settings, the UDP socket, and rendering a state line into OSC.

use std::io;
use std::net::{Ipv4Addr, Ipv6Addr, SocketAddr, ToSocketAddrs, UdpSocket};
use std::path::PathBuf;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{LazyLock, Mutex};
use std::time::Instant;

use ferncap_core::state::StateRecord;
use gst::glib;
use gst::prelude::*;
use gst::subclass::prelude::*;
use gst_base::prelude::*;
use gst_base::subclass::prelude::*;

use super::hold::LossHold;
use super::{OnLoss, Protocol};
use super::{packet, raw, vmc};
use crate::common::{self, STATE_CAPS, lock};
use ferncap_core::mapping::{Mapping, Rule};

static CAT: LazyLock<gst::DebugCategory> = LazyLock::new(|| {
    gst::DebugCategory::new(
        "oscsink",
        gst::DebugColorFlags::empty(),
        Some("ferncap OSC face state sink"),
    )
});

const DEFAULT_HOST: &str = "127.0.0.1";
/// The VMC Marionette port.
const DEFAULT_PORT: u32 = 39539;
const DEFAULT_PROTOCOL: Protocol = Protocol::Vmc;
const DEFAULT_BUNDLE_SIZE: u32 = packet::DEFAULT_MAX_DATAGRAM as u32;
/// Room for the largest fixed-size message (`/VMC/Ext/Bone/Pos`, 88 bytes in a bundle).
const MIN_BUNDLE_SIZE: u32 = 128;
/// The largest UDP payload over IPv4.
const MAX_BUNDLE_SIZE: u32 = 65507;
const DEFAULT_SEND_POSE: bool = true;
const DEFAULT_SEND_EYES: bool = true;
/// The sink's processing deadline (BaseSink `processing-deadline`), ns: 1 ms.
const DEFAULT_PROCESSING_DEADLINE_NS: u64 = 1_000_000;
const DEFAULT_NAMES_INTERVAL: u32 = 0;
/// Strict by default: a bad line is an error.
const DEFAULT_SKIP_BAD_LINES: bool = false;
/// Ease to neutral: a long loss (the actor off camera, a covered lens) does not leave the
/// character frozen in a stale expression, while a dropout of a few frames looks like a hold
/// (over 1 s, 3 lost frames at 60 fps move the weights 0.3 % toward neutral: the
/// smoothstep's start; the ease back lasts as long as the loss did).
const DEFAULT_ON_LOSS: OnLoss = OnLoss::Ease;
/// Seconds.
const DEFAULT_EASE_TIME: f64 = 1.0;
const MAX_EASE_TIME: f64 = 60.0;

#[derive(Debug, Clone)]
struct Settings {
    host: String,
    port: u32,
    protocol: Protocol,
    mapping: Option<PathBuf>,
    bundle_size: u32,
    send_pose: bool,
    send_eyes: bool,
    names_interval: u32,
    skip_bad_lines: bool,
    on_loss: OnLoss,
    ease_time: f64,
}

impl Default for Settings {
    fn default() -> Self {
        Settings {
            host: DEFAULT_HOST.to_string(),
            port: DEFAULT_PORT,
            protocol: DEFAULT_PROTOCOL,
            mapping: None,
            bundle_size: DEFAULT_BUNDLE_SIZE,
            send_pose: DEFAULT_SEND_POSE,
            send_eyes: DEFAULT_SEND_EYES,
            names_interval: DEFAULT_NAMES_INTERVAL,
            skip_bad_lines: DEFAULT_SKIP_BAD_LINES,
            on_loss: DEFAULT_ON_LOSS,
            ease_time: DEFAULT_EASE_TIME,
        }
    }
}

/// Everything that exists between `start()` and `stop()`.
struct Started {
    socket: UdpSocket,
    dest: SocketAddr,
    protocol: Protocol,
    mapping: Mapping,
    max_datagram: usize,
    send_pose: bool,
    send_eyes: bool,
    names_interval: u32,
    /// The blendshape names of the last frame, and how each is sent (vmc).
    names: Vec<String>,
    /// Their gaze shapes (vmc eye bones), and the frame's weights in order.
    gaze: Option<[ferncap_core::rig::gaze::GazeShapes; 2]>,
    values: Vec<f32>,
    rules: Vec<Option<Rule>>,
    frames: u64,
    /// Frames rendered since `/ferncap/names` was last sent.
    frames_since_names: u32,
    started_at: Instant,
    /// In a send-failure episode: warned once, silent until a frame goes out cleanly.
    failing: bool,
    /// Failed datagrams in the current episode.
    episode_errors: u64,
    /// What is sent while tracking is lost.
    hold: LossHold,
}

#[derive(Default)]
pub struct OscSink {
    settings: Mutex<Settings>,
    state: Mutex<Option<Started>>,
    sent: AtomicU64,
    send_errors: AtomicU64,
    held: AtomicU64,
    bad_lines: common::BadLines,
}

#[glib::object_subclass]
impl ObjectSubclass for OscSink {
    const NAME: &'static str = "GstFerncapOscSink";
    type Type = super::OscSink;
    type ParentType = gst_base::BaseSink;
}

impl ObjectImpl for OscSink {
    fn properties() -> &'static [glib::ParamSpec] {
        static PROPERTIES: LazyLock<Vec<glib::ParamSpec>> = LazyLock::new(|| {
            vec![
                glib::ParamSpecString::builder("host")
                    .nick("Host")
                    .blurb(
                        "Host name or IP address of the OSC receiver (a VMC Marionette or \
                         Performer, or any OSC server); resolved at start, IPv4 preferred",
                    )
                    .default_value(Some(DEFAULT_HOST))
                    .mutable_ready()
                    .build(),
                glib::ParamSpecUInt::builder("port")
                    .nick("Port")
                    .blurb(
                        "UDP port of the receiver (39539: VMC Marionette; 39540: a VMC \
                         Performer listening to assistants)",
                    )
                    .minimum(1)
                    .maximum(u32::from(u16::MAX))
                    .default_value(DEFAULT_PORT)
                    .mutable_ready()
                    .build(),
                glib::ParamSpecEnum::builder_with_default("protocol", DEFAULT_PROTOCOL)
                    .nick("Protocol")
                    .blurb(
                        "What to send: vmc (VMC protocol: /VMC/Ext/Blend/Val with PerfectSync \
                         names, /VMC/Ext/Bone/Pos Head in Unity's frame) or raw (ferncap's \
                         /ferncap/frame, /ferncap/weights, /ferncap/pose, /ferncap/names)",
                    )
                    .mutable_ready()
                    .build(),
                glib::ParamSpecString::builder("mapping")
                    .nick("Blendshape mapping file")
                    .blurb(
                        "Optional JSON file that renames, scales, offsets, clamps or drops \
                         blendshapes for protocol=vmc, e.g. {\"jawOpen\": {\"name\": \
                         \"MouthOpen\", \"scale\": 1.2, \"clamp\": [0, 1]}, \"tongueOut\": \
                         {\"drop\": true}, \"*\": {\"clamp\": [0, 1]}}; read and validated at \
                         start, an invalid file fails the start",
                    )
                    .mutable_ready()
                    .build(),
                glib::ParamSpecUInt::builder("bundle-size")
                    .nick("Bundle size")
                    .blurb(
                        "Largest UDP datagram in bytes: each frame is packed in order into as \
                         few OSC bundles of at most this size as needed, and long weight or \
                         name lists are split (1200 stays below common MTUs)",
                    )
                    .minimum(MIN_BUNDLE_SIZE)
                    .maximum(MAX_BUNDLE_SIZE)
                    .default_value(DEFAULT_BUNDLE_SIZE)
                    .mutable_ready()
                    .build(),
                glib::ParamSpecBoolean::builder("send-pose")
                    .nick("Send head pose")
                    .blurb(
                        "Send the head pose each frame (vmc: /VMC/Ext/Bone/Pos \"Head\", \
                         raw: /ferncap/pose); turn off to drive expressions only",
                    )
                    .default_value(DEFAULT_SEND_POSE)
                    .mutable_ready()
                    .build(),
                glib::ParamSpecBoolean::builder("send-eyes")
                    .nick("Send eye bones")
                    .blurb(
                        "protocol=vmc: also send the eyeballs' rotation each frame as \
                         /VMC/Ext/Bone/Pos \"LeftEye\" and \"RightEye\" (relative to the head, \
                         from the eyeLook* weights, whose ARKit meaning ferncap's gaze model \
                         follows); only for rigs with eyeLook* shapes",
                    )
                    .default_value(DEFAULT_SEND_EYES)
                    .mutable_ready()
                    .build(),
                glib::ParamSpecUInt::builder("names-interval")
                    .nick("Names interval")
                    .blurb(
                        "protocol=raw: besides the first frame and every change of the \
                         blendshape list, re-send /ferncap/names every this many frames, for \
                         receivers that join late or lose a datagram (0: never re-send)",
                    )
                    .default_value(DEFAULT_NAMES_INTERVAL)
                    .mutable_ready()
                    .build(),
                glib::ParamSpecBoolean::builder("skip-bad-lines")
                    .nick("Skip bad lines")
                    .blurb(
                        "Skip a buffer that is not a valid state line (counted in bad-lines, \
                         with a warning at most once a second) instead of failing, so that one \
                         malformed line does not stop a live feed. Off by default (strict)",
                    )
                    .default_value(DEFAULT_SKIP_BAD_LINES)
                    .mutable_playing()
                    .build(),
                glib::ParamSpecEnum::builder_with_default("on-loss", DEFAULT_ON_LOSS)
                    .nick("On loss of tracking")
                    .blurb(
                        "What to send for states with tracking=false (no usable face): ease \
                         (hold the head pose, ease the weights to neutral over ease-time, then \
                         back to the live state on recovery), hold (repeat the last weights \
                         and pose sent) or pass (send them as they are). raw still sends the \
                         frame's own confidence and tracking flag",
                    )
                    .mutable_ready()
                    .build(),
                glib::ParamSpecDouble::builder("ease-time")
                    .nick("Ease time")
                    .blurb(
                        "on-loss=ease: seconds over which the weights ease to neutral after \
                         tracking is lost; on recovery they and the pose ease back to the live \
                         state over as long as the loss lasted, at most this (smoothstep, on \
                         the frames' timestamps); 0 switches at once",
                    )
                    .minimum(0.0)
                    .maximum(MAX_EASE_TIME)
                    .default_value(DEFAULT_EASE_TIME)
                    .mutable_ready()
                    .build(),
                glib::ParamSpecUInt64::builder("held")
                    .nick("Frames held")
                    .blurb(
                        "Number of frames since the element started that were sent held or \
                         eased instead of as tracked, because tracking was lost (on-loss)",
                    )
                    .read_only()
                    .build(),
                glib::ParamSpecUInt64::builder("bad-lines")
                    .nick("Bad lines skipped")
                    .blurb(
                        "Number of buffers that were not valid state lines and were skipped \
                         (skip-bad-lines=true) since the element started",
                    )
                    .read_only()
                    .build(),
                glib::ParamSpecUInt64::builder("sent")
                    .nick("Datagrams sent")
                    .blurb("Number of UDP datagrams (OSC bundles) sent since the element started")
                    .read_only()
                    .build(),
                glib::ParamSpecUInt64::builder("send-errors")
                    .nick("Send errors")
                    .blurb(
                        "Number of failed datagram sends since the element started (receiver \
                         port closed, host unreachable, socket buffer full); the pipeline \
                         keeps running and each failure episode posts one warning",
                    )
                    .read_only()
                    .build(),
            ]
        });
        PROPERTIES.as_ref()
    }

    fn set_property(&self, _id: usize, value: &glib::Value, pspec: &glib::ParamSpec) {
        let mut settings = lock(&self.settings);
        // The values are type-checked by GObject before they reach here.
        match pspec.name() {
            "host" => {
                let host = value
                    .get::<Option<String>>()
                    .ok()
                    .flatten()
                    .unwrap_or_else(|| DEFAULT_HOST.to_string());
                gst::info!(CAT, imp = self, "host: {} → {}", settings.host, host);
                settings.host = host;
            }
            "port" => {
                settings.port = value.get().unwrap_or(DEFAULT_PORT);
                gst::info!(CAT, imp = self, "port: {}", settings.port);
            }
            "protocol" => {
                settings.protocol = value.get().unwrap_or(DEFAULT_PROTOCOL);
                gst::info!(CAT, imp = self, "protocol: {:?}", settings.protocol);
            }
            "mapping" => {
                settings.mapping = common::path_from_value(value);
                gst::info!(CAT, imp = self, "mapping: {:?}", settings.mapping);
            }
            "bundle-size" => {
                settings.bundle_size = value.get().unwrap_or(DEFAULT_BUNDLE_SIZE);
            }
            "send-pose" => {
                settings.send_pose = value.get().unwrap_or(DEFAULT_SEND_POSE);
            }
            "send-eyes" => {
                settings.send_eyes = value.get().expect("type checked upstream");
            }
            "on-loss" => {
                settings.on_loss = value.get().unwrap_or(DEFAULT_ON_LOSS);
                gst::info!(CAT, imp = self, "on-loss: {:?}", settings.on_loss);
            }
            "ease-time" => {
                settings.ease_time = value.get().unwrap_or(DEFAULT_EASE_TIME);
            }
            "names-interval" => {
                settings.names_interval = value.get().unwrap_or(DEFAULT_NAMES_INTERVAL);
            }
            "skip-bad-lines" => {
                settings.skip_bad_lines = value.get().unwrap_or(DEFAULT_SKIP_BAD_LINES);
            }
            other => {
                gst::warning!(CAT, imp = self, "no writable property {other:?}");
            }
        }
    }

    fn property(&self, _id: usize, pspec: &glib::ParamSpec) -> glib::Value {
        let settings = lock(&self.settings);
        match pspec.name() {
            "host" => settings.host.to_value(),
            "port" => settings.port.to_value(),
            "protocol" => settings.protocol.to_value(),
            "mapping" => common::path_to_value(settings.mapping.as_deref()),
            "bundle-size" => settings.bundle_size.to_value(),
            "send-pose" => settings.send_pose.to_value(),
            "send-eyes" => settings.send_eyes.to_value(),
            "names-interval" => settings.names_interval.to_value(),
            "skip-bad-lines" => settings.skip_bad_lines.to_value(),
            "on-loss" => settings.on_loss.to_value(),
            "ease-time" => settings.ease_time.to_value(),
            "held" => self.held.load(Ordering::Relaxed).to_value(),
            "bad-lines" => self.bad_lines.total().to_value(),
            "sent" => self.sent.load(Ordering::Relaxed).to_value(),
            "send-errors" => self.send_errors.load(Ordering::Relaxed).to_value(),
            other => {
                gst::warning!(CAT, imp = self, "no readable property {other:?}");
                pspec.default_value().clone()
            }
        }
    }

    fn constructed(&self) {
        self.parent_constructed();
        // Sending a frame's datagrams takes microseconds: BaseSink's default 20 ms processing
        // deadline would only hold every frame 20 ms longer in a live graph.
        self.obj()
            .set_processing_deadline(gst::ClockTime::from_nseconds(
                DEFAULT_PROCESSING_DEADLINE_NS,
            ));
    }
}

impl GstObjectImpl for OscSink {}

impl ElementImpl for OscSink {
    fn metadata() -> Option<&'static gst::subclass::ElementMetadata> {
        static ELEMENT_METADATA: LazyLock<gst::subclass::ElementMetadata> = LazyLock::new(|| {
            gst::subclass::ElementMetadata::new(
                "ferncap OSC sink",
                "Sink/Network",
                "Streams the tracked face state (blend weights, head pose, confidence) over \
                 OSC/UDP to animation tools: the VMC protocol (PerfectSync blendshapes, head \
                 bone in Unity's frame) or ferncap's raw /ferncap addresses",
                "ferncap developers",
            )
        });
        Some(&*ELEMENT_METADATA)
    }

    fn pad_templates() -> &'static [gst::PadTemplate] {
        static PAD_TEMPLATES: LazyLock<Vec<gst::PadTemplate>> = LazyLock::new(|| {
            let caps = gst::Caps::builder(STATE_CAPS).build();
            match gst::PadTemplate::new(
                "sink",
                gst::PadDirection::Sink,
                gst::PadPresence::Always,
                &caps,
            ) {
                Ok(t) => vec![t],
                Err(e) => {
                    gst::error!(CAT, "cannot create the sink pad template: {e}");
                    vec![]
                }
            }
        });
        PAD_TEMPLATES.as_ref()
    }
}

/// Resolves `host:port`, preferring an IPv4 address (VMC receivers usually listen on IPv4
/// only, and `localhost` may resolve to `::1` first).
fn resolve(host: &str, port: u16) -> Result<SocketAddr, gst::ErrorMessage> {
    if host.trim().is_empty() {
        return Err(gst::error_msg!(
            gst::ResourceError::Settings,
            ("The host property is empty: set the receiver's host name or IP address")
        ));
    }
    let addrs: Vec<SocketAddr> = (host, port)
        .to_socket_addrs()
        .map_err(|e| {
            gst::error_msg!(
                gst::ResourceError::NotFound,
                ("Cannot resolve OSC receiver host {:?}: {}", host, e)
            )
        })?
        .collect();
    addrs
        .iter()
        .find(|a| a.is_ipv4())
        .or(addrs.first())
        .copied()
        .ok_or_else(|| {
            gst::error_msg!(
                gst::ResourceError::NotFound,
                ("OSC receiver host {:?} resolves to no address", host)
            )
        })
}

/// Sends one datagram. A pending ICMP error (`ECONNREFUSED` for the previous datagram) is
/// reported by this call without sending; one retry then sends this datagram. Returns the
/// first error seen, with whether the datagram went out after all.
fn send_datagram(socket: &UdpSocket, data: &[u8]) -> (bool, Option<io::Error>) {
    match socket.send(data) {
        Ok(_) => (true, None),
        Err(e) if e.kind() == io::ErrorKind::ConnectionRefused => {
            let ok = socket.send(data).is_ok();
            (ok, Some(e))
        }
        Err(e) => (false, Some(e)),
    }
}

/// What `render` reports once the state lock is released.
enum Outcome {
    Ok,
    /// First failure of an episode: (error, failed datagrams, frame).
    Warn(io::Error, u64, u64),
    Fail(String),
}

impl OscSink {
    /// Builds, packs and sends one frame. Runs with the state lock held; posts nothing.
    fn send_frame(&self, st: &mut Started, rec: &StateRecord, pts_ns: Option<u64>) -> Outcome {
        let same_names = rec.weights.len() == st.names.len()
            && rec.weights.iter().zip(&st.names).all(|((n, _), m)| n == m);
        let names_changed = st.frames == 0 || !same_names;
        if names_changed {
            st.names = rec.names();
            st.rules = st.names.iter().map(|n| st.mapping.rule(n)).collect();
            st.gaze = vmc::gaze_shapes(&st.names);
            gst::info!(
                CAT,
                imp = self,
                "frame {}: {} blendshapes, {} sent",
                rec.frame,
                st.names.len(),
                match st.protocol {
                    Protocol::Vmc => st.rules.iter().flatten().count(),
                    Protocol::Raw => st.names.len(),
                }
            );
            if st.protocol == Protocol::Vmc {
                let unknown = st.mapping.unknown_keys(&st.names);
                if !unknown.is_empty() {
                    gst::warning!(
                        CAT,
                        imp = self,
                        "mapping keys that are not blendshapes of this rig: {unknown:?}"
                    );
                }
            }
        }

        let messages = match st.protocol {
            Protocol::Vmc => {
                let head = if st.send_pose {
                    match vmc::to_unity(rec.rotation, rec.translation_mm) {
                        Some(p) => Some(p),
                        None => {
                            return Outcome::Fail(format!(
                                "frame {} has no usable rotation {:?}",
                                rec.frame, rec.rotation
                            ));
                        }
                    }
                } else {
                    None
                };
                let time_s = match (rec.timecode, pts_ns) {
                    (Some(tc), _) => tc.seconds_since_midnight(),
                    (None, Some(ns)) => ns as f64 / 1e9,
                    (None, None) => st.started_at.elapsed().as_secs_f64(),
                } as f32;
                let weights =
                    rec.weights.iter().zip(&st.rules).filter_map(|((_, v), r)| {
                        r.as_ref().map(|r| (r.name.as_str(), r.apply(*v)))
                    });
                st.values.clear();
                st.values.extend(rec.weights.iter().map(|(_, v)| *v));
                let eyes = match (&st.gaze, st.send_eyes) {
                    (Some(g), true) => Some(vmc::eye_rotations(g, &st.values)),
                    _ => None,
                };
                Ok(vmc::frame_messages(
                    weights,
                    head.as_ref(),
                    eyes.as_ref(),
                    time_s,
                ))
            }
            Protocol::Raw => {
                let due = st.names_interval > 0
                    && st.frames_since_names.saturating_add(1) >= st.names_interval;
                let with_names = names_changed || due;
                if with_names {
                    st.frames_since_names = 0;
                } else {
                    st.frames_since_names = st.frames_since_names.saturating_add(1);
                }
                raw::frame_messages(rec, pts_ns, with_names, st.max_datagram).map(|mut m| {
                    if !st.send_pose {
                        m.retain(|m| m.addr != raw::ADDR_POSE);
                    }
                    m
                })
            }
        };
        let datagrams =
            match messages.and_then(|m| packet::pack(m, st.max_datagram, packet::IMMEDIATELY)) {
                Ok(d) => d,
                Err(e) => return Outcome::Fail(format!("cannot send frame {}: {e}", rec.frame)),
            };
        st.frames += 1;

        let mut first_err = None;
        let mut failed = 0u64;
        for d in &datagrams {
            let (ok, err) = send_datagram(&st.socket, d);
            if ok {
                self.sent.fetch_add(1, Ordering::Relaxed);
            }
            if let Some(e) = err {
                failed += 1;
                self.send_errors.fetch_add(1, Ordering::Relaxed);
                first_err.get_or_insert(e);
            }
        }
        gst::trace!(
            CAT,
            imp = self,
            "frame {}: {} datagrams, {} failed",
            rec.frame,
            datagrams.len(),
            failed
        );
        match first_err {
            Some(e) if !st.failing => {
                st.failing = true;
                st.episode_errors = failed;
                Outcome::Warn(e, failed, rec.frame)
            }
            Some(e) => {
                st.episode_errors += failed;
                gst::debug!(CAT, imp = self, "frame {}: still failing: {e}", rec.frame);
                Outcome::Ok
            }
            None => {
                if st.failing {
                    gst::info!(
                        CAT,
                        imp = self,
                        "sending to {} works again after {} failed sends",
                        st.dest,
                        st.episode_errors
                    );
                    st.failing = false;
                    st.episode_errors = 0;
                }
                Outcome::Ok
            }
        }
    }
}

impl BaseSinkImpl for OscSink {
    /// A live feed wants the newest state: it answers fernregress's
    /// [`common::LATEST_ONLY_QUERY`], so that `leaky=auto` drops states for it rather than
    /// stall the cameras.
    fn query(&self, query: &mut gst::QueryRef) -> bool {
        if common::is_latest_only_query(query) {
            return true;
        }
        BaseSinkImplExt::parent_query(self, query)
    }

    fn start(&self) -> Result<(), gst::ErrorMessage> {
        let settings = lock(&self.settings).clone();
        self.bad_lines.reset();

        let mapping = match &settings.mapping {
            Some(path) => {
                let text = ferncap_core::limits::read_text(
                    path,
                    ferncap_core::limits::MAX_CONFIG_BYTES,
                    "blendshape mapping",
                )
                .map_err(|e| {
                    gst::error_msg!(
                        gst::ResourceError::OpenRead,
                        ("Cannot read mapping file: {}", e)
                    )
                })?;
                let m = Mapping::parse(&text).map_err(|e| {
                    gst::error_msg!(
                        gst::ResourceError::Settings,
                        ("Invalid mapping file {}: {}", path.display(), e)
                    )
                })?;
                if settings.protocol == Protocol::Raw {
                    gst::warning!(
                        CAT,
                        imp = self,
                        "mapping {} is ignored with protocol=raw (raw sends the rig's weights)",
                        path.display()
                    );
                }
                m
            }
            None => Mapping::default(),
        };

        let port = u16::try_from(settings.port).map_err(|_| {
            gst::error_msg!(
                gst::ResourceError::Settings,
                ("Port {} is out of range", settings.port)
            )
        })?;
        let dest = resolve(&settings.host, port)?;
        let open_err = |what: &str, e: io::Error| {
            gst::error_msg!(
                gst::ResourceError::OpenWrite,
                ("Cannot {} the UDP socket for {}: {}", what, dest, e)
            )
        };
        let local: SocketAddr = if dest.is_ipv4() {
            (Ipv4Addr::UNSPECIFIED, 0).into()
        } else {
            (Ipv6Addr::UNSPECIFIED, 0).into()
        };
        let socket = UdpSocket::bind(local).map_err(|e| open_err("bind", e))?;
        socket
            .set_nonblocking(true)
            .map_err(|e| open_err("configure", e))?;
        if dest.is_ipv4() {
            // Lets `host` be a broadcast address; harmless otherwise.
            if let Err(e) = socket.set_broadcast(true) {
                gst::debug!(CAT, imp = self, "cannot enable broadcast: {e}");
            }
        }
        // Connected, so that the kernel reports ICMP errors (port unreachable) on later sends.
        socket.connect(dest).map_err(|e| open_err("connect", e))?;

        self.sent.store(0, Ordering::Relaxed);
        self.send_errors.store(0, Ordering::Relaxed);
        self.held.store(0, Ordering::Relaxed);
        gst::info!(
            CAT,
            imp = self,
            "sending {:?} to {} ({}), bundles ≤ {} bytes",
            settings.protocol,
            dest,
            settings.host,
            settings.bundle_size
        );
        *lock(&self.state) = Some(Started {
            socket,
            dest,
            protocol: settings.protocol,
            mapping,
            max_datagram: settings.bundle_size as usize,
            send_pose: settings.send_pose,
            send_eyes: settings.send_eyes,
            names_interval: settings.names_interval,
            names: Vec::new(),
            gaze: None,
            values: Vec::new(),
            rules: Vec::new(),
            frames: 0,
            frames_since_names: 0,
            started_at: Instant::now(),
            failing: false,
            episode_errors: 0,
            hold: LossHold::new(settings.on_loss, settings.ease_time),
        });
        Ok(())
    }

    fn stop(&self) -> Result<(), gst::ErrorMessage> {
        if let Some(st) = lock(&self.state).take() {
            gst::info!(
                CAT,
                imp = self,
                "stopped after {} frames: {} datagrams sent, {} send errors",
                st.frames,
                self.sent.load(Ordering::Relaxed),
                self.send_errors.load(Ordering::Relaxed)
            );
        }
        Ok(())
    }

    fn render(&self, buffer: &gst::Buffer) -> Result<gst::FlowSuccess, gst::FlowError> {
        if buffer.size() == 0 && buffer.flags().contains(gst::BufferFlags::GAP) {
            gst::trace!(CAT, imp = self, "skipping an empty gap buffer");
            return Ok(gst::FlowSuccess::Ok);
        }
        let map = buffer.map_readable().map_err(|_| {
            gst::element_imp_error!(self, gst::CoreError::Failed, ("Failed to map buffer"));
            gst::FlowError::Error
        })?;
        let mut rec = match common::parse_state_buffer(map.as_slice()) {
            Ok(r) => r,
            Err(why) => {
                let summary = common::summarize_buffer(map.as_slice());
                if lock(&self.settings).skip_bad_lines {
                    gst::debug!(CAT, imp = self, "skipping a bad line: {why}");
                    if let Some((since, total)) = self.bad_lines.skip() {
                        gst::element_imp_warning!(
                            self,
                            gst::StreamError::Decode,
                            (
                                "Skipped {} buffer(s) that were not valid face state lines ({} \
                                 in all): {}",
                                since,
                                total,
                                why
                            ),
                            ["last at PTS {}, {}", buffer.pts().display(), summary]
                        );
                    }
                    return Ok(gst::FlowSuccess::Ok);
                }
                gst::element_imp_error!(
                    self,
                    gst::StreamError::Decode,
                    ("Buffer is not a valid face state line: {}", why),
                    [
                        "buffer with PTS {}, {}; set skip-bad-lines=true to skip such buffers \
                         in a live feed",
                        buffer.pts().display(),
                        summary
                    ]
                );
                return Err(gst::FlowError::Error);
            }
        };
        drop(map);
        let pts_ns = rec.pts_ns.or(buffer.pts().map(|t| t.nseconds()));

        let (outcome, dest) = {
            let mut guard = lock(&self.state);
            let Some(st) = guard.as_mut() else {
                drop(guard);
                gst::element_imp_error!(self, gst::CoreError::Failed, ("Not started"));
                return Err(gst::FlowError::Error);
            };
            let now_s = match pts_ns {
                Some(ns) => ns as f64 / 1e9,
                None => st.started_at.elapsed().as_secs_f64(),
            };
            st.hold.apply(&mut rec, now_s);
            if st.hold.holding() {
                self.held.fetch_add(1, Ordering::Relaxed);
            }
            (self.send_frame(st, &rec, pts_ns), st.dest)
        };

        match outcome {
            Outcome::Ok => Ok(gst::FlowSuccess::Ok),
            Outcome::Warn(e, failed, frame) => {
                gst::warning!(
                    CAT,
                    imp = self,
                    "cannot send to {dest}: {e} ({failed} datagrams of frame {frame} lost)"
                );
                gst::element_imp_warning!(
                    self,
                    gst::ResourceError::Write,
                    ("Cannot send OSC to {}: {}", dest, e),
                    [
                        "{} datagrams of frame {} were not sent. The pipeline keeps running; \
                         failures are counted in send-errors and not warned about again until \
                         a frame is sent without errors.",
                        failed,
                        frame
                    ]
                );
                Ok(gst::FlowSuccess::Ok)
            }
            Outcome::Fail(why) => {
                gst::element_imp_error!(
                    self,
                    gst::StreamError::Encode,
                    ("Cannot encode the face state as OSC: {}", why)
                );
                Err(gst::FlowError::Error)
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn resolve_prefers_ipv4_and_rejects_bad_hosts() {
        assert_eq!(
            resolve("127.0.0.1", 9).unwrap(),
            "127.0.0.1:9".parse::<SocketAddr>().unwrap()
        );
        assert!(resolve("localhost", 9).unwrap().is_ipv4());
        assert!(resolve("", 9).is_err());
        assert!(resolve("no-such-host.invalid", 9).is_err());
    }
}
