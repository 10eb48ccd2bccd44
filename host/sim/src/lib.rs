//! # glance-sim
//!
//! The simulator, and the boards the host can run without hardware.
//!
//! | module | owns |
//! |---|---|
//! | [`world`], [`camera`], [`robot`] | a world of textured vertical prisms on a floor, a stereo camera that renders 8-bit rows of it from any pose, a robot that executes moves |
//! | [`board`] | the simulated board: the boards' own request loop (`glance_board_link`) and the firmware core running natively behind a pseudo-terminal, fed by the simulated cameras, with fault injection |
//! | [`native`] | the firmware core run natively, in-process, on a rendered frame (what the simulated board computes) |
//! | [`qemu`] | the ARM firmware in QEMU: the launcher and the camera's row file |
//! | [`demo`] | the demo loop: observe, fuse, plan, move, until the goal |

#![deny(unsafe_code)]
#![cfg_attr(
    not(test),
    deny(clippy::unwrap_used, clippy::expect_used, clippy::panic)
)]

pub mod board;
pub mod camera;
pub mod demo;
pub mod host_link;
pub mod native;
pub mod qemu;
pub mod robot;
pub mod suite;
pub mod world;

pub use camera::{StereoCamera, StereoFrame};
pub use robot::Robot;
pub use world::{Prism, Texture, VerticalEdge, World};
