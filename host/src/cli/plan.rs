//! `glance plan` (arguments and handler).

use clap::Args;

/// Arguments of `glance plan`.
#[derive(Debug, Args)]
pub struct PlanArgs {}

/// Run `glance plan`.
pub fn run(_args: PlanArgs) -> Result<(), String> {
    Err("`glance plan` is not implemented yet".into())
}
