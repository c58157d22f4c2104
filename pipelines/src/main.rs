//! `ferncap`: the command line of ferncap.

/// `println!` that never panics: when standard output is a pipe that closed (`ferncap eval
/// … | head`), the line is dropped and the command goes on, so its files are still written
/// and a recording is not cut short by its reader.
macro_rules! outln {
    () => {
        $crate::out_line(format_args!(""))
    };
    ($($t:tt)*) => {
        $crate::out_line(format_args!($($t)*))
    };
}

/// Writes one line to standard output, ignoring a closed pipe ([`outln!`]).
pub(crate) fn out_line(args: std::fmt::Arguments) {
    use std::io::Write;
    let mut o = std::io::stdout().lock();
    let _ = o.write_fmt(args).and_then(|()| o.write_all(b"\n"));
}

mod cmd;
mod launch;

use std::process::ExitCode;

use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(
    name = "ferncap",
    version,
    about = "Real-time markerless facial performance capture"
)]
struct Cli {
    /// Let rig, camera-rig and calibration files name files outside their own folder
    /// (absolute paths, ../); by default such references are refused.
    #[arg(long, global = true)]
    allow_outside_references: bool,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Inspect blendshape rigs.
    #[command(subcommand)]
    Rig(cmd::rig::RigCommand),
    /// Inspect trained models: settings, training report, observability.
    #[command(subcommand)]
    Model(cmd::model::ModelCommand),
    /// Render a rig through a camera rig to a stacked multi-view PNG, or a performance to a
    /// folder of frames.
    Render(cmd::render::RenderArgs),
    /// Test performances as truth state files, for other renderers.
    #[command(subcommand)]
    Performance(cmd::performance::PerformanceCommand),
    /// Render an actor's training set and train its regressor.
    Train(cmd::train::TrainArgs),
    /// Track a test performance and measure the error against the truth.
    Eval(cmd::eval::EvalArgs),
    /// Measure tracking speed (ms per frame).
    Bench(cmd::bench::BenchArgs),
    /// Reproduce the paper's experiments (mono-vs-stereo, baselines, features).
    Experiment(cmd::experiment::ExperimentArgs),
    /// Fill a launch template (pipelines/*.launch) and run it.
    Run(cmd::run::RunArgs),
    /// Train the built-in actor (cached) and run the live demo for about 20 s.
    Demo(cmd::demo::DemoArgs),
    /// Export a take to glTF 2.0 (.glb) or Live Link Face CSV.
    Export(cmd::export::ExportArgs),
    /// Read a Live Link Face CSV into a take.
    ImportCsv(cmd::export::ImportCsvArgs),
    /// Find the actor's head placement in the camera rig from neutral frames; write the
    /// aligned camera rig.
    Align(cmd::align::AlignArgs),
    /// List the V4L2 cameras, lock their exposure, write a stage launch line for them.
    Cameras(cmd::cameras::CamerasArgs),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    if cli.allow_outside_references {
        ferncap_core::limits::allow_outside_references(true);
    }
    let result = match cli.command {
        Command::Rig(c) => cmd::rig::run(c),
        Command::Model(c) => cmd::model::run(c),
        Command::Render(a) => cmd::render::run(a),
        Command::Performance(c) => cmd::performance::run(c),
        Command::Train(a) => cmd::train::run(a),
        Command::Eval(a) => cmd::eval::run(a),
        Command::Bench(a) => cmd::bench::run(a),
        Command::Experiment(a) => cmd::experiment::run(a),
        Command::Run(a) => cmd::run::run(a),
        Command::Demo(a) => cmd::demo::run(a),
        Command::Export(a) => cmd::export::run(a),
        Command::ImportCsv(a) => cmd::export::import_csv(a),
        Command::Align(a) => cmd::align::run(a),
        Command::Cameras(a) => cmd::cameras::run(a),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) if e.downcast_ref::<cmd::Interrupted>().is_some() => {
            eprintln!("ferncap: {e}");
            ExitCode::from(cmd::EXIT_INTERRUPTED)
        }
        Err(e) => {
            eprintln!("ferncap: error: {e}");
            ExitCode::FAILURE
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `ferncap bench` times the tracker as fernregress and `ferncap eval` run it by default
    /// (it used to default to the paper's le = lT = 10, twice today's regressions), takes
    /// eval's tracking flags, and repeats the frames with `--repeats` (`--passes` is the
    /// cascade's, as in eval).
    #[test]
    fn bench_times_the_default_tracking_and_takes_the_tracking_flags() {
        let cli = Cli::try_parse_from(["ferncap", "bench", "--model", "m.ferns"]).unwrap();
        let Command::Bench(b) = cli.command else {
            panic!("not bench");
        };
        assert_eq!(
            b.track.settings(),
            ferncap_core::track::TrackSettings::default()
        );
        assert_eq!(b.repeats, 4);
        let cli = Cli::try_parse_from([
            "ferncap",
            "bench",
            "--model",
            "m",
            "--le",
            "4",
            "--lt",
            "6",
            "--passes",
            "1",
            "--repeats",
            "41",
        ])
        .unwrap();
        let Command::Bench(b) = cli.command else {
            panic!("not bench");
        };
        let s = b.track.settings();
        assert_eq!((s.le, s.lt, s.passes, b.repeats), (4, 6, 1, 41));
    }

    /// `experiment robustness` tracks with eval's tracking and filter flags (flattened beside
    /// the training flags: these must reach the suite's, not another group's).
    #[test]
    fn the_robustness_suite_takes_the_tracking_flags() {
        let cli = Cli::try_parse_from([
            "ferncap",
            "experiment",
            "robustness",
            "--model",
            "m.ferns",
            "--le",
            "3",
            "--lt",
            "7",
            "--pose-second-gain",
            "1",
        ])
        .unwrap();
        let Command::Experiment(e) = cli.command else {
            panic!("not an experiment");
        };
        let r = &e.robustness;
        assert_eq!((r.track.settings().le, r.track.settings().lt), (3, 7));
        assert_eq!(r.filter.settings().unwrap().pose_second_gain, 1.0);
        let cli = Cli::try_parse_from(["ferncap", "experiment", "robustness", "--model", "m"]);
        let Command::Experiment(e) = cli.unwrap().command else {
            panic!("not an experiment");
        };
        let r = &e.robustness;
        assert_eq!(
            r.track.settings(),
            ferncap_core::track::TrackSettings::default()
        );
        assert_eq!(
            r.filter.settings().unwrap(),
            ferncap_core::filter::FilterSettings::default()
        );
    }
}
