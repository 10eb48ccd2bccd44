//! `glance demo` (arguments and handler).

use clap::Args;

/// Arguments of `glance demo`.
#[derive(Debug, Args)]
pub struct DemoArgs {}

/// Run `glance demo`.
pub fn run(_args: DemoArgs) -> Result<(), String> {
    Err("`glance demo` is not implemented yet".into())
}
