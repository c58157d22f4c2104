//! `ferncap run NAME key=value…`: fill a launch template and run it, with errors printed from
//! the bus and a clean shutdown on Ctrl-C (EOS first, then exit).

use std::time::Duration;

use clap::Args;
use gst::prelude::*;

use super::{CliResult, Interrupted};
use crate::launch;

#[derive(Args)]
pub struct RunArgs {
    /// A template (stage-stereo, stage-mono, train, demo, record, retrack, replay, preview) or a
    /// .launch file.
    name: String,
    /// Placeholder values, key=value.
    values: Vec<String>,
    /// Print the filled launch string and exit.
    #[arg(long)]
    print: bool,
}

/// Initialises GStreamer and registers the ferncap elements in-process, so no
/// GST_PLUGIN_PATH or installed plugin is needed. A ferncap plugin GStreamer already knows
/// (installed, or on GST_PLUGIN_PATH) takes precedence; when it is another build than this
/// binary's, a warning says so once, since its elements then train and track, not this
/// binary's.
pub fn init_gst() -> Result<(), Box<dyn std::error::Error>> {
    gst::init()?;
    if gst::ElementFactory::find("fernregress").is_none() {
        gstferncap::plugin_register_static()?;
    } else if let Some(p) = gst::Registry::get().find_plugin("ferncap") {
        let file = p.filename().map(|f| f.display().to_string());
        if let Some(w) = other_build_warning(&p.version(), file.as_deref()) {
            static ONCE: std::sync::Once = std::sync::Once::new();
            ONCE.call_once(|| eprintln!("{w}"));
        }
    }
    Ok(())
}

/// The warning for a registered ferncap plugin of version `found` (from `file`), or `None`
/// when it is this binary's own build.
fn other_build_warning(found: &str, file: Option<&str>) -> Option<String> {
    (found != gstferncap::PLUGIN_VERSION).then(|| {
        format!(
            "ferncap: warning: GStreamer loads the ferncap plugin {} (build {found}), not this \
             binary's elements (build {}): its elements run these pipelines; update it \
             (`make install`) or remove it",
            file.unwrap_or("(no file)"),
            gstferncap::PLUGIN_VERSION
        )
    })
}

/// What an interrupt (Ctrl-C, SIGTERM) does to a running pipeline.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum OnInterrupt {
    /// Send EOS, so that files are finalised, and wait up to the grace period; a second
    /// interrupt stops at once. A clean EOS after an interrupt is success.
    Eos,
    /// Stop at once: the pipeline is set to NULL, which cancels what its elements are doing
    /// (ferntrain's training) without producing anything.
    Cancel,
}

/// Runs `pipeline` until EOS, an error, or Ctrl-C (which sends EOS and waits up to
/// `eos_grace` for it). `on_message` sees every message first (progress, monitoring), and is
/// also called with `None` at least every 50 ms.
/// Returns an error for a bus error.
pub fn run_pipeline(
    pipeline: &gst::Pipeline,
    eos_grace: Duration,
    on_message: impl FnMut(Option<&gst::Message>),
) -> Result<(), Box<dyn std::error::Error>> {
    run_pipeline_with(pipeline, OnInterrupt::Eos, eos_grace, on_message)
}

/// [`run_pipeline`] with a choice of what an interrupt does. A run that an interrupt stopped
/// before it finished returns [`Interrupted`] (exit status 130), with the error the pipeline
/// reported, if any. Messages still on the bus after the pipeline stopped are passed to
/// `on_message` too.
pub fn run_pipeline_with(
    pipeline: &gst::Pipeline,
    policy: OnInterrupt,
    eos_grace: Duration,
    mut on_message: impl FnMut(Option<&gst::Message>),
) -> Result<(), Box<dyn std::error::Error>> {
    use std::sync::atomic::{AtomicU32, Ordering};
    let bus = pipeline.bus().ok_or("the pipeline has no bus")?;
    let interrupts = std::sync::Arc::new(AtomicU32::new(0));
    {
        let count = interrupts.clone();
        // SIGINT/SIGTERM: counted; the loop below decides what to do.
        let _ = ctrl_c(move || {
            count.fetch_add(1, Ordering::SeqCst);
        });
    }
    pipeline.set_state(gst::State::Playing).map_err(|_| {
        first_error(&bus).unwrap_or_else(|| {
            "the pipeline could not start (a property or element is wrong)".to_string()
        })
    })?;
    let mut eos_sent: Option<std::time::Instant> = None;
    let result: Result<(), Box<dyn std::error::Error>> = loop {
        let n = interrupts.load(Ordering::SeqCst);
        if n > 0 && (policy == OnInterrupt::Cancel || n > 1) {
            break Err(Interrupted("stopped before the pipeline finished".into()).into());
        }
        if n > 0 && eos_sent.is_none() {
            eprintln!("ferncap: stopping (EOS; interrupt again to stop at once)…");
            pipeline.send_event(gst::event::Eos::new());
            eos_sent = Some(std::time::Instant::now());
        }
        if let Some(t) = eos_sent
            && t.elapsed() > eos_grace
        {
            break Err(Interrupted(
                "the pipeline did not finish within the EOS grace period".into(),
            )
            .into());
        }
        let Some(msg) = bus.timed_pop(gst::ClockTime::from_mseconds(50)) else {
            on_message(None);
            continue;
        };
        on_message(Some(&msg));
        match msg.view() {
            gst::MessageView::Eos(_) => break Ok(()),
            gst::MessageView::Error(e) => {
                let src = msg
                    .src()
                    .map(|s| s.path_string().to_string())
                    .unwrap_or_default();
                let dbg = e.debug().map(|d| format!(" ({d})")).unwrap_or_default();
                let text = format!("{src}: {}{}{dbg}", e.error(), file_of(&msg));
                if interrupts.load(Ordering::SeqCst) > 0 {
                    break Err(Interrupted(text).into());
                }
                break Err(text.into());
            }
            gst::MessageView::Warning(w) => {
                let src = msg.src().map(|s| s.name().to_string()).unwrap_or_default();
                eprintln!("ferncap: warning from {src}: {}", w.error());
            }
            _ => {}
        }
    };
    // Setting NULL cancels what elements still do (BaseSink::unlock) and waits for their
    // threads; what they posted meanwhile is still shown to the caller.
    let _ = pipeline.set_state(gst::State::Null);
    while let Some(msg) = bus.pop() {
        on_message(Some(&msg));
    }
    result
}

/// ` (writing FILE)` / ` (reading FILE)` when the message comes from an element with a
/// `location` (a filesink that hit a full disk, a filesrc), so that the error names the file.
fn file_of(msg: &gst::Message) -> String {
    let Some(el) = msg.src().and_then(|s| s.downcast_ref::<gst::Element>()) else {
        return String::new();
    };
    let Some(p) = el.find_property("location") else {
        return String::new();
    };
    if p.value_type() != String::static_type() {
        return String::new();
    }
    let Some(loc) = el.property::<Option<String>>("location") else {
        return String::new();
    };
    let verb = if el.src_pads().is_empty() {
        "writing"
    } else {
        "reading"
    };
    format!(" ({verb} {loc})")
}

fn first_error(bus: &gst::Bus) -> Option<String> {
    while let Some(m) = bus.pop() {
        if let gst::MessageView::Error(e) = m.view() {
            let src = m
                .src()
                .map(|s| s.path_string().to_string())
                .unwrap_or_default();
            return Some(format!("{src}: {}", e.error()));
        }
    }
    None
}

/// Runs `f` on each interrupt (Ctrl-C, SIGTERM) from now on, instead of what was set before.
pub fn on_interrupt(f: impl Fn() + Send + Sync + 'static) -> Result<(), String> {
    ctrl_c(f)
}

/// Installs the Ctrl-C (SIGINT/SIGTERM) handler once; later calls replace what it does.
fn ctrl_c(f: impl Fn() + Send + Sync + 'static) -> Result<(), String> {
    type Handler = Box<dyn Fn() + Send + Sync>;
    static HANDLER: std::sync::OnceLock<std::sync::Mutex<Option<Handler>>> =
        std::sync::OnceLock::new();
    let slot = HANDLER.get_or_init(|| std::sync::Mutex::new(None));
    if let Ok(mut h) = slot.lock() {
        let first = h.is_none();
        *h = Some(Box::new(f));
        if first {
            ctrlc::set_handler(|| {
                if let Some(Ok(h)) = HANDLER.get().map(|m| m.lock())
                    && let Some(f) = h.as_ref()
                {
                    f();
                }
            })
            .map_err(|e| e.to_string())?;
        }
    }
    Ok(())
}

/// Builds a pipeline from a filled launch string.
pub fn parse(launch: &str) -> Result<gst::Pipeline, Box<dyn std::error::Error>> {
    let el = gst::parse::launch(launch).map_err(|e| format!("cannot build the pipeline: {e}"))?;
    el.downcast::<gst::Pipeline>()
        .map_err(|_| "the launch string is not a pipeline".into())
}

pub fn run(a: RunArgs) -> CliResult {
    let text = launch::template(&a.name)?;
    let values = launch::parse_values(&a.values)?;
    let filled = launch::fill(&text, &values)?;
    if a.print {
        outln!("{filled}");
        return Ok(());
    }
    init_gst()?;
    let pipeline = parse(&filled)?;
    run_pipeline(&pipeline, Duration::from_secs(10), |_| {})
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_another_builds_plugin_is_warned_about() {
        assert_eq!(
            other_build_warning(gstferncap::PLUGIN_VERSION, Some("/x/libgstferncap.so")),
            None
        );
        let w = other_build_warning("0.1.0-0123abc", Some("/x/libgstferncap.so")).unwrap();
        assert!(
            w.contains("/x/libgstferncap.so") && w.contains("0.1.0-0123abc"),
            "{w}"
        );
        assert!(w.contains(gstferncap::PLUGIN_VERSION), "{w}");
    }
}
