//! # glance host
//!
//! The std side of glance: it talks to a board over a serial link, fuses the
//! uncertain segment positions it reports into a map of features, and plans
//! whether to drive through a gap, take a detour, or move and look again.
//!
//! Layers, bottom up:
//!
//! | module | owns |
//! |---|---|
//! | [`geometry`], [`gauss`], [`rig`] | frames, poses, Gaussians and mixtures, the stereo quantization model |
//! | [`fusion`], [`visibility`], [`disambiguation`] | the world map of features and its Bayesian update (SPEC §4); what a viewpoint sees (field of view, disparity range, occlusion by [`visibility::Obstacle`]s); viewpoints that resolve a false match and the search area (SPEC §5) |
//! | `width`, `planner`, `scene` | eq. 5, the AND/OR tree and branch and bound (SPEC §6) |
//! | `sim`, `emulator` | the simulated world, cameras and board |
//! | `link`, `daemon`, `demo` | the serial link, the planning daemon, the demo loop |
//! | `eval` | evaluation on real stereo pairs |
//! | `figures` | the paper's figures as SVG |

#![deny(unsafe_code)]

pub mod cli;
pub mod daemon;
pub mod demo;
pub mod disambiguation;
pub mod emulator;
pub mod eval;
pub mod figures;
pub mod fusion;
pub mod gauss;
pub mod geometry;
pub mod link;
pub mod planner;
pub mod preset;
pub mod rig;
pub mod scene;
pub mod sim;
pub mod visibility;
pub mod width;
