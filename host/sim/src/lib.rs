//! The simulator: a world of textured vertical prisms on a floor
//! ([`world`]), a stereo camera that renders 8-bit rows of it from any pose
//! ([`camera`]), and a robot that executes moves ([`robot`]). The simulated
//! board ([`crate::emulator`]) streams the camera's rows into the firmware
//! core; the demo ([`crate::demo`]) drives the robot along the plans.

pub mod camera;
pub mod noise;
pub mod robot;
pub mod world;

pub use camera::{StereoCamera, StereoFrame};
pub use robot::Robot;
pub use world::{Prism, Texture, VerticalEdge, World};
