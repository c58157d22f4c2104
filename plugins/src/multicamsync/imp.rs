//! `multicamsync` implementation: a [`gst_base::Aggregator`] with request pads `sink_%u`.
//!
//! Output instants are spaced one frame of the first view apart. For each instant `t`
//! (running time) every view contributes the buffer whose running time lies in
//! `[t − d/2, t + d/2)`, where `d` is the frame duration; older buffers are dropped, newer ones
//! wait for their instant. A view with no buffer for `t` repeats its last frame:
//!
//! - non-live, the element waits until every view has data (or is EOS), so a view only
//!   repeats when its stream has a gap or has ended;
//! - live, the aggregator's deadline for `t` is `t` + upstream latency + `latency` + `timeout`
//!   (the `timeout` is this element's own share of the reported latency). A view with no frame
//!   by then is stalled: its last frame is repeated (black before its first frame), a warning
//!   is posted once per stall, and the repetition is counted.

use std::collections::BTreeMap;
use std::sync::{LazyLock, Mutex};

use ferncap_core::state::StateRecord;
use gst::glib;
use gst::prelude::*;
use gst::subclass::prelude::*;
use gst_base::prelude::*;
use gst_base::subclass::prelude::*;
use gst_video::prelude::*;

use crate::common::{self, lock};

static CAT: LazyLock<gst::DebugCategory> = LazyLock::new(|| {
    gst::DebugCategory::new(
        "multicamsync",
        gst::DebugColorFlags::empty(),
        Some("ferncap multi-camera synchroniser"),
    )
});

const DEFAULT_TIMEOUT: gst::ClockTime = gst::ClockTime::from_mseconds(100);
const MAX_TIMEOUT: gst::ClockTime = gst::ClockTime::from_seconds(60);
/// Frame spacing when the first view has no fixed framerate and its buffers no duration.
const FALLBACK_FRAME_DURATION: gst::ClockTime = gst::ClockTime::from_nseconds(33_333_333);

#[derive(Clone, Copy, Debug)]
struct Settings {
    timeout: gst::ClockTime,
}

impl Default for Settings {
    fn default() -> Self {
        Settings {
            timeout: DEFAULT_TIMEOUT,
        }
    }
}

/// The last real frame of a view, tightly packed.
struct LastFrame {
    width: usize,
    height: usize,
    pixels: Vec<u8>,
}

/// Bookkeeping of one view, keyed by its pad number (`sink_N`).
#[derive(Default)]
struct ViewState {
    /// Video info of the caps last processed on this pad.
    info: Option<gst_video::VideoInfo>,
    last: Option<LastFrame>,
    /// Ground truth of the last real frame (used for view 0 when it repeats).
    last_truth: Option<StateRecord>,
    /// Running time of the last real frame.
    last_rt: Option<gst::ClockTime>,
    repeated: u64,
    dropped: u64,
    stalled: bool,
    eos_reported: bool,
    warned_untimed: bool,
    warned_bad_buffer: bool,
}

/// The negotiated output.
#[derive(Clone)]
struct Layout {
    views: usize,
    width: usize,
    /// Height of one view.
    height: usize,
    out_info: gst_video::VideoInfo,
    /// From the output framerate; `None` for a variable framerate.
    frame_duration: Option<gst::ClockTime>,
}

#[derive(Default)]
struct State {
    views: BTreeMap<u32, ViewState>,
    layout: Option<Layout>,
    /// Running time of the next output instant, once the first one is known.
    next_rt: Option<gst::ClockTime>,
    /// Duration of view 0's last buffer (for variable framerates).
    observed_duration: Option<gst::ClockTime>,
    frames_out: u64,
    /// The camera timecode of the last output frame (from the first view whose frame had a
    /// `GstVideoTimeCodeMeta`), counted on by a frame when no fresh frame carries one.
    last_timecode: Option<gst_video::ValidVideoTimeCode>,
}

/// What a view has for the current instant.
#[derive(Clone, Copy, Debug)]
enum Head {
    /// A buffer whose running time matches the instant.
    Match(gst::ClockTime),
    /// A buffer without timestamp: used as it comes.
    Untimed,
    /// The next buffer belongs to a later instant (this view has a gap).
    Future(gst::ClockTime),
    /// No buffer yet.
    Empty,
    /// No buffer and EOS.
    Eos,
}

enum BufTime {
    At(gst::ClockTime),
    Untimed,
    Outside,
}

/// The output frame of one instant and what the views said about it.
struct Composed {
    notices: Vec<Notice>,
    /// View 0's ground truth (of its fresh frame, else of its last one).
    truth: Option<StateRecord>,
    /// The first fresh frame's camera timecode.
    timecode: Option<gst_video::ValidVideoTimeCode>,
    /// View 0's buffer duration, when it had one.
    observed: Option<gst::ClockTime>,
    /// A view whose frame came before its caps.
    fatal: Option<String>,
}

/// Messages to post once the state lock is released.
enum Notice {
    Stalled {
        pad: String,
        view: usize,
        silent_for: Option<gst::ClockTime>,
        timeout: gst::ClockTime,
    },
    Recovered {
        pad: String,
        repeated: u64,
    },
    Ended {
        pad: String,
    },
    BadBuffer {
        pad: String,
        reason: String,
    },
    Untimed {
        pad: String,
    },
}

#[derive(Default)]
pub struct MultiCamSync {
    settings: Mutex<Settings>,
    state: Mutex<State>,
}

#[glib::object_subclass]
impl ObjectSubclass for MultiCamSync {
    const NAME: &'static str = "GstMultiCamSync";
    type Type = super::MultiCamSync;
    type ParentType = gst_base::Aggregator;
}

fn pad_number(pad: &impl IsA<gst::Pad>) -> Option<u32> {
    pad.as_ref()
        .name()
        .strip_prefix("sink_")
        .and_then(|n| n.parse().ok())
}

fn buffer_running_time(pad: &gst_base::AggregatorPad, buf: &gst::BufferRef) -> BufTime {
    let Some(ts) = buf.pts().or(buf.dts()) else {
        return BufTime::Untimed;
    };
    let segment = pad.segment();
    let Some(seg) = segment.downcast_ref::<gst::ClockTime>() else {
        return BufTime::Untimed;
    };
    match seg.to_running_time(ts) {
        Some(rt) => BufTime::At(rt),
        None => BufTime::Outside,
    }
}

fn fps_duration(fps: gst::Fraction) -> Option<gst::ClockTime> {
    let (n, d) = (fps.numer(), fps.denom());
    if n <= 0 || d <= 0 {
        return None;
    }
    let ns = 1_000_000_000u128 * d as u128 / n as u128;
    u64::try_from(ns)
        .ok()
        .filter(|&ns| ns > 0)
        .map(gst::ClockTime::from_nseconds)
}

/// Copies one GRAY8 frame into its band of the output and keeps a packed copy of it.
fn copy_fresh(
    buf: &gst::BufferRef,
    info: &gst_video::VideoInfo,
    (w, h): (usize, usize),
    band: &mut [u8],
    ostride: usize,
    last: &mut Option<LastFrame>,
) -> Result<(), String> {
    if (info.width() as usize, info.height() as usize) != (w, h) {
        return Err(format!(
            "frame is {}x{} but the output expects {w}x{h} views",
            info.width(),
            info.height()
        ));
    }
    let frame = gst_video::VideoFrameRef::from_buffer_ref_readable(buf, info).map_err(|_| {
        format!(
            "buffer of {} bytes is too small for a {w}x{h} GRAY8 frame ({} bytes)",
            buf.size(),
            info.size()
        )
    })?;
    let stride =
        usize::try_from(frame.plane_stride()[0]).map_err(|_| "negative row stride".to_string())?;
    let src = frame
        .plane_data(0)
        .map_err(|e| format!("unreadable frame: {e}"))?;
    let keep = last.get_or_insert_with(|| LastFrame {
        width: w,
        height: h,
        pixels: Vec::new(),
    });
    keep.width = w;
    keep.height = h;
    keep.pixels.resize(w * h, 0);
    for y in 0..h {
        let row = src
            .get(y * stride..y * stride + w)
            .ok_or_else(|| "frame rows exceed the buffer".to_string())?;
        let out = band
            .get_mut(y * ostride..(y + 1) * ostride)
            .ok_or_else(|| "output band too small".to_string())?;
        out[..w].copy_from_slice(row);
        out[w..].fill(0);
        keep.pixels[y * w..(y + 1) * w].copy_from_slice(row);
    }
    Ok(())
}

/// Fills a band with the last frame of a view, or black.
fn copy_repeat(last: Option<&LastFrame>, (w, h): (usize, usize), band: &mut [u8], ostride: usize) {
    match last.filter(|l| l.width == w && l.height == h && l.pixels.len() == w * h) {
        Some(l) => {
            for (y, out) in band.chunks_exact_mut(ostride).take(h).enumerate() {
                out[..w].copy_from_slice(&l.pixels[y * w..(y + 1) * w]);
                out[w..].fill(0);
            }
        }
        None => band.fill(0),
    }
}

impl MultiCamSync {
    /// Sink pads in view order (by pad number).
    fn sink_pads_sorted(&self) -> Vec<(u32, gst_base::AggregatorPad)> {
        let mut pads: Vec<_> = self
            .obj()
            .sink_pads()
            .into_iter()
            .filter_map(|p| {
                let n = pad_number(&p)?;
                p.downcast::<gst_base::AggregatorPad>().ok().map(|p| (n, p))
            })
            .collect();
        pads.sort_by_key(|(n, _)| *n);
        pads
    }

    /// The stacked output caps from the views' caps: `Ok(None)` while no view has caps,
    /// `Err` with a message when the views differ in size.
    fn stacked_caps(
        pads: &[(u32, gst_base::AggregatorPad)],
        state: &State,
    ) -> Result<Option<gst::Caps>, String> {
        let mut reference: Option<(String, &gst_video::VideoInfo)> = None;
        for (num, pad) in pads {
            let Some(info) = state.views.get(num).and_then(|v| v.info.as_ref()) else {
                continue;
            };
            match &reference {
                None => reference = Some((pad.name().to_string(), info)),
                Some((ref_name, ref_info)) => {
                    if (info.width(), info.height()) != (ref_info.width(), ref_info.height()) {
                        return Err(format!(
                            "every view must have the same size, but {ref_name} is {}x{} and {} is {}x{}",
                            ref_info.width(),
                            ref_info.height(),
                            pad.name(),
                            info.width(),
                            info.height()
                        ));
                    }
                }
            }
        }
        let Some((_, info)) = reference else {
            return Ok(None);
        };
        let views = pads.len() as u64;
        let height = u64::from(info.height()) * views;
        let (Ok(width), Ok(height), Ok(views)) = (
            i32::try_from(info.width()),
            i32::try_from(height),
            i32::try_from(views),
        ) else {
            return Err(format!(
                "{views} views of {}x{} do not fit in one frame",
                info.width(),
                info.height()
            ));
        };
        Ok(Some(
            gst::Caps::builder("video/x-raw")
                .field("format", "GRAY8")
                .field("width", width)
                .field("height", height)
                .field("framerate", info.fps())
                .field("pixel-aspect-ratio", info.par())
                .field(common::VIEWS_FIELD, views)
                .build(),
        ))
    }

    fn stats(&self) -> gst::Structure {
        let pads = self.sink_pads_sorted();
        let state = lock(&self.state);
        let mut s = gst::Structure::builder("multicamsync-stats")
            .field("views", pads.len() as u32)
            .field("frames", state.frames_out)
            .build();
        for (num, _) in &pads {
            let v = state.views.get(num);
            s.set(
                format!("repeated-{num}").as_str(),
                v.map_or(0u64, |v| v.repeated),
            );
            s.set(
                format!("dropped-{num}").as_str(),
                v.map_or(0u64, |v| v.dropped),
            );
            s.set(
                format!("stalled-{num}").as_str(),
                v.is_some_and(|v| v.stalled),
            );
        }
        s
    }

    fn update_latency(&self) {
        let timeout = lock(&self.settings).timeout;
        self.obj().set_latency(timeout, timeout);
    }

    /// The first output instant: the running time of the first view's queued buffer (the
    /// first camera is the reference), else the earliest one queued on any view.
    fn first_instant(pads: &[(u32, gst_base::AggregatorPad)]) -> Option<gst::ClockTime> {
        let head = |p: &gst_base::AggregatorPad| {
            let buf = p.peek_buffer()?;
            match buffer_running_time(p, &buf) {
                BufTime::At(rt) => Some(rt),
                _ => None,
            }
        };
        pads.first()
            .and_then(|(_, p)| head(p))
            .or_else(|| pads.iter().filter_map(|(_, p)| head(p)).min())
    }

    fn post(&self, notices: Vec<Notice>) {
        for n in notices {
            match n {
                Notice::Stalled {
                    pad,
                    view,
                    silent_for,
                    timeout,
                } => {
                    let details = gst::Structure::builder("multicamsync-stall")
                        .field("pad", pad.as_str())
                        .field("view", view as u32)
                        .build();
                    match silent_for {
                        Some(d) => gst::element_imp_warning!(
                            self,
                            gst::ResourceError::Read,
                            (
                                "Camera on {pad} stalled: no frame for {} ms; repeating its last frame",
                                d.mseconds()
                            ),
                            ["view {view}, timeout {timeout}"],
                            details: details
                        ),
                        None => gst::element_imp_warning!(
                            self,
                            gst::ResourceError::Read,
                            ("Camera on {pad} has delivered no frame yet; its view is black"),
                            ["view {view}, timeout {timeout}"],
                            details: details
                        ),
                    }
                }
                Notice::Recovered { pad, repeated } => gst::element_imp_info!(
                    self,
                    gst::ResourceError::Read,
                    ("Camera on {pad} delivers frames again ({repeated} repeated frames so far)"),
                    ["{pad} recovered after a stall; {repeated} of its frames were repeated"]
                ),
                Notice::Ended { pad } => gst::element_imp_info!(
                    self,
                    gst::StreamError::Failed,
                    ("Camera on {pad} ended (EOS); repeating its last frame until every camera has ended"),
                    ["{pad} is EOS; its view repeats its last frame until every view is EOS"]
                ),
                Notice::BadBuffer { pad, reason } => gst::element_imp_warning!(
                    self,
                    gst::StreamError::Format,
                    ("Unusable frame on {pad}: {reason}; repeating its last frame")
                ),
                Notice::Untimed { pad } => gst::element_imp_warning!(
                    self,
                    gst::StreamError::Format,
                    ("Frames on {pad} have no timestamps; they cannot be aligned and are used as they come")
                ),
            }
        }
    }
    /// Phase 1 of [`AggregatorImpl::aggregate`]: what each view has for instant `t`
    /// ([`Head`]), stale buffers dropped on the way. When every view jumps ahead (a common
    /// gap, not on a timeout), skips to the next instant on the grid (step `d`) that has data.
    /// Returns the heads and the instant they are for; EOS when every view is; NEED_DATA
    /// while a view has nothing yet (not on a timeout).
    fn select_heads(
        &self,
        pads: &[(u32, gst_base::AggregatorPad)],
        state: &mut State,
        mut t: gst::ClockTime,
        d: gst::ClockTime,
        timeout: bool,
    ) -> Result<(Vec<Head>, gst::ClockTime), gst::FlowError> {
        let half = i128::from(d.nseconds() / 2);
        let mut heads = Vec::with_capacity(pads.len());
        loop {
            heads.clear();
            for (num, pad) in pads {
                let view = state.views.entry(*num).or_default();
                let head = loop {
                    let Some(buf) = pad.peek_buffer() else {
                        break if pad.is_eos() { Head::Eos } else { Head::Empty };
                    };
                    match buffer_running_time(pad, &buf) {
                        BufTime::Untimed => break Head::Untimed,
                        BufTime::Outside => {
                            gst::debug!(CAT, obj = pad, "Dropping buffer outside the segment");
                            pad.drop_buffer();
                            view.dropped += 1;
                        }
                        BufTime::At(rt) => {
                            let diff = i128::from(rt.nseconds()) - i128::from(t.nseconds());
                            if diff < -half {
                                gst::debug!(
                                    CAT,
                                    obj = pad,
                                    "Dropping frame at {rt}: too late for instant {t}"
                                );
                                pad.drop_buffer();
                                view.dropped += 1;
                            } else if diff < half {
                                break Head::Match(rt);
                            } else {
                                break Head::Future(rt);
                            }
                        }
                    }
                };
                heads.push(head);
            }
            if heads.iter().all(|h| matches!(h, Head::Eos)) {
                return Err(gst::FlowError::Eos);
            }
            if !timeout && heads.iter().any(|h| matches!(h, Head::Empty)) {
                // Wait for the missing views (non-live), or for the deadline (live).
                return Err(gst_base::AGGREGATOR_FLOW_NEED_DATA);
            }
            let any_match = heads
                .iter()
                .any(|h| matches!(h, Head::Match(_) | Head::Untimed));
            let earliest_future = heads
                .iter()
                .filter_map(|h| match h {
                    Head::Future(rt) => Some(*rt),
                    _ => None,
                })
                .min();
            match earliest_future {
                Some(f) if !timeout && !any_match => {
                    // Every view jumps ahead (a common gap): skip to the next instant on
                    // the grid that has data rather than emit a run of repeated frames.
                    let step = d.nseconds().max(1);
                    let k = (f.nseconds() - t.nseconds() + step / 2) / step;
                    t += gst::ClockTime::from_nseconds(k.max(1) * step);
                    gst::debug!(CAT, imp = self, "Skipping ahead to instant {t}");
                }
                _ => break,
            }
        }
        Ok((heads, t))
    }

    /// Phase 2 of [`AggregatorImpl::aggregate`]: the stacked output frame for instant `t`,
    /// one band per view ([`Self::compose_view`]), with what the views said about it.
    fn compose(
        &self,
        pads: &[(u32, gst_base::AggregatorPad)],
        heads: &[Head],
        state: &mut State,
        layout: &Layout,
        t: gst::ClockTime,
        timeout: gst::ClockTime,
    ) -> Result<(gst::Buffer, Composed), gst::FlowError> {
        let out_info = &layout.out_info;
        let (w, h) = (layout.width, layout.height);
        let ostride = out_info.stride()[0] as usize;
        let ooffset = out_info.offset()[0];
        let band_len = h * ostride;
        let mut outbuf = gst::Buffer::with_size(out_info.size()).map_err(|_| {
            gst::error!(CAT, imp = self, "Cannot allocate {} bytes", out_info.size());
            gst::FlowError::Error
        })?;
        let mut out = Composed {
            notices: Vec::new(),
            truth: None,
            timecode: None,
            observed: None,
            fatal: None,
        };
        {
            let Some(outref) = outbuf.get_mut() else {
                return Err(gst::FlowError::Error);
            };
            let mut map = outref.map_writable().map_err(|_| gst::FlowError::Error)?;
            let data = map.as_mut_slice();
            for (k, ((num, pad), head)) in pads.iter().zip(heads).enumerate() {
                let start = ooffset + k * band_len;
                let Some(band) = data.get_mut(start..start + band_len) else {
                    return Err(gst::FlowError::Error);
                };
                let view = state.views.entry(*num).or_default();
                if let Err(pad) = Self::compose_view(
                    view,
                    pad,
                    head,
                    k,
                    (w, h, ostride),
                    band,
                    t,
                    timeout,
                    &mut out,
                ) {
                    out.fatal = Some(pad);
                    break;
                }
            }
        }
        Ok((outbuf, out))
    }

    /// One view's band of the output frame: its fresh frame for the instant, or its last one
    /// repeated (noting stalls, ends, unusable and untimed frames in `out`). `Err`: the pad
    /// whose frame came before its caps.
    #[allow(clippy::too_many_arguments)]
    fn compose_view(
        view: &mut ViewState,
        pad: &gst_base::AggregatorPad,
        head: &Head,
        k: usize,
        (w, h, ostride): (usize, usize, usize),
        band: &mut [u8],
        t: gst::ClockTime,
        timeout: gst::ClockTime,
        out: &mut Composed,
    ) -> Result<(), String> {
        let mut fresh = false;
        if let Head::Match(_) | Head::Untimed = head {
            let rt = match head {
                Head::Match(rt) => Some(*rt),
                _ => None,
            };
            if rt.is_none() && !view.warned_untimed {
                view.warned_untimed = true;
                out.notices.push(Notice::Untimed {
                    pad: pad.name().to_string(),
                });
            }
            if let Some(buf) = pad.pop_buffer() {
                let Some(info) = view.info.as_ref() else {
                    return Err(pad.name().to_string());
                };
                match copy_fresh(&buf, info, (w, h), band, ostride, &mut view.last) {
                    Ok(()) => {
                        fresh = true;
                        view.last_rt = rt.or(view.last_rt);
                        view.last_truth = common::truth(&buf).and_then(Result::ok);
                        if out.timecode.is_none() {
                            out.timecode =
                                buf.meta::<gst_video::VideoTimeCodeMeta>().map(|m| m.tc());
                        }
                        if k == 0 && buf.duration().is_some() {
                            out.observed = buf.duration();
                        }
                        if view.stalled {
                            view.stalled = false;
                            out.notices.push(Notice::Recovered {
                                pad: pad.name().to_string(),
                                repeated: view.repeated,
                            });
                        }
                    }
                    Err(reason) => {
                        gst::warning!(CAT, obj = pad, "Unusable frame: {reason}");
                        if !view.warned_bad_buffer {
                            view.warned_bad_buffer = true;
                            out.notices.push(Notice::BadBuffer {
                                pad: pad.name().to_string(),
                                reason,
                            });
                        }
                    }
                }
            }
        }
        if !fresh {
            copy_repeat(view.last.as_ref(), (w, h), band, ostride);
            view.repeated += 1;
            match head {
                Head::Empty if !view.stalled => {
                    view.stalled = true;
                    out.notices.push(Notice::Stalled {
                        pad: pad.name().to_string(),
                        view: k,
                        silent_for: view.last_rt.map(|l| t.saturating_sub(l)),
                        timeout,
                    });
                }
                Head::Eos if !view.eos_reported => {
                    view.eos_reported = true;
                    out.notices.push(Notice::Ended {
                        pad: pad.name().to_string(),
                    });
                }
                Head::Future(rt) => {
                    gst::debug!(CAT, obj = pad, "No frame for instant {t} (next at {rt})");
                }
                _ => {}
            }
        }
        if k == 0 {
            out.truth = view.last_truth.clone();
        }
        Ok(())
    }

    /// Phase 3 of [`AggregatorImpl::aggregate`]: advances to the next instant, labels the
    /// frame (timestamps, view 0's truth, the cameras' timecode), posts the notices and
    /// pushes it.
    fn finish(
        &self,
        mut state: std::sync::MutexGuard<'_, State>,
        mut outbuf: gst::Buffer,
        composed: Composed,
        t: gst::ClockTime,
        d: gst::ClockTime,
        timeout: bool,
    ) -> Result<gst::FlowSuccess, gst::FlowError> {
        let Composed {
            notices,
            truth,
            timecode,
            observed,
            ..
        } = composed;
        if observed.is_some() {
            state.observed_duration = observed;
        }
        state.next_rt = Some(t + d);
        state.frames_out += 1;
        // The cameras' timecode: the first fresh frame's, else the last one counted on (a
        // stalled camera's repeated frame is the next frame of the timeline).
        let timecode = timecode.or_else(|| {
            state.last_timecode.clone().map(|mut tc| {
                tc.increment_frame();
                tc
            })
        });
        state.last_timecode.clone_from(&timecode);
        drop(state);

        let segment = self.obj().src_pad().segment();
        let time_segment = segment.downcast_ref::<gst::ClockTime>();
        let pts = time_segment
            .and_then(|s| s.position_from_running_time(t))
            .unwrap_or(t);
        if let Some(outref) = outbuf.get_mut() {
            outref.set_pts(pts);
            outref.set_duration(d);
            if let Some(rec) = &truth
                && let Err(e) = common::set_truth(outref, rec)
            {
                gst::warning!(CAT, imp = self, "Cannot attach the truth meta: {e}");
            }
            if let Some(tc) = &timecode {
                gst_video::VideoTimeCodeMeta::add(outref, tc);
            }
        }
        self.post(notices);
        gst::trace!(
            CAT,
            imp = self,
            "Output frame at {pts} (instant {t}, timeout {timeout})"
        );
        self.obj().selected_samples(pts, None, d, None);
        let res = self.obj().finish_buffer(outbuf);
        if time_segment.is_some() {
            self.obj().set_position(pts + d);
        }
        res
    }
}

impl ObjectImpl for MultiCamSync {
    fn constructed(&self) {
        self.parent_constructed();
        self.update_latency();
    }

    fn properties() -> &'static [glib::ParamSpec] {
        static PROPERTIES: LazyLock<Vec<glib::ParamSpec>> = LazyLock::new(|| {
            vec![
                glib::ParamSpecUInt64::builder("timeout")
                    .nick("Stall timeout")
                    .blurb(
                        "How long (ns) past its expected arrival a live camera's frame is waited \
                         for before the camera counts as stalled and its last frame is repeated \
                         (black before its first frame). Part of the reported latency, on top of \
                         the upstream latency and the 'latency' property",
                    )
                    .maximum(MAX_TIMEOUT.nseconds())
                    .default_value(DEFAULT_TIMEOUT.nseconds())
                    .mutable_playing()
                    .build(),
                glib::ParamSpecBoxed::builder::<gst::Structure>("stats")
                    .nick("Statistics")
                    .blurb(
                        "Per-view counters: repeated-N (frames of sink_N repeated because it was \
                         late, stalled, had a gap or had ended), dropped-N (frames of sink_N too \
                         late for their instant), stalled-N (sink_N is stalled now), plus views \
                         and frames (output frames)",
                    )
                    .read_only()
                    .build(),
            ]
        });
        &PROPERTIES
    }

    fn set_property(&self, _id: usize, value: &glib::Value, pspec: &glib::ParamSpec) {
        if pspec.name() == "timeout" {
            let ns = value.get::<u64>().unwrap_or(DEFAULT_TIMEOUT.nseconds());
            let timeout = gst::ClockTime::from_nseconds(ns);
            gst::info!(CAT, imp = self, "Stall timeout set to {timeout}");
            lock(&self.settings).timeout = timeout;
            self.update_latency();
        }
    }

    fn property(&self, _id: usize, pspec: &glib::ParamSpec) -> glib::Value {
        match pspec.name() {
            "timeout" => lock(&self.settings).timeout.nseconds().to_value(),
            "stats" => self.stats().to_value(),
            _ => {
                gst::warning!(CAT, imp = self, "Unknown property {}", pspec.name());
                pspec.default_value().clone()
            }
        }
    }
}

impl GstObjectImpl for MultiCamSync {}

impl ElementImpl for MultiCamSync {
    fn metadata() -> Option<&'static gst::subclass::ElementMetadata> {
        static METADATA: LazyLock<gst::subclass::ElementMetadata> = LazyLock::new(|| {
            gst::subclass::ElementMetadata::new(
                "Multi-camera synchroniser",
                "Video/Combiner",
                "Aligns the frames of several GRAY8 cameras by running time and stacks them \
                 top to bottom (sink_0 first) into one multi-view frame; a late, stalled or \
                 ended camera repeats its last frame",
                "ferncap developers",
            )
        });
        Some(&*METADATA)
    }

    fn pad_templates() -> &'static [gst::PadTemplate] {
        static TEMPLATES: LazyLock<Vec<gst::PadTemplate>> = LazyLock::new(|| {
            let sink_caps = common::gray8_caps();
            let src_caps = gst_video::VideoCapsBuilder::new()
                .format(gst_video::VideoFormat::Gray8)
                .field(common::VIEWS_FIELD, gst::IntRange::new(1, i32::MAX))
                .build();
            let mut templates = Vec::new();
            if let Ok(t) = gst::PadTemplate::with_gtype(
                "src",
                gst::PadDirection::Src,
                gst::PadPresence::Always,
                &src_caps,
                gst_base::AggregatorPad::static_type(),
            ) {
                templates.push(t);
            }
            if let Ok(t) = gst::PadTemplate::with_gtype(
                "sink_%u",
                gst::PadDirection::Sink,
                gst::PadPresence::Request,
                &sink_caps,
                gst_base::AggregatorPad::static_type(),
            ) {
                templates.push(t);
            }
            templates
        });
        TEMPLATES.as_ref()
    }

    fn request_new_pad(
        &self,
        templ: &gst::PadTemplate,
        name: Option<&str>,
        caps: Option<&gst::Caps>,
    ) -> Option<gst::Pad> {
        let pad = self.parent_request_new_pad(templ, name, caps)?;
        gst::debug!(CAT, imp = self, "Added view pad {}", pad.name());
        self.obj().src_pad().mark_reconfigure();
        Some(pad)
    }

    fn release_pad(&self, pad: &gst::Pad) {
        if let Some(n) = pad_number(pad) {
            lock(&self.state).views.remove(&n);
        }
        gst::debug!(CAT, imp = self, "Released view pad {}", pad.name());
        self.parent_release_pad(pad);
        self.obj().src_pad().mark_reconfigure();
    }
}

impl AggregatorImpl for MultiCamSync {
    fn start(&self) -> Result<(), gst::ErrorMessage> {
        *lock(&self.state) = State::default();
        self.update_latency();
        self.parent_start()
    }

    fn flush(&self) -> Result<gst::FlowSuccess, gst::FlowError> {
        {
            let mut state = lock(&self.state);
            state.next_rt = None;
            for v in state.views.values_mut() {
                v.stalled = false;
                v.eos_reported = false;
                v.last_rt = None;
            }
        }
        self.parent_flush()
    }

    fn sink_event(&self, pad: &gst_base::AggregatorPad, event: gst::Event) -> bool {
        match event.view() {
            gst::EventView::Caps(c) => {
                let caps = c.caps();
                let info = match gst_video::VideoInfo::from_caps(caps) {
                    Ok(info) => info,
                    Err(_) => {
                        gst::element_imp_error!(
                            self,
                            gst::CoreError::Negotiation,
                            ("{} received unusable caps {caps}", pad.name())
                        );
                        return false;
                    }
                };
                gst::debug!(CAT, obj = pad, "View caps {caps}");
                if let Some(n) = pad_number(pad) {
                    lock(&self.state).views.entry(n).or_default().info = Some(info);
                }
                self.obj().src_pad().mark_reconfigure();
            }
            gst::EventView::Segment(s) => {
                let format = s.segment().format();
                if format != gst::Format::Time {
                    gst::element_imp_error!(
                        self,
                        gst::StreamError::Format,
                        (
                            "{} received a segment in {format:?} format; views are aligned by running time and need TIME segments",
                            pad.name()
                        )
                    );
                    return false;
                }
            }
            _ => {}
        }
        self.parent_sink_event(pad, event)
    }

    fn sink_query(&self, pad: &gst_base::AggregatorPad, query: &mut gst::QueryRef) -> bool {
        if let gst::QueryViewMut::Caps(q) = query.view_mut() {
            let templ = pad.pad_template_caps();
            // Prefer the size the other views already have, so that an upstream scaler
            // picks it; any size stays acceptable so that a mismatch gets a clear error.
            let other = {
                let me = pad_number(pad);
                let state = lock(&self.state);
                state
                    .views
                    .iter()
                    .filter(|(n, _)| Some(**n) != me)
                    .find_map(|(_, v)| v.info.as_ref().map(|i| (i.width(), i.height())))
            };
            let mut caps = gst::Caps::new_empty();
            if let Some((w, h)) = other
                && let (Ok(w), Ok(h)) = (i32::try_from(w), i32::try_from(h))
            {
                let mut preferred = templ.clone();
                for s in preferred.make_mut().iter_mut() {
                    s.set("width", w);
                    s.set("height", h);
                }
                caps.merge(preferred);
            }
            caps.merge(templ);
            let res = match q.filter() {
                Some(f) => f.intersect_with_mode(&caps, gst::CapsIntersectMode::First),
                None => caps,
            };
            q.set_result(&res);
            return true;
        }
        self.parent_sink_query(pad, query)
    }

    fn src_query(&self, query: &mut gst::QueryRef) -> bool {
        if let gst::QueryViewMut::Caps(q) = query.view_mut() {
            let pads = self.sink_pads_sorted();
            let caps = {
                let state = lock(&self.state);
                Self::stacked_caps(&pads, &state).ok().flatten()
            }
            .unwrap_or_else(|| self.obj().src_pad().pad_template_caps());
            let res = match q.filter() {
                Some(f) => f.intersect_with_mode(&caps, gst::CapsIntersectMode::First),
                None => caps,
            };
            q.set_result(&res);
            return true;
        }
        self.parent_src_query(query)
    }

    fn update_src_caps(&self, downstream: &gst::Caps) -> Result<gst::Caps, gst::FlowError> {
        let pads = self.sink_pads_sorted();
        let stacked = {
            let state = lock(&self.state);
            Self::stacked_caps(&pads, &state)
        };
        let caps = match stacked {
            Ok(Some(caps)) => caps,
            Ok(None) => return Err(gst_base::AGGREGATOR_FLOW_NEED_DATA),
            Err(msg) => {
                gst::element_imp_error!(
                    self,
                    gst::CoreError::Negotiation,
                    ("Cannot stack the camera views: {msg}")
                );
                return Err(gst::FlowError::NotNegotiated);
            }
        };
        let res = caps.intersect_with_mode(downstream, gst::CapsIntersectMode::First);
        if res.is_empty() {
            gst::element_imp_error!(
                self,
                gst::CoreError::Negotiation,
                ("Downstream does not accept the stacked frame {caps}"),
                ["downstream accepts {downstream}"]
            );
            return Err(gst::FlowError::NotNegotiated);
        }
        gst::debug!(CAT, imp = self, "Output caps {res}");
        Ok(res)
    }

    fn negotiated_src_caps(&self, caps: &gst::Caps) -> Result<(), gst::LoggableError> {
        let info = gst_video::VideoInfo::from_caps(caps)
            .map_err(|_| gst::loggable_error!(CAT, "Unusable output caps {caps}"))?;
        let pads = self.sink_pads_sorted().len().max(1);
        let views = caps
            .structure(0)
            .and_then(common::views_from_caps)
            .map_or(pads, |v| v as usize);
        let height = info.height() as usize / views;
        if height == 0 || height * views != info.height() as usize {
            return Err(gst::loggable_error!(
                CAT,
                "Output height {} is not {views} views",
                info.height()
            ));
        }
        let layout = Layout {
            views,
            width: info.width() as usize,
            height,
            frame_duration: fps_duration(info.fps()),
            out_info: info,
        };
        gst::info!(
            CAT,
            imp = self,
            "Stacking {views} views of {}x{height}",
            layout.width
        );
        lock(&self.state).layout = Some(layout);
        self.parent_negotiated_src_caps(caps)
    }

    fn next_time(&self) -> Option<gst::ClockTime> {
        if let Some(t) = lock(&self.state).next_rt {
            return Some(t);
        }
        Self::first_instant(&self.sink_pads_sorted())
    }

    fn aggregate(&self, timeout: bool) -> Result<gst::FlowSuccess, gst::FlowError> {
        let pads = self.sink_pads_sorted();
        if pads.is_empty() {
            return Err(gst_base::AGGREGATOR_FLOW_NEED_DATA);
        }
        if pads.iter().all(|(_, p)| !p.has_buffer() && p.is_eos()) {
            gst::debug!(CAT, imp = self, "All views are EOS");
            return Err(gst::FlowError::Eos);
        }
        let settings = *lock(&self.settings);
        let mut state = lock(&self.state);

        let Some(layout) = state.layout.clone().filter(|l| l.views == pads.len()) else {
            // Not negotiated yet, or the set of views changed: negotiate first.
            if let Some((_, pad)) = pads.iter().find(|(n, p)| {
                p.has_buffer() && state.views.get(n).is_none_or(|v| v.info.is_none())
            }) {
                drop(state);
                gst::element_imp_error!(
                    self,
                    gst::CoreError::Negotiation,
                    ("{} received a frame before its caps", pad.name())
                );
                return Err(gst::FlowError::NotNegotiated);
            }
            self.obj().src_pad().mark_reconfigure();
            return Err(gst_base::AGGREGATOR_FLOW_NEED_DATA);
        };

        let d = layout
            .frame_duration
            .or(state.observed_duration)
            .unwrap_or(FALLBACK_FRAME_DURATION);
        let t = match state.next_rt {
            Some(t) => t,
            None => match Self::first_instant(&pads) {
                Some(t) => t,
                None if pads.iter().any(|(_, p)| p.has_buffer()) => gst::ClockTime::ZERO,
                None => return Err(gst_base::AGGREGATOR_FLOW_NEED_DATA),
            },
        };

        let (heads, t) = self.select_heads(&pads, &mut state, t, d, timeout)?;
        let (outbuf, composed) =
            self.compose(&pads, &heads, &mut state, &layout, t, settings.timeout)?;
        if let Some(pad) = composed.fatal {
            drop(state);
            gst::element_imp_error!(
                self,
                gst::CoreError::Negotiation,
                ("{pad} received a frame before its caps")
            );
            return Err(gst::FlowError::NotNegotiated);
        }
        self.finish(state, outbuf, composed, t, d, timeout)
    }
}
