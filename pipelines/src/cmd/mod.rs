//! Subcommands.

pub mod align;
pub mod args;
pub mod bench;
pub mod cameras;
pub mod demo;
pub mod eval;
pub mod experiment;
pub mod export;
pub mod frames;
pub mod model;
pub mod performance;
mod plot;
pub mod render;
pub mod rig;
pub mod robustness;
pub mod run;
pub mod train;

/// Errors of the command line: a message for stderr.
pub type CliResult = Result<(), Box<dyn std::error::Error>>;

/// A run stopped by an interrupt (Ctrl-C, SIGTERM) before it finished: `ferncap` exits with
/// status 130 (an error is 1, success 0). The text says what was stopped and what was kept.
#[derive(Debug)]
pub struct Interrupted(pub String);

impl std::fmt::Display for Interrupted {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "interrupted: {}", self.0)
    }
}

impl std::error::Error for Interrupted {}

/// Exit status of a run stopped by an interrupt (128 + SIGINT, as shells report it).
pub const EXIT_INTERRUPTED: u8 = 130;
