//! `glance demo`: the whole loop with no hardware. The demo scene
//! (`host/scenes/demo.toml`, [`DemoScene`]) is rendered by the simulated
//! cameras, streamed row by row into the simulated board behind a real
//! pseudo-terminal ([`crate::board`]), read back over `serialport` by the
//! link ([`glance_link::Link`]), and handed to the daemon's brain
//! ([`glance_link::daemon::brain`]), which fuses and plans; the loop moves
//! the simulated robot along the plans until it reaches the goal.
//!
//! [`run`] returns the report (the last line of `glance demo`) and what the
//! figures are drawn from ([`FigureLog`]); drawing them is the caller's
//! (`glance_eval::figures::demo`).

mod board;
mod scene;

use std::sync::Arc;

use glance_link::record::{NoRecorder, Recorder, Session};

use nalgebra::Vector2;
use serde::Serialize;

use glance_link::daemon::brain::{Brain, NoPlan};
use glance_link::wire::{observation, rig_from_params, world_hypotheses};
use glance_link::Link;
use glance_model::fusion::WorldMap;
use glance_model::gauss::Gaussian2;
use glance_model::geometry::Pose;
use glance_planner::{Plan, PlanNode, PlanningProblem};

use self::board::DemoBoard;
use crate::board::{EmulatorConfig, Faults, SimBoard};
use crate::camera::StereoCamera;
use crate::robot::Robot;

pub use scene::{DemoDetour, DemoRobot, DemoScene, BUILTIN_SCENE};

/// Which board runs the firmware in the demo.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum BoardKind {
    /// The simulated board (firmware core natively, behind a pty).
    Sim,
    /// The ARM firmware in QEMU.
    Qemu,
}

/// Options of a demo run.
#[derive(Clone, Debug)]
#[non_exhaustive]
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
    /// Extra faults (tests).
    pub faults: Faults,
    /// Board ELF whose defmt table decodes the board's log (`None`: with
    /// [`BoardKind::Qemu`] the ELF QEMU runs, else no decoding).
    pub elf: Option<std::path::PathBuf>,
    /// The rig's calibration (`None`: the model.md §1 rig): the simulated
    /// cameras see through it and the board is configured with it. Its
    /// image size, when given, must be the boards' 320×240.
    pub calibration: Option<glance_model::calibration::StereoCalibration>,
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
            faults: Default::default(),
            elf: None,
            calibration: None,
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
    /// Where the figures are (set by whoever draws them).
    pub figures: Option<String>,
    /// The steps.
    pub steps: Vec<DemoStep>,
}

/// What the figures are drawn from.
#[derive(Clone, Default)]
pub struct FigureLog {
    /// The first observation's hypotheses (world frame), per mixture.
    pub first_mixtures: Vec<Vec<(f64, Gaussian2)>>,
    /// Its pose.
    pub first_pose: Option<Pose>,
    /// Every plan with its problem and the map it was made from.
    pub plans: Vec<(PlanningProblem, Plan, WorldMap)>,
    /// The realised path.
    pub trail: Vec<[f64; 2]>,
}

/// What a demo run gives: the report and what its figures are drawn from.
#[derive(Clone)]
pub struct DemoRun {
    /// The report (its `figures` still `None`).
    pub report: DemoReport,
    /// The material of the figures.
    pub figures: FigureLog,
}

/// Run the demo loop, writing human-readable progress to `out` (the final
/// JSON line is the caller's to print, the figures the caller's to draw).
pub fn run(opts: &DemoOptions, out: &mut dyn std::io::Write) -> Result<DemoRun, String> {
    run_recorded(opts, out, None)
}

/// [`run`], telling `recorder` (when given) every frame received, the
/// session, each observation with the stereo pair behind it, map, plan and
/// pose, the board's log and each progress line ([`glance_link::record`]).
pub fn run_recorded(
    opts: &DemoOptions,
    out: &mut dyn std::io::Write,
    recorder: Option<Arc<dyn Recorder>>,
) -> Result<DemoRun, String> {
    let images = recorder.is_some();
    let rec: Arc<dyn Recorder> = recorder.unwrap_or_else(|| Arc::new(NoRecorder));
    let r = rec.clone();
    let w = move |out: &mut dyn std::io::Write, s: String| {
        r.event(2, &s);
        let _ = writeln!(out, "{s}");
    };
    let scene = &opts.scene;
    let camera_rig = demo_rig(opts.calibration.as_ref())?;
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
                EmulatorConfig {
                    seed: opts.seed,
                    faults,
                    camera: camera_rig,
                    ..Default::default()
                },
            )
            .map_err(|e| format!("cannot start the simulated board: {e}"))?;
            w(out, format!("simulated board on {}", b.path().display()));
            let camera = StereoCamera::new(camera_rig, EmulatorConfig::default().noise_sigma);
            DemoBoard::Sim(b, camera, opts.seed)
        }
        BoardKind::Qemu => {
            if opts.fault_rate > 0.0 {
                return Err("--fault-rate needs the simulated board (--board sim)".into());
            }
            let elf = crate::qemu::elf_path(&crate::qemu::repo_root());
            if !elf.exists() {
                return Err(format!(
                    "--board qemu: no board ELF at {} (build it with `cargo xtask test` or set GLANCE_QEMU_ELF)",
                    elf.display()
                ));
            }
            let camera = StereoCamera::new(camera_rig, EmulatorConfig::default().noise_sigma);
            let frame = camera.render(&world, &robot.pose, opts.seed);
            let work =
                std::env::temp_dir().join(format!("glance-demo-qemu-{}", std::process::id()));
            let q = crate::qemu::QemuBoard::start(&elf, &work, &frame)?;
            w(out, format!("QEMU board ({}) on {}", elf.display(), q.pty));
            DemoBoard::Qemu(q, camera, elf)
        }
    };
    // Both boards get the same configuration, set again after every board
    // reset (crate::host_link).
    let qemu = matches!(board, DemoBoard::Qemu(..));
    let lc = crate::host_link::link_config(board.path(), &camera_rig, qemu);
    let mut link = Link::open_recorded(lc, Some(rec.clone())).map_err(|e| e.to_string())?;
    let elf = opts.elf.clone().or_else(|| match &board {
        DemoBoard::Qemu(_, _, elf) => Some(elf.clone()),
        DemoBoard::Sim(..) => None,
    });
    if let Some(elf) = &elf {
        link.set_defmt(glance_link::defmt_log::DefmtLog::from_elf(elf)?);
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
    let rig = rig_from_params(&hello.rig);
    let mut brain = Brain::new(scene.prior(), rig);
    rec.session(&Session {
        hello: &hello,
        rig: &brain.rig,
        prior: Some(&brain.prior),
        options: &brain.options,
    });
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
        let show_seed = opts.seed.wrapping_add(step as u64 + 1);
        board.show(&world, robot.pose, show_seed)?;
        rec.pose(&robot.pose);
        let obs = link.capture();
        board.drain_log(&mut link);
        let obs = obs.map_err(|e| format!("observation {step}: {e}"))?;
        observations += 1;
        accepted.extend(obs.mixtures.iter().cloned());
        let pose = robot.pose;
        if images {
            let f = board.frame(&world, pose, obs.frame_id, show_seed);
            rec.images(
                obs.frame_id,
                f.width as u32,
                f.height as u32,
                &f.left,
                &f.right,
            );
        }
        rec.observation(&obs, &pose, link.stats());
        let report = brain.fuse(&observation(pose, &obs));
        rec.map(obs.seq, &brain.map);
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
            let hs = world_hypotheses(&pose, m);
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
                .map(|m| world_hypotheses(&pose, m))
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
        rec.plan(obs.seq, &pose, &planned);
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
                        path,
                        ..
                    } => (
                        // The planner's collision-free move to the viewpoint.
                        if path.is_empty() {
                            vec![*viewpoint]
                        } else {
                            path.clone()
                        },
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
        rec.pose(&robot.pose);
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
    figures.trail = robot.trail.clone();
    drop(link);
    // Ground truth only the simulator has: was every accepted mixture one
    // the board sent, bit for bit?
    let (frames_sent, wrong) = match &board {
        DemoBoard::Sim(b, ..) => {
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
    let report = DemoReport {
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
        figures: None,
        steps,
    };
    Ok(DemoRun { report, figures })
}

/// The simulated cameras' rig: the model.md §1 rig, or its calibration's
/// `f`, `cx`, `cy`, `b` (whose image size, when given, must be the
/// boards' [`crate::native::WIDTH`] × 240).
fn demo_rig(
    c: Option<&glance_model::calibration::StereoCalibration>,
) -> Result<glance_model::rig::Rig, String> {
    let rig = glance_model::rig::Rig::default();
    let Some(c) = c else { return Ok(rig) };
    if let Some((w, h)) = c.size {
        if (w, h) != (rig.width, rig.height) {
            return Err(format!(
                "--calib: the calibration is for {w}×{h} images, the boards' cameras deliver {}×{}",
                rig.width, rig.height
            ));
        }
    }
    Ok(c.apply(&rig))
}

/// Hypotheses as `weight@(x, y)±σ` (m; σ of the less certain axis),
/// separated by ` | `.
fn describe_hypotheses<'a>(hs: impl Iterator<Item = (f64, &'a Gaussian2)>) -> String {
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
