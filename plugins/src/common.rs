//! What the elements share: caps names, the ground-truth meta and state buffers.

use ferncap_core::state::StateRecord;
use gst::glib;

/// Caps media type of the face-state stream: one JSON object and a newline per buffer.
pub const STATE_CAPS: &str = "application/x-ferncap-state";

/// Optional caps field on stacked multi-view frames: the number of views stacked top to
/// bottom (`height` is views × view height).
pub const VIEWS_FIELD: &str = "ferncap-views";

/// Name of the custom meta carrying the true face state of a rendered frame.
pub const TRUTH_META: &str = "FerncapTruthMeta";

/// Field of the truth meta's structure holding the [`StateRecord`] JSON line.
const TRUTH_FIELD: &str = "state";

/// Registers the truth meta (idempotent). Called from `plugin_init`.
pub fn register_truth_meta() {
    if !gst::meta::CustomMeta::is_registered(TRUTH_META) {
        gst::meta::CustomMeta::register(TRUTH_META, &[]);
    }
}

/// Attaches the true state to a buffer.
pub fn set_truth(buffer: &mut gst::BufferRef, record: &StateRecord) -> Result<(), glib::BoolError> {
    register_truth_meta();
    let mut meta = gst::meta::CustomMeta::add(buffer, TRUTH_META)?;
    meta.mut_structure()
        .set(TRUTH_FIELD, record.to_line().trim_end());
    Ok(())
}

/// The true state attached to a buffer: `None` without the meta, `Some(Err)` when the meta
/// is present but unreadable.
pub fn truth(buffer: &gst::BufferRef) -> Option<Result<StateRecord, String>> {
    if !gst::meta::CustomMeta::is_registered(TRUTH_META) {
        return None;
    }
    let meta = gst::meta::CustomMeta::from_buffer(buffer, TRUTH_META).ok()?;
    let line = match meta.structure().get::<String>(TRUTH_FIELD) {
        Ok(l) => l,
        Err(e) => return Some(Err(format!("truth meta has no state: {e}"))),
    };
    Some(StateRecord::from_line(&line).map_err(|e| e.to_string()))
}

/// Copies the truth meta from `src` to `dst`, if `src` has one.
pub fn copy_truth(src: &gst::BufferRef, dst: &mut gst::BufferRef) {
    if let Some(Ok(rec)) = truth(src) {
        let _ = set_truth(dst, &rec);
    }
}

/// Number of views of a stacked frame from its caps: the `ferncap-views` field when present.
pub fn views_from_caps(s: &gst::StructureRef) -> Option<u32> {
    s.get::<i32>(VIEWS_FIELD)
        .ok()
        .and_then(|v| u32::try_from(v).ok())
        .filter(|&v| v > 0)
}
