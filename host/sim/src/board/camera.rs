//! The simulated board's camera controller: each frame is the stereo pair
//! the simulated cameras render at the robot's current pose, delivered row
//! by row to the request loop.

use std::sync::Arc;

use glance_board_link::Camera;

use super::{frame_seed, lock, EmulatorConfig, Shared, WIDTH};
use crate::camera::{StereoCamera, StereoFrame};

/// A camera that cannot fail (the frame's width is checked when the board
/// starts).
#[derive(Debug)]
pub(crate) enum NoFault {}

/// The camera controller of the simulated board.
pub(crate) struct SimCamera {
    camera: StereoCamera,
    frame: StereoFrame,
    shared: Arc<Shared>,
    /// The next row to deliver.
    row: usize,
}

impl SimCamera {
    pub(crate) fn new(config: &EmulatorConfig, shared: Arc<Shared>) -> Self {
        let rig = config.camera;
        let mut camera = StereoCamera::new(rig, config.noise_sigma);
        camera.blur_px = config.blur_px;
        Self {
            camera,
            frame: StereoFrame::new(rig.width as usize, rig.height as usize),
            shared,
            row: 0,
        }
    }
}

impl Camera<WIDTH> for SimCamera {
    type Error = NoFault;

    /// Render the pair at the robot's pose now; its frame number is the
    /// count of captures so far.
    fn start_frame(&mut self) -> Result<u32, NoFault> {
        let pose = *lock(&self.shared.pose);
        let frame_id = {
            let mut s = lock(&self.shared.stats);
            let id = s.captures;
            s.captures += 1;
            s.capture_poses.push(pose);
            id
        };
        let (world, seed) = {
            let s = lock(&self.shared.scene);
            self.camera.right_gain = s.right_gain;
            (
                s.world.clone(),
                frame_seed(s.seed, frame_id.wrapping_sub(s.first_frame)),
            )
        };
        self.camera
            .render_into(&world, &pose, seed, &mut self.frame);
        self.row = 0;
        Ok(frame_id)
    }

    fn next_row(
        &mut self,
        left: &mut [u8; WIDTH],
        right: &mut [u8; WIDTH],
    ) -> Result<Option<u16>, NoFault> {
        let Some((l, r)) = self.frame.row(self.row) else {
            return Ok(None);
        };
        let (Ok(l), Ok(r)) = (<&[u8; WIDTH]>::try_from(l), <&[u8; WIDTH]>::try_from(r)) else {
            return Ok(None);
        };
        left.copy_from_slice(l);
        right.copy_from_slice(r);
        let v = self.row;
        self.row += 1;
        Ok(Some(v.min(u16::MAX as usize) as u16))
    }
}
