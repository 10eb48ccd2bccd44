//! `glance demo`: the whole loop with no hardware. The demo scene
//! (`host/scenes/demo.toml`, [`DemoScene`]) is rendered by the simulated
//! cameras, streamed row by row into the simulated board behind a real
//! pseudo-terminal, read back over `serialport` by the [`crate::link`], and
//! handed to the daemon loop ([`crate::daemon`]) which fuses, plans and
//! moves the simulated robot until it reaches the goal.
//!
//! The scene file's top level shares its field names with the planner's
//! scene format (`goal`, `max_observations`, `[robot]`, `[detour]`); the
//! world the simulator renders is its `[world]` section
//! ([`crate::sim::World`]).

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::daemon::brain::{GapPrior, PriorMap, ViewpointLattice};
use crate::geometry::Pose;
use crate::planner::RobotModel;
use crate::sim::World;

/// The robot section of a demo scene (SPEC §1 defaults).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DemoRobot {
    /// Start position, metres (world frame).
    pub start: [f64; 2],
    /// Start heading, degrees counter-clockwise from `+x`.
    pub heading_deg: f64,
    /// Robot width `W`, metres.
    #[serde(default = "default_width")]
    pub width: f64,
    /// Speed, m/s.
    #[serde(default = "default_speed")]
    pub speed: f64,
    /// Cost of one observation, seconds.
    #[serde(default = "default_observation_time")]
    pub observation_time: f64,
}

fn default_width() -> f64 {
    0.55
}
fn default_speed() -> f64 {
    0.4
}
fn default_observation_time() -> f64 {
    3.0
}

/// The detour: a route known to be passable (metres, world frame), from the
/// robot's start to the goal.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DemoDetour {
    /// Waypoints after the start; the last one is the goal.
    pub route: Vec<[f64; 2]>,
}

/// A demo scene: the task (start, goal, detour) and the world.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DemoScene {
    /// Scene name.
    pub name: String,
    /// Free text.
    #[serde(default)]
    pub description: String,
    /// Goal position, metres.
    pub goal: [f64; 2],
    /// Most observations a plan may make ahead.
    #[serde(default = "default_max_observations")]
    pub max_observations: u32,
    /// The robot.
    pub robot: DemoRobot,
    /// The detour.
    pub detour: DemoDetour,
    /// Where the gaps are expected (the prior map).
    #[serde(default)]
    pub gaps: Vec<GapPrior>,
    /// Candidate viewpoints.
    pub viewpoints: ViewpointLattice,
    /// What the simulator renders.
    pub world: World,
}

fn default_max_observations() -> u32 {
    3
}

/// The scene shipped with the product (`host/scenes/demo.toml`).
pub const BUILTIN_SCENE: &str = include_str!("../scenes/demo.toml");

impl DemoScene {
    /// Parse and validate a scene; errors name the offending field.
    pub fn parse(text: &str) -> Result<Self, String> {
        let mut s: DemoScene = toml::from_str(text).map_err(|e| e.to_string())?;
        s.validate()?;
        Ok(s)
    }

    /// Read a scene file.
    pub fn load(path: &Path) -> Result<Self, String> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| format!("cannot read {}: {e}", path.display()))?;
        Self::parse(&text).map_err(|e| format!("{}: {e}", path.display()))
    }

    /// The built-in demo scene.
    pub fn builtin() -> Result<Self, String> {
        Self::parse(BUILTIN_SCENE).map_err(|e| format!("host/scenes/demo.toml: {e}"))
    }

    /// The robot's start pose.
    pub fn start_pose(&self) -> Pose {
        Pose::new(
            self.robot.start[0],
            self.robot.start[1],
            self.robot.heading_deg.to_radians(),
        )
    }

    fn validate(&mut self) -> Result<(), String> {
        let finite = |v: &[f64; 2]| v.iter().all(|c| c.is_finite());
        if !finite(&self.goal) {
            return Err("goal: coordinates must be finite".into());
        }
        if !finite(&self.robot.start) || !self.robot.heading_deg.is_finite() {
            return Err("robot.start/heading_deg: must be finite".into());
        }
        for (name, v) in [
            ("robot.width", self.robot.width),
            ("robot.speed", self.robot.speed),
            ("robot.observation_time", self.robot.observation_time),
        ] {
            if !v.is_finite() || v <= 0.0 {
                return Err(format!("{name}: {v} must be > 0"));
            }
        }
        if self.detour.route.is_empty() {
            return Err("detour.route: needs at least the goal".into());
        }
        if let Some(last) = self.detour.route.last() {
            if (last[0] - self.goal[0]).hypot(last[1] - self.goal[1]) > 1e-6 {
                return Err("detour.route: must end at the goal".into());
            }
        }
        for (i, g) in self.gaps.iter().enumerate() {
            if g.route.is_empty() {
                return Err(format!("gaps[{i}].route: needs at least the goal"));
            }
        }
        let l = &self.viewpoints;
        if !l.spacing.is_finite() || l.spacing <= 0.0 || l.x[0] > l.x[1] || l.y[0] > l.y[1] {
            return Err("viewpoints: need x0 <= x1, y0 <= y1 and spacing > 0".into());
        }
        self.world.validate()?;
        let start = nalgebra::Vector2::new(self.robot.start[0], self.robot.start[1]);
        if self.world.clearance_at(&start) < self.robot.width / 2.0 {
            return Err("robot.start: closer to an obstacle than half the robot width".into());
        }
        Ok(())
    }

    /// The prior map the daemon plans with: obstacle outlines, gaps,
    /// detour, viewpoints (not the features: those are observed).
    pub fn prior(&self) -> PriorMap {
        PriorMap {
            obstacles: self
                .world
                .prisms
                .iter()
                .map(|p| (0..p.footprint.len()).map(|i| p.vertex(i)).collect())
                .collect(),
            gaps: self.gaps.clone(),
            detour: self
                .detour
                .route
                .iter()
                .map(|p| nalgebra::Vector2::new(p[0], p[1]))
                .collect(),
            goal: nalgebra::Vector2::new(self.goal[0], self.goal[1]),
            viewpoints: self.viewpoints.clone(),
            max_observations: self.max_observations,
            robot: RobotModel {
                width: self.robot.width,
                speed: self.robot.speed,
                observation_time: self.robot.observation_time,
            },
        }
    }

    /// Length of the detour from the start, metres.
    pub fn detour_length(&self) -> f64 {
        polyline_from(self.robot.start, &self.detour.route)
    }

    /// Length of the route through gap `gap` (index into `gaps`) from the
    /// start, metres; `None` when there is no such gap.
    pub fn route_length(&self, gap: usize) -> Option<f64> {
        self.gaps
            .get(gap)
            .map(|g| polyline_from(self.robot.start, &g.route))
    }
}

/// Length (m) of the polyline from `start` through `route`.
fn polyline_from(start: [f64; 2], route: &[[f64; 2]]) -> f64 {
    let mut p = start;
    let mut len = 0.0;
    for q in route {
        len += (q[0] - p[0]).hypot(q[1] - p[1]);
        p = *q;
    }
    len
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector2;

    #[test]
    fn builtin_scene_is_the_spec_demo_world() {
        let s = DemoScene::builtin().unwrap();
        let start = Vector2::new(s.robot.start[0], s.robot.start[1]);
        let goal = Vector2::new(s.goal[0], s.goal[1]);
        // Start about 5 m before the gaps (y = 5), goal about 3 m beyond.
        assert!((5.0 - start.y - 5.0).abs() < 0.5);
        assert!(goal.y - 5.1 > 2.0 && goal.y - 5.0 < 4.0);
        // The route through the narrow gap is clear for a 0.55 m robot, but
        // not by much (0.58 m between the panels); the wide gap's route is
        // clear and longer by more than an observation's worth of driving
        // (3 s at 0.4 m/s); the detour is several metres longer still.
        let w = s.robot.width;
        let legs = |route: &[[f64; 2]]| {
            let mut p = start;
            let mut c = f64::INFINITY;
            for q in route {
                let q = Vector2::new(q[0], q[1]);
                c = c.min(s.world.clearance(&p, &q));
                p = q;
            }
            c
        };
        let narrow = s
            .gaps
            .iter()
            .position(|g| g.name.starts_with("narrow"))
            .unwrap();
        let wide = s
            .gaps
            .iter()
            .position(|g| g.name.starts_with("wide"))
            .unwrap();
        let c = legs(&s.gaps[narrow].route);
        assert!(c >= w / 2.0 && c < w / 2.0 + 0.02, "{c}");
        assert!(legs(&s.gaps[wide].route) >= w / 2.0 + 0.1);
        assert!(legs(&s.detour.route) >= w / 2.0);
        let (ln, lw) = (
            s.route_length(narrow).unwrap(),
            s.route_length(wide).unwrap(),
        );
        assert!(
            lw - ln > s.robot.observation_time * s.robot.speed,
            "{ln} {lw}"
        );
        assert!(s.detour_length() - ln > 4.0, "{}", s.detour_length());
        assert!((s.route_length(narrow).unwrap() - (goal - start).norm()) < 0.5);
        // The shelf's bars: evenly spaced vertical edges beside the gap.
        let bars = s
            .world
            .vertical_edges()
            .into_iter()
            .filter(|e| e.position.y == 5.0 && e.position.x > 0.79 && e.position.x < 2.0)
            .count();
        assert!(bars >= 12, "{bars}");
    }

    #[test]
    fn a_bad_field_is_named() {
        let bad = BUILTIN_SCENE.replace("width = 0.55", "width = -0.55");
        let e = DemoScene::parse(&bad).unwrap_err();
        assert!(e.contains("robot.width"), "{e}");
        let bad = BUILTIN_SCENE.replace("bar_width = 0.06", "bar_width = 0.5");
        let e = DemoScene::parse(&bad).unwrap_err();
        assert!(e.contains("faces[0].bar_width"), "{e}");
        let bad = BUILTIN_SCENE.replace("[detour]", "[detour]\nspeed = 3");
        let e = DemoScene::parse(&bad).unwrap_err();
        assert!(e.contains("speed"), "{e}");
    }
}

/// Which board runs the firmware in the demo.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BoardKind {
    /// The simulated board (firmware core natively, behind a pty).
    Sim,
    /// The ARM firmware in QEMU.
    Qemu,
}

/// Options of a demo run.
#[derive(Clone, Debug)]
pub struct DemoOptions {
    /// The scene.
    pub scene: DemoScene,
    /// The board.
    pub board: BoardKind,
    /// Fraction of board → host bytes damaged (half corrupted, half
    /// dropped).
    pub fault_rate: f64,
    /// Seed of camera noise and faults.
    pub seed: u64,
    /// Most observe–plan–move steps before giving up.
    pub max_steps: u32,
    /// Where the figures go (`None`: no figures).
    pub out_dir: Option<std::path::PathBuf>,
    /// Extra faults (tests).
    pub faults: crate::emulator::Faults,
    /// Board ELF whose defmt table decodes the board's log (`None`: with
    /// [`BoardKind::Qemu`] the ELF QEMU runs, else no decoding).
    pub elf: Option<std::path::PathBuf>,
}

impl DemoOptions {
    /// Defaults for a scene: simulated board, no faults, seed 1.
    pub fn new(scene: DemoScene) -> Self {
        Self {
            scene,
            board: BoardKind::Sim,
            fault_rate: 0.0,
            seed: 1,
            max_steps: 8,
            out_dir: None,
            faults: Default::default(),
            elf: None,
        }
    }
}

/// One step of the loop, for the report and the figures.
#[derive(Clone, Debug, Serialize)]
pub struct DemoStep {
    /// Pose of the observation.
    pub pose: Pose,
    /// Mixtures received.
    pub mixtures: usize,
    /// Mixtures lost on the link.
    pub missing: u16,
    /// The plan's expected cost from here (s), if a plan was made.
    pub expected_cost: Option<f64>,
    /// What the plan said to do next: `go_through`, `detour`, `observe`.
    pub action: String,
    /// Waypoints driven after it.
    pub path: Vec<[f64; 2]>,
}

/// The demo's result (the last line of `glance demo`).
#[derive(Clone, Debug, Serialize)]
pub struct DemoReport {
    /// The robot reached the goal (within 0.05 m) without a collision.
    pub reached_goal: bool,
    /// Seconds spent: motion (path length / speed) + observations × time.
    pub realized_cost: f64,
    /// The first plan's expected cost plus the first observation (s).
    pub expected_cost_at_start: Option<f64>,
    /// Observations fused.
    pub observations: u64,
    /// Frames received intact.
    pub frames_ok: u64,
    /// Frames rejected (CRC, COBS, length, body).
    pub frames_bad: u64,
    /// Frames lost on the way (sequence gaps).
    pub frames_missing: u64,
    /// Frames the board sent (simulated board only: ground truth).
    pub frames_sent: Option<u64>,
    /// Accepted mixtures that differ from every mixture the board sent
    /// (simulated board only; must be 0).
    pub wrong_mixtures_accepted: Option<u64>,
    /// Mixtures lost on the link.
    pub mixtures_missing: u64,
    /// Board resets and reconnects the link survived.
    pub board_resets: u64,
    /// Port reopenings.
    pub reconnects: u64,
    /// Board log messages decoded with the ELF's defmt table (printed on
    /// stderr).
    pub log_messages: u64,
    /// Board log frames that did not decode (or arrived with no ELF).
    pub logs_undecodable: u64,
    /// Distance driven (m).
    pub distance: f64,
    /// The realised path (m, world frame).
    pub path: Vec<[f64; 2]>,
    /// Refused moves (a path the planner chose that the world did not allow).
    pub collisions: u32,
    /// The board that ran the firmware.
    pub board: String,
    /// Byte fault rate.
    pub fault_rate: f64,
    /// Where the figures are.
    pub figures: Option<String>,
    /// The steps.
    pub steps: Vec<DemoStep>,
}

/// Run the demo loop, writing human-readable progress to `out` (the final
/// JSON line is the caller's to print).
pub fn run(opts: &DemoOptions, out: &mut dyn std::io::Write) -> Result<DemoReport, String> {
    use crate::daemon::brain::{Brain, NoPlan};
    use crate::emulator::{EmulatorConfig, Faults, FirmwareCore, SimBoard};
    use crate::link::{Link, LinkConfig};
    use crate::planner::PlanNode;
    use crate::sim::{Robot, StereoCamera};
    use nalgebra::Vector2;
    use std::sync::Arc;
    let w = |out: &mut dyn std::io::Write, s: String| {
        let _ = writeln!(out, "{s}");
    };
    let scene = &opts.scene;
    let world = Arc::new(scene.world.clone());
    let mut robot = Robot::new(scene.start_pose(), scene.robot.width, scene.robot.speed);
    let mut board = match opts.board {
        BoardKind::Sim => {
            let faults = Faults {
                corrupt_rate: opts.fault_rate / 2.0,
                drop_rate: opts.fault_rate / 2.0,
                seed: opts.seed ^ 0xfa17,
                ..opts.faults.clone()
            };
            // The board starts at the firmware's defaults, like a real
            // one; the link configures it (below) exactly as it does QEMU.
            let b = SimBoard::start(
                world.clone(),
                robot.pose,
                FirmwareCore::new(),
                EmulatorConfig {
                    seed: opts.seed,
                    faults,
                    ..Default::default()
                },
            )
            .map_err(|e| format!("cannot start the simulated board: {e}"))?;
            w(out, format!("simulated board on {}", b.path().display()));
            DemoBoard::Sim(b)
        }
        BoardKind::Qemu => {
            if opts.fault_rate > 0.0 {
                return Err("--fault-rate needs the simulated board (--board sim)".into());
            }
            let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
                .parent()
                .map(std::path::Path::to_path_buf)
                .unwrap_or_default();
            let elf = crate::emulator::qemu::elf_path(&root);
            if !elf.exists() {
                return Err(format!(
                    "--board qemu: no board ELF at {} (build it with `cargo xtask test` or set GLANCE_QEMU_ELF)",
                    elf.display()
                ));
            }
            let camera = StereoCamera::new(crate::rig::Rig::default(), 2.0);
            let frame = camera.render(&world, &robot.pose, opts.seed);
            let work =
                std::env::temp_dir().join(format!("glance-demo-qemu-{}", std::process::id()));
            let q = crate::emulator::qemu::QemuBoard::start(&elf, &work, &frame)?;
            w(out, format!("QEMU board ({}) on {}", elf.display(), q.pty));
            DemoBoard::Qemu(q, camera, elf)
        }
    };
    let mut lc = LinkConfig::new(board.path());
    let qemu = matches!(board, DemoBoard::Qemu(..));
    lc.capture_timeout = std::time::Duration::from_millis(if qemu { 20_000 } else { 600 });
    lc.hello_timeout = std::time::Duration::from_millis(if qemu { 2000 } else { 600 });
    lc.hello_attempts = 8;
    lc.capture_attempts = 32;
    // Both boards get the same configuration: the firmware's default
    // thresholds and the simulator's calibrated σ_e² (SIM_CONFIG), set
    // again after every board reset.
    lc.configuration = Some(crate::emulator::SIM_CONFIG.to_wire());
    let mut link = Link::open(lc).map_err(|e| e.to_string())?;
    let elf = opts.elf.clone().or_else(|| match &board {
        DemoBoard::Qemu(_, _, elf) => Some(elf.clone()),
        DemoBoard::Sim(_) => None,
    });
    if let Some(elf) = &elf {
        link.set_defmt(crate::link::defmt_log::DefmtLog::from_elf(elf)?);
    }
    board.drain_log(&mut link);
    let hello = link.hello().cloned().ok_or("no Hello")?;
    w(
        out,
        format!(
            "handshake: board {:?}, protocol {}, rig {}×{} f = {} px, b = {} m, σ_e² = {} px² (configured)",
            hello.board.as_str(),
            hello.protocol_version,
            hello.rig.width,
            hello.rig.height,
            hello.rig.f,
            hello.rig.baseline,
            hello.rig.sigma_e2
        ),
    );
    let rig = crate::emulator::rig_from_params(&hello.rig);
    let mut brain = Brain::new(scene.prior(), rig);
    let goal = Vector2::new(scene.goal[0], scene.goal[1]);
    let t_obs = scene.robot.observation_time;
    let mut observations = 0u64;
    let mut expected_at_start = None;
    let mut steps: Vec<DemoStep> = Vec::new();
    let mut collisions = 0u32;
    let mut reached = false;
    let mut figures = FigureLog::default();
    let mut relooks = 0u32;
    let mut accepted: Vec<glance_protocol::Mixture> = Vec::new();
    const MAX_RELOOKS: u32 = 3;
    for step in 0..opts.max_steps {
        board.show(&world, robot.pose, opts.seed.wrapping_add(step as u64 + 1))?;
        let obs = link.capture();
        board.drain_log(&mut link);
        let obs = obs.map_err(|e| format!("observation {step}: {e}"))?;
        observations += 1;
        accepted.extend(obs.mixtures.iter().cloned());
        let pose = robot.pose;
        let report = brain.fuse(&pose, &obs);
        w(
            out,
            format!(
                "observation {} at ({:.2}, {:.2}, {:.0}°): {} mixtures ({} lost on the link); map: {} features ({} new, {} refuted hypotheses)",
                observations,
                pose.x,
                pose.y,
                pose.theta.to_degrees(),
                obs.mixtures.len(),
                obs.missing,
                brain.map.features.len(),
                report.created.len(),
                report.refuted
            ),
        );
        for (k, m) in obs.mixtures.iter().enumerate() {
            let hs = crate::daemon::world_hypotheses(&pose, m);
            w(
                out,
                format!(
                    "  mixture {k} (column {:.1}, rows {}-{}): {}",
                    m.segment.a(),
                    m.segment.v_top,
                    m.segment.v_bot,
                    describe_hypotheses(hs.iter().map(|(w, g)| (*w, g)))
                ),
            );
        }
        if step == 0 {
            figures.first_mixtures = obs
                .mixtures
                .iter()
                .map(|m| crate::daemon::world_hypotheses(&pose, m))
                .collect();
            figures.first_pose = Some(pose);
        }
        let mut record = DemoStep {
            pose,
            mixtures: obs.mixtures.len(),
            missing: obs.missing,
            expected_cost: None,
            action: String::new(),
            path: Vec::new(),
        };
        let planned = brain.plan(&pose);
        // A gap the prior map expects but the map lacks, after an
        // observation that lost mixtures on the link: look again from here
        // (one more observation) before settling for less.
        let unseen_gap = match &planned {
            Ok((_, _, unseen)) => !unseen.is_empty(),
            Err(NoPlan::NoGapSeen) => true,
            Err(_) => false,
        };
        if unseen_gap && obs.missing > 0 && relooks < MAX_RELOOKS {
            relooks += 1;
            let mut record = record;
            record.action = "observe again (mixtures lost on the link)".into();
            steps.push(record);
            w(
                out,
                "next: observe again from here (a gap's edges may be among the lost mixtures)"
                    .into(),
            );
            continue;
        }
        let (path, action, heading) = match planned {
            Ok((problem, plan, unseen)) => {
                if !unseen.is_empty() {
                    w(out, format!("not in the map yet: {}", unseen.join(", ")));
                }
                for g in &problem.gaps {
                    let describe = |id: u32| {
                        problem
                            .features
                            .iter()
                            .find(|f| f.id == id)
                            .map(|f| {
                                describe_hypotheses(
                                    f.hypotheses.iter().map(|h| (h.weight, &h.position)),
                                )
                            })
                            .unwrap_or_default()
                    };
                    w(
                        out,
                        format!(
                            "{}: edges {} and {}",
                            g.name,
                            describe(g.features[0]),
                            describe(g.features[1])
                        ),
                    );
                }
                w(out, format!("plan {}:\n{}", observations, plan.to_text()));
                if expected_at_start.is_none() {
                    expected_at_start = Some(plan.expected_cost + t_obs);
                }
                record.expected_cost = Some(plan.expected_cost);
                figures
                    .plans
                    .push((problem.clone(), plan.clone(), brain.map.clone()));
                match &plan.root {
                    PlanNode::GoThrough { path, name, .. } => {
                        (path.clone(), format!("go through {name}"), None)
                    }
                    PlanNode::Detour { path, .. } => {
                        let p = if path.is_empty() {
                            scene.detour.route.clone()
                        } else {
                            path.clone()
                        };
                        (p, "detour".to_string(), None)
                    }
                    PlanNode::Observe {
                        viewpoint,
                        heading,
                        name,
                        ..
                    } => (
                        vec![*viewpoint],
                        format!(
                            "observe {name} from ({:.2}, {:.2})",
                            viewpoint[0], viewpoint[1]
                        ),
                        Some(*heading),
                    ),
                }
            }
            Err(NoPlan::NoGapSeen) => {
                w(out, "no gap seen: only the detour is known passable".into());
                (scene.detour.route.clone(), "detour".into(), None)
            }
            Err(NoPlan::Problem(e)) => {
                return Err(format!("the planner refused the problem: {e}"));
            }
        };
        record.action = action.clone();
        record.path = path.clone();
        steps.push(record);
        w(out, format!("next: {action}"));
        let waypoints: Vec<Vector2<f64>> = path.iter().map(|p| Vector2::new(p[0], p[1])).collect();
        match robot.follow(&world, &waypoints) {
            Ok(_) => {}
            Err(c) => {
                collisions += 1;
                w(out, format!("move refused: {c}; taking the detour"));
                let detour: Vec<Vector2<f64>> = scene
                    .detour
                    .route
                    .iter()
                    .map(|p| Vector2::new(p[0], p[1]))
                    .collect();
                if let Err(c) = robot.follow(&world, &detour) {
                    collisions += 1;
                    w(out, format!("detour refused too: {c}"));
                    break;
                }
            }
        }
        if let Some(h) = heading {
            robot.turn_to(h);
        }
        if (robot.pose.position() - goal).norm() < 0.05 {
            reached = true;
            break;
        }
    }
    let realized = robot.motion_time() + observations as f64 * t_obs;
    w(
        out,
        format!(
            "realised path: {}",
            robot
                .trail
                .iter()
                .map(|p| format!("({:.2}, {:.2})", p[0], p[1]))
                .collect::<Vec<_>>()
                .join(" → ")
        ),
    );
    w(
        out,
        format!(
            "realised cost: {:.2} s ({:.2} m driven = {:.2} s, {} observations × {} s); expected at start: {}",
            realized,
            robot.distance,
            robot.motion_time(),
            observations,
            t_obs,
            expected_at_start.map_or("none".into(), |c| format!("{c:.2} s"))
        ),
    );
    let st = link.stats().clone();
    let figures_dir = match &opts.out_dir {
        Some(dir) => {
            figures.trail = robot.trail.clone();
            crate::demo::figures::write_all(dir, scene, &figures)?;
            w(out, format!("figures written to {}", dir.display()));
            Some(dir.display().to_string())
        }
        None => None,
    };
    drop(link);
    // Ground truth only the simulator has: was every accepted mixture one
    // the board sent, bit for bit?
    let (frames_sent, wrong) = match &board {
        DemoBoard::Sim(b) => {
            let sent = b.stats();
            let wrong = accepted
                .iter()
                .filter(|m| !sent.mixtures.iter().any(|s| &s.mixture == *m))
                .count() as u64;
            (Some(sent.frames_sent), Some(wrong))
        }
        DemoBoard::Qemu(..) => (None, None),
    };
    drop(board);
    Ok(DemoReport {
        reached_goal: reached && collisions == 0,
        realized_cost: realized,
        expected_cost_at_start: expected_at_start,
        observations,
        frames_ok: st.frames_ok,
        frames_bad: st.frames_bad,
        frames_missing: st.frames_missing,
        frames_sent,
        wrong_mixtures_accepted: wrong,
        mixtures_missing: st.mixtures_missing,
        board_resets: st.board_resets,
        reconnects: st.reconnects,
        log_messages: st.log_messages,
        logs_undecodable: st.logs_undecodable,
        distance: robot.distance,
        path: robot.trail.clone(),
        collisions,
        board: hello.board.as_str().to_string(),
        fault_rate: opts.fault_rate,
        figures: figures_dir,
        steps,
    })
}

/// Hypotheses as `weight@(x, y)±σ` (m; σ of the less certain axis),
/// separated by ` | `.
fn describe_hypotheses<'a>(hs: impl Iterator<Item = (f64, &'a crate::gauss::Gaussian2)>) -> String {
    hs.map(|(w, g)| {
        format!(
            "{:.2}@({:.2}, {:.2})±{:.3}",
            w,
            g.mean.x,
            g.mean.y,
            g.cov[(0, 0)].max(g.cov[(1, 1)]).sqrt()
        )
    })
    .collect::<Vec<_>>()
    .join(" | ")
}

/// The board of a demo run.
enum DemoBoard {
    Sim(crate::emulator::SimBoard),
    Qemu(
        crate::emulator::qemu::QemuBoard,
        crate::sim::StereoCamera,
        std::path::PathBuf,
    ),
}

impl DemoBoard {
    fn path(&self) -> String {
        match self {
            DemoBoard::Sim(b) => b.path().to_string_lossy().into_owned(),
            DemoBoard::Qemu(q, ..) => q.pty.clone(),
        }
    }

    /// Put the cameras at `pose` for the next capture.
    fn show(&self, world: &World, pose: Pose, seed: u64) -> Result<(), String> {
        match self {
            DemoBoard::Sim(b) => {
                b.set_pose(pose);
                Ok(())
            }
            DemoBoard::Qemu(q, cam, _) => q.show(&cam.render(world, &pose, seed)),
        }
    }

    /// Hand what the board logged on its own channel (the QEMU board's
    /// UART1) to the link's defmt decoder.
    fn drain_log(&mut self, link: &mut crate::link::Link) {
        if let DemoBoard::Qemu(q, ..) = self {
            let bytes = q.new_log_bytes();
            link.feed_board_log(&bytes);
        }
    }
}

/// What the figures are drawn from.
#[derive(Clone, Default)]
pub struct FigureLog {
    /// The first observation's hypotheses (world frame), per mixture.
    pub first_mixtures: Vec<Vec<(f64, crate::gauss::Gaussian2)>>,
    /// Its pose.
    pub first_pose: Option<Pose>,
    /// Every plan with its problem and the map it was made from.
    pub plans: Vec<(
        crate::planner::PlanningProblem,
        crate::planner::Plan,
        crate::fusion::WorldMap,
    )>,
    /// The realised path.
    pub trail: Vec<[f64; 2]>,
}

pub mod figures;
