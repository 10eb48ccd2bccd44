//! The board of a demo run: the simulated one or QEMU.

use glance_link::Link;
use glance_model::geometry::Pose;

use crate::board::{frame_seed, SimBoard};
use crate::camera::{StereoCamera, StereoFrame};
use crate::qemu::QemuBoard;
use crate::world::World;

/// The board of a demo run.
pub(super) enum DemoBoard {
    /// The board, its cameras and their noise seed.
    Sim(SimBoard, StereoCamera, u64),
    Qemu(QemuBoard, StereoCamera, std::path::PathBuf),
}

impl DemoBoard {
    pub(super) fn path(&self) -> String {
        match self {
            DemoBoard::Sim(b, ..) => b.path().to_string_lossy().into_owned(),
            DemoBoard::Qemu(q, ..) => q.pty.clone(),
        }
    }

    /// Put the cameras at `pose` for the next capture.
    pub(super) fn show(&self, world: &World, pose: Pose, seed: u64) -> Result<(), String> {
        match self {
            DemoBoard::Sim(b, ..) => {
                b.set_pose(pose);
                Ok(())
            }
            DemoBoard::Qemu(q, cam, _) => q.show(&cam.render(world, &pose, seed)),
        }
    }

    /// The stereo pair the board's cameras delivered for its frame
    /// `frame_id`, seen from `pose` (`seed` as given to [`Self::show`]):
    /// rendered again, bit for bit.
    pub(super) fn frame(&self, world: &World, pose: Pose, frame_id: u32, seed: u64) -> StereoFrame {
        match self {
            DemoBoard::Sim(_, cam, noise_seed) => {
                cam.render(world, &pose, frame_seed(*noise_seed, frame_id))
            }
            DemoBoard::Qemu(_, cam, _) => cam.render(world, &pose, seed),
        }
    }

    /// Hand what the board logged on its own channel (the QEMU board's
    /// UART1) to the link's defmt decoder.
    pub(super) fn drain_log(&mut self, link: &mut Link) {
        if let DemoBoard::Qemu(q, ..) = self {
            let bytes = q.new_log_bytes();
            link.feed_board_log(&bytes);
        }
    }
}
