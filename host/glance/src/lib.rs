//! # glance
//!
//! The command line of glance: one module per subcommand, each its
//! arguments (clap) and a handler that calls the library crates
//! (`glance-sim` for the demo, `glance-planner` for plans,
//! `glance-link` for the daemon, `glance-eval` for evaluation and figures).
//! The binary (`src/main.rs`) only runs [`cli::run`].

#![deny(unsafe_code)]
#![cfg_attr(
    not(test),
    deny(clippy::unwrap_used, clippy::expect_used, clippy::panic)
)]

pub mod cli;
