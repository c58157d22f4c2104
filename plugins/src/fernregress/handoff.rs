//! fernregress's hand-over from the sink pad's chain function (which tracks) to the source
//! pad's task (which pushes): a bounded queue of states and serialized events, and the task.
//!
//! The queue holds states (buffers) and serialized events in stream order. Only buffers count
//! towards `queue-size` and only buffers are ever dropped, so caps, segments and EOS are never
//! lost. [`Handoff::set_flushing`] is the one place the queue starts or stops flushing: a
//! flush (FLUSH_START from any thread, deactivation of either pad) empties it and wakes every
//! waiter; FLUSH_STOP and the activation of the source pad clear it again (and forget the last
//! downstream flow error), then the element (re)starts the task. A downstream flow error is
//! kept and returned to upstream by the next chain call ([`Handoff::status`]), as a queue
//! does.
//!
//! # Why not a BaseTransform and a stock `queue leaky=downstream`
//!
//! Tracking could run in a `BaseTransform::transform` on the upstream thread with a
//! `queue max-size-buffers=2 leaky=downstream` after it; the queue would hand over to its own
//! thread and drop the oldest buffers when full, as `leaky=drop-oldest` does here. It would
//! not do the whole job, which is why the element keeps its own hand-over:
//!
//! * `leaky=auto` decides per stream, at each caps event, from whether upstream is live and
//!   whether every consumer asked for the newest state only
//!   ([`crate::common::LATEST_ONLY_QUERY`]); a stock queue's `leaky` is fixed when the
//!   pipeline is written, so file replays would drop states (or live capture would back up)
//!   unless every launch line chose right;
//! * drops are counted in fernregress's `dropped` property and reported once on the bus with
//!   what to do about them; a queue's drops are visible only as its `overrun` signal;
//! * the state stream's latency includes the tracker's `processing-latency`, answered by the
//!   element that knows it; with a separate queue the two would be configured apart;
//! * a GAP buffer with no frame becomes a GAP event in the queue, in order with the states.
//!
//! Under a slow consumer both would deliver the newest states and drop the oldest without
//! blocking upstream, and both would add at most `queue-size` waiting states to the latency,
//! so the stock pair is expected to behave alike where its fixed policy is the right one.
//! That is the analysis, not a measurement: the two were not run side by side.

use std::collections::VecDeque;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Condvar, Mutex};
use std::time::{Duration, Instant};

use gst::prelude::*;

use super::imp::CAT;
use crate::common::lock;

/// At most one drop warning in the debug log per this interval.
const DROP_WARNING_INTERVAL: Duration = Duration::from_secs(1);

/// What travels from the chain function to the source pad task, in stream order.
enum Item {
    Buffer(gst::Buffer),
    Event(gst::Event),
}

struct Queue {
    items: VecDeque<Item>,
    /// Buffers among `items`.
    buffers: usize,
    flushing: bool,
    /// The last downstream flow result, returned to upstream by the chain function.
    flow: Result<gst::FlowSuccess, gst::FlowError>,
    /// Drops not yet reported in the debug log, and when the log last reported drops.
    unreported_drops: u64,
    last_drop_log: Option<Instant>,
    /// A drop warning was posted on the bus since the element started.
    drop_warning_posted: bool,
}

impl Queue {
    fn clear(&mut self) {
        self.items.clear();
        self.buffers = 0;
    }
}

/// What to report about drops once the queue lock is released.
pub(super) struct DropReport {
    /// Drops since the last report.
    pub since: u64,
    pub total: u64,
    /// The first drop since the element started: post a warning on the bus.
    pub post_warning: bool,
}

/// The bounded hand-over between the two pads' threads.
pub(super) struct Handoff {
    queue: Mutex<Queue>,
    /// Signalled whenever `queue` changes.
    cond: Condvar,
}

impl Default for Handoff {
    fn default() -> Self {
        Handoff {
            queue: Mutex::new(Queue {
                items: VecDeque::new(),
                buffers: 0,
                flushing: true,
                flow: Ok(gst::FlowSuccess::Ok),
                unreported_drops: 0,
                last_drop_log: None,
                drop_warning_posted: false,
            }),
            cond: Condvar::new(),
        }
    }
}

impl Handoff {
    /// Starts (`true`) or stops flushing. Either empties the queue and wakes every waiter (a
    /// chain function waiting for room with `leaky=block`, the task waiting for an item);
    /// stopping also forgets the last downstream flow error.
    pub fn set_flushing(&self, flushing: bool) {
        let mut q = lock(&self.queue);
        q.flushing = flushing;
        if !flushing {
            q.flow = Ok(gst::FlowSuccess::Ok);
        }
        q.clear();
        self.cond.notify_all();
    }

    /// What the chain function returns before it tracks: `Flushing` while flushing, else
    /// the last downstream flow result.
    pub fn status(&self) -> Result<gst::FlowSuccess, gst::FlowError> {
        let q = lock(&self.queue);
        if q.flushing {
            return Err(gst::FlowError::Flushing);
        }
        q.flow
    }

    /// Forgets the drop reports of an earlier run (the element starts again).
    pub fn reset_drop_reports(&self) {
        let mut q = lock(&self.queue);
        q.unreported_drops = 0;
        q.last_drop_log = None;
        q.drop_warning_posted = false;
    }

    /// Queues a state behind the items before it. With `size` buffers queued already, a
    /// leaky queue (`leaks`) drops its oldest buffer (counted in `dropped`) and a blocking
    /// one waits for room. Returns what to report about drops, or `Flushing` or the last
    /// downstream flow error.
    pub fn push_buffer(
        &self,
        buffer: gst::Buffer,
        size: usize,
        leaks: bool,
        dropped: &AtomicU64,
    ) -> Result<Option<DropReport>, gst::FlowError> {
        let mut report = None;
        let mut q = lock(&self.queue);
        loop {
            if q.flushing {
                return Err(gst::FlowError::Flushing);
            }
            q.flow?;
            if q.buffers < size {
                break;
            }
            if leaks {
                let Some(i) = q.items.iter().position(|i| matches!(i, Item::Buffer(_))) else {
                    break;
                };
                q.items.remove(i);
                q.buffers -= 1;
                let total = dropped.fetch_add(1, Ordering::Relaxed) + 1;
                q.unreported_drops += 1;
                let due = q
                    .last_drop_log
                    .is_none_or(|t| t.elapsed() >= DROP_WARNING_INTERVAL);
                if due {
                    report = Some(DropReport {
                        since: q.unreported_drops,
                        total,
                        post_warning: !q.drop_warning_posted,
                    });
                    q.unreported_drops = 0;
                    q.last_drop_log = Some(Instant::now());
                    q.drop_warning_posted = true;
                }
            } else {
                q = self.cond.wait(q).unwrap_or_else(|e| e.into_inner());
            }
        }
        q.items.push_back(Item::Buffer(buffer));
        q.buffers += 1;
        self.cond.notify_all();
        Ok(report)
    }

    /// Queues a serialized event behind the states before it; false (logged against
    /// `element`) while flushing or after a downstream flow error.
    pub fn push_event(&self, event: gst::Event, element: &gst::Element) -> bool {
        let mut q = lock(&self.queue);
        if q.flushing {
            gst::debug!(CAT, obj = element, "flushing: dropping {:?}", event.type_());
            return false;
        }
        if let Err(e) = q.flow {
            gst::debug!(
                CAT,
                obj = element,
                "downstream returned {e:?}: dropping {:?}",
                event.type_()
            );
            return false;
        }
        q.items.push_back(Item::Event(event));
        self.cond.notify_all();
        true
    }

    /// Waits for the next item; `None` once flushing.
    fn pop(&self) -> Option<Item> {
        let mut q = lock(&self.queue);
        loop {
            if q.flushing {
                return None;
            }
            if let Some(item) = q.items.pop_front() {
                if matches!(item, Item::Buffer(_)) {
                    q.buffers -= 1;
                }
                self.cond.notify_all();
                return Some(item);
            }
            q = self.cond.wait(q).unwrap_or_else(|e| e.into_inner());
        }
    }

    /// Keeps a downstream flow error for the chain function (unless flushing, when it is the
    /// flush's own), empties the queue and wakes every waiter.
    fn fail(&self, err: gst::FlowError) {
        let mut q = lock(&self.queue);
        if !q.flushing {
            q.flow = Err(err);
        }
        q.clear();
        self.cond.notify_all();
    }

    /// One iteration of the source pad task: waits for an item and pushes it out of `pad`.
    /// Flushing, or a flow error downstream, pauses the task; an error other than flushing
    /// or EOS is an element error of `element`, followed by EOS.
    pub fn src_loop(&self, pad: &gst::Pad, element: &gst::Element) {
        let Some(item) = self.pop() else {
            let _ = pad.pause_task();
            return;
        };
        let res = match item {
            Item::Buffer(b) => pad.push(b),
            Item::Event(e) => {
                let t = e.type_();
                if !pad.push_event(e) {
                    gst::debug!(CAT, obj = element, "downstream refused {t:?}");
                }
                Ok(gst::FlowSuccess::Ok)
            }
        };
        let Err(err) = res else {
            return;
        };
        self.fail(err);
        let _ = pad.pause_task();
        match err {
            gst::FlowError::Flushing => {
                gst::debug!(CAT, obj = element, "pausing the task: flushing");
            }
            gst::FlowError::Eos => {
                gst::debug!(CAT, obj = element, "pausing the task: downstream is EOS");
            }
            _ => {
                gst::element_error!(
                    element,
                    gst::StreamError::Failed,
                    ("Internal data stream error."),
                    ["streaming stopped, reason {:?}", err]
                );
                pad.push_event(gst::event::Eos::new());
            }
        }
    }
}
