//! `oscsink`: streams the tracked face state over OSC/UDP to animation tools.
//!
//! A BaseSink on `application/x-ferncap-state` (one [`StateRecord`] JSON line per buffer).
//! Each frame becomes one or more OSC bundles sent to `host:port` from a non-blocking UDP
//! socket:
//!
//! * `protocol=vmc` (default): the VMC protocol, for VMC Marionettes and Performers (VSeeFace,
//!   EVMC4U in Unity, VMC4UE, VMC4B in Blender…). Blendshapes go by their VRM PerfectSync
//!   names, optionally renamed, scaled, clamped or dropped by a `mapping` file; the head pose
//!   is the Head bone in Unity's left-handed frame, in metres. See [`vmc`] for the exact
//!   messages and the coordinate conversion, [`ferncap_core::mapping`] for the file format.
//! * `protocol=raw`: ferncap's own `/ferncap/*` addresses, with every weight in rig order and
//!   the pose in ferncap's convention. See [`raw`].
//!
//! Datagrams are at most `bundle-size` bytes (1,200 by default); a frame's messages are
//! packed in order into as few bundles as fit, and long lists are split ([`packet`]). The
//! bundle timetag is "immediately": the sink already renders each frame at its clock time
//! (`sync=true`), and the frame's time travels in the messages.
//!
//! The socket never blocks the pipeline. The host is resolved at start (an unresolvable host
//! fails the state change). A failed send (receiver port closed, host unreachable, socket
//! buffer full) counts in `send-errors` and drops that datagram, and the frame is still
//! rendered successfully; the first failure of an episode logs a GST warning and posts one
//! warning message, and the episode ends, with an info log, at the first frame sent without
//! errors. A buffer that is not a valid state line (at most 1 MiB) is an element error
//! quoting the start of its text; with `skip-bad-lines=true` (a live feed) it is skipped and
//! counted in `bad-lines`, with a warning at most once a second.
//!
//! While tracking is lost (states with `tracking = false`), `on-loss` says what is sent
//! instead of the lost frames' weights and pose: `ease` (default) holds the pose and eases
//! the weights to neutral over `ease-time` seconds, then eases back to the live state on
//! recovery (over as long as the loss lasted, at most `ease-time`); `hold` repeats the last
//! state sent; `pass` sends the lost states as they are. `held` counts the frames sent in
//! place of lost ones.
//! See [`hold`].
//!
//! ```text
//! gst-launch-1.0 filesrc location=take.jsonl ! … ! oscsink host=192.168.1.20 port=39539
//! ```
//!
//! [`StateRecord`]: ferncap_core::state::StateRecord

use gst::glib;
use gst::prelude::*;

pub(crate) mod hold;
mod imp;
pub(crate) mod packet;
pub(crate) mod raw;
pub(crate) mod vmc;

/// What oscsink sends.
#[derive(Debug, Default, Eq, PartialEq, Ord, PartialOrd, Hash, Clone, Copy, glib::Enum)]
#[repr(u32)]
#[enum_type(name = "GstFerncapOscProtocol")]
pub enum Protocol {
    /// VMC: `/VMC/Ext/Blend/Val`, `/VMC/Ext/Blend/Apply`, `/VMC/Ext/Bone/Pos "Head"`,
    /// `/VMC/Ext/OK`, `/VMC/Ext/T`.
    #[default]
    #[enum_value(
        name = "VMC protocol: PerfectSync blendshape names, head bone in Unity's frame (metres)",
        nick = "vmc"
    )]
    Vmc = 0,
    /// `/ferncap/names`, `/ferncap/frame`, `/ferncap/weights`, `/ferncap/pose`.
    #[enum_value(
        name = "ferncap raw: /ferncap/* addresses, weights in rig order, pose in ferncap's frame (mm)",
        nick = "raw"
    )]
    Raw = 1,
}

/// What oscsink sends while tracking is lost (see [`hold`]).
#[derive(Debug, Default, Eq, PartialEq, Ord, PartialOrd, Hash, Clone, Copy, glib::Enum)]
#[repr(u32)]
#[enum_type(name = "GstFerncapOscOnLoss")]
pub enum OnLoss {
    /// Hold the pose, ease the weights to neutral over `ease-time`, ease back on recovery.
    #[default]
    #[enum_value(
        name = "Ease: hold the last head pose, ease the blend weights to neutral (0) over \
                ease-time, and ease back to the live state on recovery",
        nick = "ease"
    )]
    Ease = 0,
    /// Repeat the last weights and pose sent until tracking is back.
    #[enum_value(
        name = "Hold: repeat the last blend weights and head pose sent until tracking is back, \
                then send the live state at once",
        nick = "hold"
    )]
    Hold = 1,
    /// Send every state as it is.
    #[enum_value(
        name = "Pass: send the lost states' weights and pose as they are (the receiver reads \
                the tracking flag itself)",
        nick = "pass"
    )]
    Pass = 2,
}

glib::wrapper! {
    /// The `oscsink` element.
    pub struct OscSink(ObjectSubclass<imp::OscSink>)
        @extends gst_base::BaseSink, gst::Element, gst::Object;
}

/// Registers `oscsink` with the plugin.
pub fn register(plugin: &gst::Plugin) -> Result<(), glib::BoolError> {
    Protocol::static_type().mark_as_plugin_api(gst::PluginAPIFlags::empty());
    OnLoss::static_type().mark_as_plugin_api(gst::PluginAPIFlags::empty());
    gst::Element::register(
        Some(plugin),
        "oscsink",
        gst::Rank::NONE,
        OscSink::static_type(),
    )
}
