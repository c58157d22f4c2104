//! Subcommands.

pub mod render;
pub mod rig;

/// Errors of the command line: a message for stderr.
pub type CliResult = Result<(), Box<dyn std::error::Error>>;
