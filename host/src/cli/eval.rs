//! `glance eval ...` (arguments and handlers).

use clap::Subcommand;

/// Evaluation subcommands.
#[derive(Debug, Subcommand)]
pub enum EvalCommand {
    /// Evaluate the firmware core on real stereo pairs with ground truth.
    Stereo {},
}

/// Run an evaluation subcommand.
pub fn run(cmd: EvalCommand) -> Result<(), String> {
    match cmd {
        EvalCommand::Stereo {} => Err("`glance eval stereo` is not implemented yet".into()),
    }
}
