//! Subcommands.

pub mod align;
pub mod bench;
pub mod cameras;
pub mod demo;
pub mod eval;
pub mod experiment;
pub mod export;
pub mod model;
mod plot;
pub mod render;
pub mod rig;
pub mod run;
pub mod train;

/// Errors of the command line: a message for stderr.
pub type CliResult = Result<(), Box<dyn std::error::Error>>;
