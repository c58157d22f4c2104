//! `fernregress`: the real-time tracker. Stacked multi-view camera frames in, face state out.
//!
//! Sink: `video/x-raw, format=GRAY8`, the views of one instant stacked top to bottom in camera
//! order (`height` = views × view height). The optional `ferncap-views` caps field is checked
//! when present; the view count otherwise comes from the model, since an encode/decode round
//! trip loses the field. Src: `application/x-ferncap-state`, one [`StateRecord`] JSON line per
//! frame (frame counter, `pts_ns`, weights by blendshape name, rotation, translation,
//! confidence, tracking flag), with the input's PTS and duration and the ground-truth meta of
//! the input frame, if any.
//!
//! The `model` (a `.ferns` file) is loaded when the element starts (READY → PAUSED); a missing,
//! foreign or corrupt file fails the state change with an error naming the file. Caps that do
//! not match the model's camera rig (view size, view count) fail negotiation with an error
//! saying what the model expects and what arrived. Caps queries prefer the model's frame size,
//! so converters and test sources upstream negotiate to it by themselves.
//!
//! Each frame is tracked in the sink pad's chain function (the input buffer is mapped and its
//! plane handed to [`Tracker::track_frame`] without a copy), and the state is handed to the
//! source pad's own streaming thread through a small bounded queue. The element is therefore a
//! plain `gst::Element` and not a BaseTransform, as the design table had it: a slow consumer
//! must never stall the cameras. With `leaky=drop-oldest` a full queue drops its oldest
//! undelivered state (counted in `dropped`, warned about at most once a second); with
//! `leaky=block` the chain function waits for room, so that no frame of a take is lost. The
//! default, `auto` ([`Leaky`]), drops only for live consumers that ask for it: when upstream
//! is live and every consumer downstream (through queues, tees and filters) answers the
//! [`LATEST_ONLY_QUERY`] (oscsink does; a filesink writing a take, an appsink or a fakesink do
//! not); otherwise it blocks.
//!
//! [`LATEST_ONLY_QUERY`]: crate::common::LATEST_ONLY_QUERY Events (caps, segment,
//! EOS, tags, gaps) travel through the same queue and keep their order with the states;
//! flushes clear it and reset the tracker.
//!
//! When the tracked pose sits at the edge of the trained range (90 % of the model's rotation,
//! lateral or depth shake range, [`range_fraction`]) for more than a second of stream time, an
//! element message `fernregress-range-edge` is posted once (fields `frame`, `fraction`,
//! `seconds`, `rotation-deg`, `translation-mm`, `advice`): the actor probably sits elsewhere
//! in the helmet than the model was trained for, and `ferncap align` should be run again. The
//! episode ends when the pose is back below 75 % or tracking is lost.
//!
//! Loss of tracking ([`ferncap_core::track`]): a frame without a usable face (a covered or
//! dark camera, another rig's frames, a view that repeats its pixels because its camera
//! stalled) is reported with `tracking=false` and a confidence near 0, on the first such frame
//! (a frozen view after 3 repeats); tracking restarts by itself and `tracking=true` comes back
//! after 3 good frames in a row. oscsink's `on-loss` says what is streamed meanwhile.
//!
//! LATENCY queries answer upstream's latency plus `processing-latency`, the per-frame budget.
//! The `reset` action signal makes the next frame start again from neutral at identity.
//!
//! ```text
//! gst-launch-1.0 … ! multicamsync ! undistort ! fernregress model=actor.ferns ! facefilter ! oscsink
//! ```
//!
//! [`StateRecord`]: ferncap_core::state::StateRecord
//! [`Tracker::track_frame`]: ferncap_core::track::Tracker::track_frame
//! [`range_fraction`]: ferncap_core::align::range_fraction

use gst::glib;
use gst::prelude::*;

mod handoff;
mod imp;

/// What fernregress does when its output queue is full (downstream is slower than upstream).
#[derive(Debug, Default, Eq, PartialEq, Ord, PartialOrd, Hash, Clone, Copy, glib::Enum)]
#[repr(u32)]
#[enum_type(name = "GstFerncapRegressLeaky")]
pub enum Leaky {
    /// `drop-oldest` when upstream is live (cameras) and every consumer asks for the newest
    /// state only (oscsink does); `block` otherwise (a take file, an appsink, a retrack).
    #[default]
    #[enum_value(
        name = "Auto: drop the oldest state when upstream is live (cameras) and every consumer \
                downstream asks for the newest state only (oscsink does); block otherwise, so \
                that a take file or an appsink gets every state",
        nick = "auto"
    )]
    Auto = 0,
    /// Drop the oldest undelivered state: a slow consumer never stalls the cameras.
    #[enum_value(
        name = "Drop the oldest undelivered state, so that a slow consumer never stalls \
                upstream",
        nick = "drop-oldest"
    )]
    DropOldest = 1,
    /// Wait for room: every frame is delivered, and a slow consumer slows upstream down.
    #[enum_value(
        name = "Block upstream until there is room: every frame is delivered",
        nick = "block"
    )]
    Block = 2,
}

glib::wrapper! {
    /// The `fernregress` element.
    pub struct FernRegress(ObjectSubclass<imp::FernRegress>)
        @extends gst::Element, gst::Object;
}

/// Registers `fernregress` with the plugin.
pub fn register(plugin: &gst::Plugin) -> Result<(), glib::BoolError> {
    Leaky::static_type().mark_as_plugin_api(gst::PluginAPIFlags::empty());
    gst::Element::register(
        Some(plugin),
        "fernregress",
        gst::Rank::NONE,
        FernRegress::static_type(),
    )
}
