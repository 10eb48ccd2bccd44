//! # glance-model
//!
//! The uncertainty model of glance, with no I/O: what the robot knows about
//! the floor plan and how an observation changes it.
//!
//! | module | owns |
//! |---|---|
//! | [`geometry`], [`gauss`], [`rig`] | frames and poses, Gaussians and mixtures, the stereo rig and its quantization model (model.md §1–§3) |
//! | [`width`] | distances and widths between uncertain points, and the outcome of observing one (eqs. 2–3, 5) |
//! | [`visibility`] | what a viewpoint sees: field of view, disparity range, occlusion by [`visibility::Obstacle`]s |
//! | [`fusion`] | the world map of features and its Bayesian update by observations (model.md §4) |
//! | [`disambiguation`] | viewpoints that resolve a false match, and the search area (model.md §5) |
//! | [`rng`] | the one seeded generator of simulated noise and random tests |
//!
//! The planner (`glance-planner`) is built on this crate; the link, the
//! simulator and the evaluation are built on both.

#![deny(unsafe_code)]
#![cfg_attr(
    not(test),
    deny(clippy::unwrap_used, clippy::expect_used, clippy::panic)
)]

pub mod calibration;
pub mod disambiguation;
pub mod fusion;
pub mod gauss;
pub mod geometry;
pub mod rig;
pub mod rng;
#[cfg(any(test, feature = "testkit"))]
pub mod testkit;
pub mod visibility;
pub mod width;
