//! Real images from several viewpoints: the firmware core on every stereo
//! pair of a multi-view set, the mixtures fused in one world frame, false
//! matches resolved, and the planner choosing where to look next
//! (`glance eval multiview`; docs/evaluation.md, "Several viewpoints").
//!
//! A set (`../shared/data/multiview/<scene>/`) holds `N` rectified views
//! taken from equally spaced positions on one horizontal line; any two
//! views `step` apart are a rectified pair with the reference baseline.
//! Each pair `(k, k + step)` is one **rig position** `k`, at
//! `x_k = spacing · (k − ref)` in the world frame of the reference pair's
//! rig ([`geometry`]).
//!
//! | module | owns |
//! |---|---|
//! | [`calib`], [`set`] | the set's `calib.txt`, its views and ground truth, its pairs as single-pair scenes |
//! | [`geometry`] | the rigs in the world frame, the cropped images' principal columns, the firmware's mixtures as the model's |
//! | [`truth`] | whether a world-frame hypothesis is true, from the views with ground truth |
//! | [`sequence`], [`metrics`] | fusion in sequence with the project's fusion, and the metrics after each position |
//! | [`predict`] | the disambiguation model's predictions from the first position, against the real captures |
//! | [`planning`] | the planner over the positions as candidate viewpoints, checked against the real capture |
//! | [`figure`] | the fused map from above, before and after each look |
//! | [`eval`], [`report`] | one evaluation end to end; its JSON and markdown |
//!
//! The single-pair machinery is reused as it is: [`crate::run::run_core`]
//! (the firmware core, full size or the board's instance),
//! [`crate::board::board_scene`] (board-scale resampling), the presets,
//! [`crate::report::evaluate`] and the OpenCV peer ([`crate::peer`]) for
//! the reference pair's single-pair figures.

pub mod calib;
pub mod eval;
pub mod figure;
pub mod geometry;
pub mod metrics;
pub mod planning;
pub mod predict;
pub mod report;
pub mod sequence;
pub mod set;
pub mod truth;

pub use eval::{evaluate, MultiviewEval, MultiviewOptions};
pub use planning::GapChoice;
pub use set::data_dir;

#[cfg(test)]
mod tests;
