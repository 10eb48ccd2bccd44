//! # glance-eval
//!
//! The evaluation of the firmware core on real rectified stereo pairs with
//! ground-truth disparity, side by side with OpenCV, the core's host
//! throughput against OpenCV's FastLineDetector, and the figures (the
//! paper's and the demo's) as SVG.
//!
//! | module | owns |
//! |---|---|
//! | [`board`] | a scene at board scale (320×240 images, scaled ground truth and range) |
//! | [`image`], [`calib`], [`scene`] | reading a scene folder: PNG → grey, ground truth as `calib.txt` names and scales it, `dmin.txt` |
//! | [`truth`] | the ground-truth disparity of a segment (the nearer-surface rule) |
//! | [`metrics`] | recall, top-1 error, true weight, z statistics |
//! | [`occlusion`] | which segments' true matches the right camera sees (ground truth only) |
//! | [`diagnose`] | why a missed segment's true match is not among its hypotheses |
//! | [`run`], [`report`] | running the core on a scene, scoring it, σ_e² calibration, throughput |
//! | [`peer`] | the OpenCV peer script (SGBM bad-1, FLD throughput) |
//! | [`overlay`] | the per-scene overlay |
//! | [`preset`] | the firmware's named threshold presets, as the command line names them |
//! | [`loo`] | the tuning protocol: constants chosen on some scenes, scored on others (in-sample and leave-one-scene-out) |
//! | [`none`] | fitting and scoring "none of these" (the logistic model, Brier score, reliability diagram) |
//! | [`multiview`] | several viewpoints: every pair of a multi-view set fused in one world frame, false matches resolved, the planner on real mixtures |
//! | [`figures`] | the paper's figures 3, 5, 9, plans, and the demo's figures |
//! | `testkit` | test fixtures (feature `testkit`): a synthetic pair of bars |

#![deny(unsafe_code)]
#![cfg_attr(
    not(test),
    deny(clippy::unwrap_used, clippy::expect_used, clippy::panic)
)]

pub mod board;
pub mod calib;
pub mod closed_loop;
pub mod diagnose;
pub mod figures;
pub mod image;
pub mod loo;
pub mod metrics;
pub mod multiview;
pub mod none;
pub mod occlusion;
pub mod overlay;
pub mod peer;
pub mod preset;
pub mod report;
pub mod run;
pub mod scene;
#[cfg(any(test, feature = "testkit"))]
pub mod testkit;
pub mod truth;
