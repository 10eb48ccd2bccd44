//! `glance daemon` (arguments and handler).

use clap::Args;

/// Arguments of `glance daemon`.
#[derive(Debug, Args)]
pub struct DaemonArgs {}

/// Run `glance daemon`.
pub fn run(_args: DaemonArgs) -> Result<(), String> {
    Err("`glance daemon` is not implemented yet".into())
}
