//! `ferncap`: the command line of ferncap.

mod cmd;

use std::process::ExitCode;

use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(
    name = "ferncap",
    version,
    about = "Real-time markerless facial performance capture"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Inspect blendshape rigs.
    #[command(subcommand)]
    Rig(cmd::rig::RigCommand),
    /// Render a rig through a camera rig to a stacked multi-view PNG.
    Render(cmd::render::RenderArgs),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Rig(c) => cmd::rig::run(c),
        Command::Render(a) => cmd::render::run(a),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("ferncap: error: {e}");
            ExitCode::FAILURE
        }
    }
}
