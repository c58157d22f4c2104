//! `takesrc`: replays a take file (JSON lines of face states) as a state stream.
//!
//! A PushSrc on `application/x-ferncap-state`. At start the whole take is checked line by line
//! ([`ferncap_core::take::TakeReader`]: every line parses, the blendshapes never change, and
//! `pts_ns` strictly increases on every line); a bad take fails the start with an error naming
//! the line. Each buffer is one line of the file, unchanged, so the states keep their recorded
//! `pts_ns` and timecodes.
//!
//! Buffer timestamps follow the recorded ones: the state recorded at `pts_ns = p` has PTS
//! `p − p₀` (p₀: the first state's), and lasts until the next state.
//!
//! * Not live (default): buffers are pushed as fast as downstream takes them; a synchronised
//!   sink (oscsink) still renders them at their time.
//! * `is-live=true`: each state is pushed when the clock reaches its time, as if it were
//!   being tracked now. Its PTS is then the running time it is pushed at (a live source's
//!   capture time), so the spacing of the recorded timestamps is kept. Downstream of it,
//!   `oscsink processing-deadline=0` sends each state as it comes: BaseSink's default
//!   deadline (20 ms) is added to the latency a live sink waits for, which would hold every
//!   datagram 20 ms (and block takesrc's push, so that its own wait never sleeps). Measured
//!   at a UDP receiver by `cargo bench -p ferncap-tests --bench replay`.
//!
//! Seeking (TIME, flushing or not) jumps to the first state at or after the position; EOS
//! follows the last state (or the segment's stop).
//!
//! ```text
//! gst-launch-1.0 takesrc location=take.jsonl is-live=true \
//!     ! oscsink host=192.168.1.20 processing-deadline=0
//! ```

use gst::glib;
use gst::prelude::*;

mod imp;

glib::wrapper! {
    /// The `takesrc` element.
    pub struct TakeSrc(ObjectSubclass<imp::TakeSrc>)
        @extends gst_base::PushSrc, gst_base::BaseSrc, gst::Element, gst::Object;
}

/// Registers `takesrc` with the plugin.
pub fn register(plugin: &gst::Plugin) -> Result<(), glib::BoolError> {
    gst::Element::register(
        Some(plugin),
        "takesrc",
        gst::Rank::NONE,
        TakeSrc::static_type(),
    )
}
