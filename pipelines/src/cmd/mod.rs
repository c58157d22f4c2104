//! Subcommands.

pub mod bench;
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
