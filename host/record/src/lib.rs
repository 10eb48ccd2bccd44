//! # glance-record
//!
//! Recordings a user opens in Foxglove, their bit-exact replay, and the
//! live view, on the Foxglove SDK (`foxglove`, the MCAP writer and the
//! WebSocket server) and the `mcap` reader.
//!
//! | module | owns |
//! |---|---|
//! | [`topics`] | the channels: topic names, glance's JSON records and their schemas |
//! | [`scene`] | hypotheses as 2σ ellipses, plans as lines, the pose as frame transforms, images as `mono8` |
//! | [`recorder`] | [`FoxgloveRecorder`], the [`glance_link::record::Recorder`] of `--record` and `--live` |
//! | [`writer`] | its writer thread: the bounded queue, serialising and writing off the run's thread |
//! | [`replay`](mod@replay) | `glance replay`: decoding, fusion and planning run again on a recording's frames and poses |
//!
//! The link and the simulator know only the `Recorder` trait
//! (`glance_link::record`); this crate is the one that depends on the SDK.

#![deny(unsafe_code)]
#![cfg_attr(
    not(test),
    deny(clippy::unwrap_used, clippy::expect_used, clippy::panic)
)]

pub mod recorder;
pub mod replay;
pub mod scene;
pub mod topics;
pub mod writer;

pub use recorder::{FoxgloveRecorder, RecordError};
pub use replay::{replay, ReplayOptions, ReplayReport};
pub use writer::WriterStats;
