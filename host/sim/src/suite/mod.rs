//! Scene suites: the distributions random corridor worlds are drawn from
//! (`suites/default.toml`), and the generator that draws one world from
//! `(suite, seed)` ([`generate`]).
//!
//! A suite fixes the robot, the gap line (how many gaps, how wide relative
//! to the robot, how far from the start), the detour's extra length, the
//! walls across the floor before the gaps, the surface textures, and the
//! sensing and motion realism the simulator adds. Every range is a uniform
//! distribution `[low, high]`. Errors name the offending field by its path
//! in the file (`gaps.width_offset`, `detour.lane_width`).

mod generate;

use serde::{Deserialize, Serialize};

pub use generate::{generate, GapTruth, GeneratedWorld, WorldError};

/// A uniform range `[low, high]` (units of the field).
pub type Range = [f64; 2];

/// The robot of every world of a suite (model.md §1 defaults).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SuiteRobot {
    /// Width `W`, metres.
    #[serde(default = "glance_planner::scene::default_width")]
    pub width: f64,
    /// Speed, m/s.
    #[serde(default = "glance_planner::scene::default_speed")]
    pub speed: f64,
    /// Cost of one observation, seconds.
    #[serde(default = "glance_planner::scene::default_obs_time")]
    pub observation_time: f64,
    /// Most observations a plan may make ahead.
    #[serde(default = "default_max_observations")]
    pub max_observations: u32,
}

fn default_max_observations() -> u32 {
    3
}

/// The gap line: panels across the hallway leaving `count` gaps.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SuiteGaps {
    /// Number of gaps, `[min, max]` (inclusive, 1–4).
    pub count: [u32; 2],
    /// Gap width minus the robot width, metres.
    pub width_offset: Range,
    /// Distance of the gap line from the start, metres.
    pub distance: Range,
    /// Distance of the goal beyond the gap line, metres.
    pub goal_beyond: Range,
}

/// The detour: a side lane behind the hallway's left wall, always passable.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SuiteDetour {
    /// Detour length minus the shortest gap route's length, metres (the
    /// lane's distance from the hallway sets it; the lane cannot come
    /// closer than its width allows, so short draws are met only where the
    /// start and goal are near the lane).
    pub extra_length: Range,
    /// Width of the side lane, metres (wider than the robot).
    pub lane_width: f64,
}

/// Walls across the floor between the start and the gaps.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SuiteWalls {
    /// Number of walls, `[min, max]` (inclusive).
    pub count: [u32; 2],
    /// Length of one wall, metres.
    pub length: Range,
}

/// Surface textures.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SuiteTextures {
    /// Probability that a world has a shelf of evenly spaced bars on a
    /// panel face next to a gap.
    pub bars_next_to_gap: f64,
    /// Probability that a panel is striped rather than plain.
    pub stripes: f64,
}

/// Sensing and motion realism.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SuiteSensing {
    /// Odometry distance error, standard deviation as a fraction of each
    /// move's length.
    #[serde(default = "default_odometry_distance")]
    pub odometry_distance: f64,
    /// Odometry heading error, standard deviation in degrees per metre
    /// of each move.
    #[serde(default = "default_odometry_heading")]
    pub odometry_heading_deg_per_m: f64,
    /// Largest gain difference between the right and the left camera
    /// (fraction; each world draws `U[-g, g]`).
    #[serde(default = "default_gain")]
    pub gain_difference: f64,
    /// Horizontal blur of both cameras, standard deviation in pixels.
    #[serde(default = "default_blur")]
    pub blur_px: f64,
    /// Pixel noise, grey levels.
    #[serde(default = "default_noise")]
    pub noise_sigma: f64,
}

fn default_odometry_distance() -> f64 {
    0.02
}
fn default_odometry_heading() -> f64 {
    1.0
}
fn default_gain() -> f64 {
    0.05
}
fn default_blur() -> f64 {
    1.0
}
fn default_noise() -> f64 {
    2.0
}

impl Default for SuiteSensing {
    fn default() -> Self {
        Self {
            odometry_distance: default_odometry_distance(),
            odometry_heading_deg_per_m: default_odometry_heading(),
            gain_difference: default_gain(),
            blur_px: default_blur(),
            noise_sigma: default_noise(),
        }
    }
}

/// A scene suite.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Suite {
    /// Suite name.
    pub name: String,
    /// Free text.
    #[serde(default)]
    pub description: String,
    /// The robot.
    pub robot: SuiteRobot,
    /// The gap line.
    pub gaps: SuiteGaps,
    /// The detour.
    pub detour: SuiteDetour,
    /// The walls.
    pub walls: SuiteWalls,
    /// The textures.
    pub textures: SuiteTextures,
    /// The realism of sensing and motion.
    #[serde(default)]
    pub sensing: SuiteSensing,
}

/// The suite shipped with the product (`suites/default.toml`).
pub const DEFAULT_SUITE: &str = include_str!("../../../../suites/default.toml");

impl Suite {
    /// Parse and validate a suite; errors name the offending field.
    pub fn parse(text: &str) -> Result<Self, String> {
        let s: Suite = toml::from_str(text).map_err(|e| e.to_string())?;
        s.validate()?;
        Ok(s)
    }

    /// Read a suite file.
    pub fn load(path: &std::path::Path) -> Result<Self, String> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| format!("cannot read {}: {e}", path.display()))?;
        Self::parse(&text).map_err(|e| format!("{}: {e}", path.display()))
    }

    /// The default suite.
    pub fn builtin() -> Result<Self, String> {
        Self::parse(DEFAULT_SUITE).map_err(|e| format!("suites/default.toml: {e}"))
    }

    /// Check that every distribution is possible and leaves a passable
    /// route; the error names the field.
    pub fn validate(&self) -> Result<(), String> {
        let r = &self.robot;
        for (name, v) in [
            ("robot.width", r.width),
            ("robot.speed", r.speed),
            ("robot.observation_time", r.observation_time),
        ] {
            positive(name, v)?;
        }
        if r.max_observations > 8 {
            return Err("robot.max_observations: at most 8".into());
        }
        let g = &self.gaps;
        counts("gaps.count", g.count, 1, 4)?;
        range("gaps.width_offset", g.width_offset)?;
        if r.width + g.width_offset[0] <= 0.05 {
            return Err(format!(
                "gaps.width_offset: a gap {:.2} m wide (robot.width {} + {}) is not a gap (must leave more than 0.05 m)",
                r.width + g.width_offset[0],
                r.width,
                g.width_offset[0]
            ));
        }
        if r.width + g.width_offset[1] > 1.2 {
            return Err("gaps.width_offset: gaps wider than 1.2 m do not fit the hallway".into());
        }
        range("gaps.distance", g.distance)?;
        if g.distance[0] < 2.0 || g.distance[1] > 12.0 {
            return Err("gaps.distance: must lie in [2, 12] m (viewpoints need room before the gaps, the cameras' range ends beyond)".into());
        }
        range("gaps.goal_beyond", g.goal_beyond)?;
        if g.goal_beyond[0] < 1.5 {
            return Err("gaps.goal_beyond: the goal must be at least 1.5 m beyond the gap line (the detour lane comes back before it)".into());
        }
        let d = &self.detour;
        range("detour.extra_length", d.extra_length)?;
        if d.extra_length[0] < 0.0 {
            return Err("detour.extra_length: must be >= 0 (the detour cannot be shorter than the route it goes around)".into());
        }
        if !(d.lane_width.is_finite() && d.lane_width >= r.width + 0.1) {
            return Err(format!(
                "detour.lane_width: {} m leaves no passable route for a {} m robot (needs at least robot.width + 0.1)",
                d.lane_width, r.width
            ));
        }
        let w = &self.walls;
        counts("walls.count", w.count, 0, 4)?;
        range("walls.length", w.length)?;
        if w.length[0] <= 0.0 || w.length[1] > 2.0 {
            return Err("walls.length: must lie in (0, 2] m (a longer wall closes the hallway: no passable route)".into());
        }
        let t = &self.textures;
        probability("textures.bars_next_to_gap", t.bars_next_to_gap)?;
        probability("textures.stripes", t.stripes)?;
        let s = &self.sensing;
        for (name, v) in [
            ("sensing.odometry_distance", s.odometry_distance),
            (
                "sensing.odometry_heading_deg_per_m",
                s.odometry_heading_deg_per_m,
            ),
            ("sensing.gain_difference", s.gain_difference),
            ("sensing.blur_px", s.blur_px),
            ("sensing.noise_sigma", s.noise_sigma),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(format!("{name}: {v} must be >= 0"));
            }
        }
        if s.gain_difference >= 0.5 || s.blur_px > 5.0 {
            return Err("sensing.gain_difference/blur_px: must be < 0.5 and <= 5 px".into());
        }
        Ok(())
    }
}

fn positive(name: &str, v: f64) -> Result<(), String> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(format!("{name}: {v} must be > 0"))
    }
}

fn range(name: &str, r: Range) -> Result<(), String> {
    if r.iter().all(|v| v.is_finite()) && r[0] <= r[1] {
        Ok(())
    } else {
        Err(format!(
            "{name}: [{}, {}] is not a range (needs finite low <= high)",
            r[0], r[1]
        ))
    }
}

fn counts(name: &str, c: [u32; 2], lo: u32, hi: u32) -> Result<(), String> {
    if c[0] <= c[1] && c[0] >= lo && c[1] <= hi {
        Ok(())
    } else {
        Err(format!(
            "{name}: [{}, {}] must be min <= max within [{lo}, {hi}]",
            c[0], c[1]
        ))
    }
}

fn probability(name: &str, p: f64) -> Result<(), String> {
    if (0.0..=1.0).contains(&p) {
        Ok(())
    } else {
        Err(format!("{name}: {p} is not a probability in [0, 1]"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn with(from: &str, to: &str) -> Result<Suite, String> {
        assert!(DEFAULT_SUITE.contains(from), "{from}");
        Suite::parse(&DEFAULT_SUITE.replacen(from, to, 1))
    }

    #[test]
    fn the_default_suite_is_the_issue_distributions() {
        let s = Suite::builtin().unwrap();
        assert_eq!(s.gaps.width_offset, [-0.10, 0.15]);
        assert_eq!(s.gaps.distance, [3.0, 8.0]);
        assert_eq!(s.detour.extra_length, [1.0, 8.0]);
        assert_eq!(s.walls.count, [0, 3]);
        assert_eq!(s.textures.bars_next_to_gap, 0.5);
        assert_eq!(s.gaps.count, [2, 3]);
    }

    #[test]
    fn impossible_distributions_are_refused_by_field() {
        let e = with(
            "width_offset = [-0.10, 0.15]",
            "width_offset = [-0.6, 0.15]",
        )
        .unwrap_err();
        assert!(e.starts_with("gaps.width_offset:"), "{e}");
        let e = with("width_offset = [-0.10, 0.15]", "width_offset = [0.2, 0.1]").unwrap_err();
        assert!(e.starts_with("gaps.width_offset:"), "{e}");
        let e = with("lane_width = 1.0", "lane_width = 0.5").unwrap_err();
        assert!(e.starts_with("detour.lane_width:"), "{e}");
        let e = with("extra_length = [1.0, 8.0]", "extra_length = [-1.0, 8.0]").unwrap_err();
        assert!(e.starts_with("detour.extra_length:"), "{e}");
        let e = with("length = [0.8, 1.6]", "length = [0.8, 4.0]").unwrap_err();
        assert!(e.starts_with("walls.length:"), "{e}");
        let e = with("bars_next_to_gap = 0.5", "bars_next_to_gap = 1.5").unwrap_err();
        assert!(e.starts_with("textures.bars_next_to_gap:"), "{e}");
        let e = with("width = 0.55", "width = -0.55").unwrap_err();
        assert!(e.starts_with("robot.width:"), "{e}");
        // Unknown and mistyped fields: toml names the key.
        let e = with("[walls]", "[walls]\nheight = 3").unwrap_err();
        assert!(e.contains("height"), "{e}");
        let e = with("count = [0, 3]", "count = \"many\"").unwrap_err();
        assert!(e.contains("count"), "{e}");
    }
}
