//! `ferncap run NAME key=value…`: fill a launch template and run it, with errors printed from
//! the bus and a clean shutdown on Ctrl-C (EOS first, then exit).

use std::time::Duration;

use clap::Args;
use gst::prelude::*;

use super::CliResult;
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
/// GST_PLUGIN_PATH or installed plugin is needed.
pub fn init_gst() -> Result<(), Box<dyn std::error::Error>> {
    gst::init()?;
    if gst::ElementFactory::find("fernregress").is_none() {
        gstferncap::plugin_register_static()?;
    }
    Ok(())
}

/// Runs `pipeline` until EOS, an error, or Ctrl-C (which sends EOS and waits up to
/// `eos_grace` for it). `on_message` sees every message first (progress, monitoring), and is
/// also called with `None` at least every 50 ms.
/// Returns an error for a bus error.
pub fn run_pipeline(
    pipeline: &gst::Pipeline,
    eos_grace: Duration,
    mut on_message: impl FnMut(Option<&gst::Message>),
) -> Result<(), Box<dyn std::error::Error>> {
    let bus = pipeline.bus().ok_or("the pipeline has no bus")?;
    let interrupted = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    {
        let flag = interrupted.clone();
        // SIGINT: ask for a clean stop; the loop below sends EOS.
        let _ = ctrl_c(move || flag.store(true, std::sync::atomic::Ordering::SeqCst));
    }
    pipeline.set_state(gst::State::Playing).map_err(|_| {
        first_error(&bus).unwrap_or_else(|| {
            "the pipeline could not start (a property or element is wrong)".to_string()
        })
    })?;
    let mut eos_sent: Option<std::time::Instant> = None;
    let result = loop {
        if interrupted.load(std::sync::atomic::Ordering::SeqCst) && eos_sent.is_none() {
            eprintln!("ferncap: stopping (EOS)…");
            pipeline.send_event(gst::event::Eos::new());
            eos_sent = Some(std::time::Instant::now());
        }
        if let Some(t) = eos_sent
            && t.elapsed() > eos_grace
        {
            break Err("the pipeline did not finish within the EOS grace period".into());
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
                break Err(format!("{src}: {}{dbg}", e.error()).into());
            }
            gst::MessageView::Warning(w) => {
                let src = msg.src().map(|s| s.name().to_string()).unwrap_or_default();
                eprintln!("ferncap: warning from {src}: {}", w.error());
            }
            _ => {}
        }
    };
    let _ = pipeline.set_state(gst::State::Null);
    result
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
        println!("{filled}");
        return Ok(());
    }
    init_gst()?;
    let pipeline = parse(&filled)?;
    run_pipeline(&pipeline, Duration::from_secs(10), |_| {})
}
