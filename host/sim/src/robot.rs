//! The simulated robot: a disc of diameter `width` that drives along
//! polylines at constant speed and turns in place (model.md §1 defaults:
//! width 0.55 m, speed 0.4 m/s). It keeps the realised path and its cost
//! (seconds of motion; observation time is added by whoever observes), and
//! refuses a leg that would bring it closer than `width / 2` to an obstacle
//! of the simulated [`World`] — the ground truth the planner cannot see.

use nalgebra::Vector2;
use serde::Serialize;

use crate::world::World;
use glance_model::geometry::Pose;

/// Why a move was refused.
#[derive(Clone, Debug, PartialEq)]
pub struct Collision {
    /// The leg's start and end (metres, world frame).
    pub leg: (Vector2<f64>, Vector2<f64>),
    /// The leg's clearance to the nearest obstacle, metres (`< width / 2`).
    pub clearance: f64,
}

impl std::fmt::Display for Collision {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "the leg ({:.2}, {:.2}) → ({:.2}, {:.2}) passes {:.3} m from an obstacle",
            self.leg.0.x, self.leg.0.y, self.leg.1.x, self.leg.1.y, self.clearance
        )
    }
}

/// The simulated robot.
#[derive(Clone, Debug, Serialize)]
pub struct Robot {
    /// Current pose (world frame).
    pub pose: Pose,
    /// Width (diameter of its footprint), metres.
    pub width: f64,
    /// Driving speed, m/s.
    pub speed: f64,
    /// Every position it has been at, in order (metres, world frame).
    pub trail: Vec<[f64; 2]>,
    /// Distance driven, metres.
    pub distance: f64,
}

impl Robot {
    /// A robot at `pose` with the given width (m) and speed (m/s).
    pub fn new(pose: Pose, width: f64, speed: f64) -> Self {
        Self {
            pose,
            width,
            speed,
            trail: vec![[pose.x, pose.y]],
            distance: 0.0,
        }
    }

    /// Seconds spent driving so far.
    pub fn motion_time(&self) -> f64 {
        if self.speed > 0.0 {
            self.distance / self.speed
        } else {
            0.0
        }
    }

    /// Drive along the waypoints in order (the current position is the
    /// start), turning in place toward each one. All legs are checked
    /// against `world` before moving; a colliding path is refused whole.
    /// Returns the seconds this move took.
    pub fn follow(&mut self, world: &World, waypoints: &[Vector2<f64>]) -> Result<f64, Collision> {
        let mut from = self.pose.position();
        for to in waypoints {
            let c = world.clearance(&from, to);
            if c < self.width / 2.0 - 1e-9 {
                return Err(Collision {
                    leg: (from, *to),
                    clearance: c,
                });
            }
            from = *to;
        }
        let before = self.distance;
        for to in waypoints {
            let p = self.pose.position();
            let d = to - p;
            let len = d.norm();
            if len > 1e-12 {
                self.pose = Pose::new(to.x, to.y, d.y.atan2(d.x));
                self.distance += len;
                self.trail.push([to.x, to.y]);
            }
        }
        Ok(if self.speed > 0.0 {
            (self.distance - before) / self.speed
        } else {
            0.0
        })
    }

    /// Turn in place to heading `theta` (radians).
    pub fn turn_to(&mut self, theta: f64) {
        self.pose.theta = theta;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::world::{Prism, Texture};

    #[test]
    fn drives_and_accounts_time() {
        let world = World::default();
        let mut r = Robot::new(Pose::new(0.0, 0.0, 0.0), 0.55, 0.4);
        let t = r
            .follow(&world, &[Vector2::new(0.0, 2.0), Vector2::new(1.5, 4.0)])
            .unwrap();
        assert!((t - 4.5 / 0.4).abs() < 1e-12, "{t}");
        assert!((r.pose.theta - (2.0f64).atan2(1.5)).abs() < 1e-12);
        assert_eq!(r.trail.len(), 3);
    }

    #[test]
    fn refuses_a_path_too_close_to_an_obstacle() {
        let mut world = World::default();
        world.prisms.push(Prism::rect(
            "post",
            0.2,
            1.0,
            0.4,
            1.2,
            1.0,
            Texture::Plain { level: 100.0 },
        ));
        world.validate().unwrap();
        let mut r = Robot::new(Pose::new(0.0, 0.0, 0.0), 0.55, 0.4);
        let e = r.follow(&world, &[Vector2::new(0.0, 3.0)]).unwrap_err();
        assert!((e.clearance - 0.2).abs() < 1e-12);
        assert_eq!(r.distance, 0.0, "a refused path does not move the robot");
        // About 0.3 m clearance is enough for a 0.55 m robot.
        assert!(r.follow(&world, &[Vector2::new(-0.3, 3.0)]).is_ok());
    }
}
