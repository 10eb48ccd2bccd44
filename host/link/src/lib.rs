//! # glance-link
//!
//! The host side of the serial link to a board (a real one on
//! `/dev/ttyACM0`, the simulated one on a pty, or QEMU's UART), and the
//! planning daemon that runs on it.
//!
//! | module | owns |
//! |---|---|
//! | [`link`] (and `capture`) | the conversation of `glance_protocol`: handshake, configuration, captures with retries, reconnects |
//! | [`config`], [`stats`] | the link's settings and what it saw |
//! | [`wire`] | the wire types (`glance_protocol`, `f32`) to the model's (`glance_model`, `f64`) and back |
//! | [`defmt_log`] | the board's defmt log, decoded with its ELF |
//! | [`daemon`] | the planning daemon: capture, fuse, plan, report JSON events |
//! | [`receiver`] | bytes as read → frames → messages, every outcome counted (the live link's and the replay's) |
//! | [`record`] | the [`record::Recorder`] seam a recording or a live view plugs into |
//! | [`signal`] | Ctrl-C and SIGTERM as a flag the daemon polls |

#![deny(unsafe_code)]
#![cfg_attr(
    not(test),
    deny(clippy::unwrap_used, clippy::expect_used, clippy::panic)
)]

mod capture;
pub mod config;
pub mod daemon;
pub mod defmt_log;
pub mod link;
mod names;
pub mod receiver;
pub mod record;
pub mod signal;
pub mod stats;
pub mod wire;

pub use config::LinkConfig;
pub use link::{serial_opener, Link, LinkError, Opener, Transport, WireObservation};
pub use stats::LinkStats;
