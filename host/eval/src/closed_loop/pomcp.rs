//! The POMCP peer of the `pomcp` policies: `scripts/pomcp_peer.py`
//! (POMCP from `pomdp-py`, in the venv made by `cargo xtask setup`), one
//! long-running process per benchmark worker, one JSON line per decision
//! each way. The request is the decision problem as
//! [`glance_planner::pomdp::export`] gives it; the script's docstring
//! documents the generative model.

use std::io::{BufRead, BufReader, Write};
use std::process::{Child, ChildStdin, ChildStdout, Command, Stdio};

use serde::{Deserialize, Serialize};

use glance_planner::pomdp::{PomdpAction, PomdpModel};
use glance_sim::qemu::repo_root;

use crate::peer::python;

/// Particles of the initial belief at every decision.
pub const PARTICLES: usize = 1000;

/// Looks per undecided gap offered to POMCP
/// ([`glance_planner::pomdp::export`]).
pub const LOOKS_PER_GAP: usize = 8;

#[derive(Serialize)]
struct Request<'a> {
    model: &'a PomdpModel,
    budget_s: f64,
    seed: u64,
    particles: usize,
}

#[derive(Deserialize)]
struct Reply {
    #[serde(default)]
    action: Option<String>,
    #[serde(default)]
    index: usize,
    #[serde(default)]
    sims: i64,
    #[serde(default)]
    expected: Option<f64>,
    #[serde(default)]
    error: Option<String>,
}

/// One decision of the peer.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Decision {
    /// What to do.
    pub action: PomdpAction,
    /// Simulations POMCP ran.
    pub sims: i64,
    /// POMCP's estimate of the expected cost (s) of the chosen action.
    pub expected: Option<f64>,
}

/// The running peer.
pub struct PomcpPeer {
    child: Child,
    stdin: ChildStdin,
    stdout: BufReader<ChildStdout>,
}

impl PomcpPeer {
    /// Start the peer; an error says how to install it.
    pub fn start() -> Result<Self, String> {
        let script = repo_root().join("scripts").join("pomcp_peer.py");
        let py = python();
        let mut child = Command::new(&py)
            .arg(&script)
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .map_err(|e| {
                format!(
                    "the POMCP peer ({} {}): {e}",
                    py.display(),
                    script.display()
                )
            })?;
        let (Some(stdin), Some(stdout)) = (child.stdin.take(), child.stdout.take()) else {
            return Err("the POMCP peer has no pipes".into());
        };
        Ok(Self {
            child,
            stdin,
            stdout: BufReader::new(stdout),
        })
    }

    /// Whether the peer's Python has `pomdp_py` (what `start` needs).
    pub fn available() -> bool {
        Command::new(python())
            .args(["-c", "import pomdp_py"])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .status()
            .is_ok_and(|s| s.success())
    }

    /// POMCP's choice on `model` with `budget_s` seconds of planning.
    pub fn decide(
        &mut self,
        model: &PomdpModel,
        budget_s: f64,
        seed: u64,
    ) -> Result<Decision, String> {
        let req = Request {
            model,
            budget_s,
            seed,
            particles: PARTICLES,
        };
        let mut line = serde_json::to_string(&req).map_err(|e| e.to_string())?;
        line.push('\n');
        self.stdin
            .write_all(line.as_bytes())
            .and_then(|_| self.stdin.flush())
            .map_err(|e| {
                format!(
                    "the POMCP peer stopped reading: {e} (pomdp-py installed? `cargo xtask setup`)"
                )
            })?;
        let mut reply = String::new();
        let n = self
            .stdout
            .read_line(&mut reply)
            .map_err(|e| format!("the POMCP peer: {e}"))?;
        if n == 0 {
            return Err("the POMCP peer exited (pomdp-py installed? `cargo xtask setup`)".into());
        }
        let r: Reply = serde_json::from_str(&reply)
            .map_err(|e| format!("the POMCP peer's reply {:?}: {e}", reply.trim()))?;
        if let Some(e) = r.error {
            return Err(format!("the POMCP peer: {e}"));
        }
        let action = match r.action.as_deref() {
            Some("look") => PomdpAction::Look(r.index),
            Some("through") => PomdpAction::Through(r.index),
            Some("detour") => PomdpAction::Detour,
            other => return Err(format!("the POMCP peer chose {other:?}")),
        };
        Ok(Decision {
            action,
            sims: r.sims,
            expected: r.expected.filter(|c| c.is_finite()),
        })
    }
}

impl Drop for PomcpPeer {
    fn drop(&mut self) {
        // The script keeps nothing between decisions: stop it.
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// A POMCP decision carried out as a plan node.
pub struct PomcpPlan {
    /// The problem decided on (the one glance plans on).
    pub problem: glance_planner::PlanningProblem,
    /// The chosen move.
    pub node: glance_planner::PlanNode,
    /// POMCP's expected cost (s) of it (the node's own cost when POMCP
    /// has no estimate).
    pub expected: f64,
    /// Time taken (ms): the export and the peer's round trip.
    pub ms: f64,
}

/// Decide with POMCP from the robot at `pose`: glance's plan on the same
/// problem is timed first, and POMCP gets `factor` times that time.
pub fn plan(
    brain: &glance_link::daemon::brain::Brain,
    pose: &glance_model::geometry::Pose,
    peer: &mut PomcpPeer,
    factor: f64,
    seed: u64,
) -> Result<Result<PomcpPlan, glance_link::daemon::brain::NoPlan>, String> {
    let t0 = std::time::Instant::now();
    let (problem, _, _) = match brain.plan(pose) {
        Ok(p) => p,
        Err(e) => return Ok(Err(e)),
    };
    let glance_ms = t0.elapsed().as_secs_f64() * 1e3;
    let t1 = std::time::Instant::now();
    let export = glance_planner::pomdp::export(&problem, LOOKS_PER_GAP);
    let d = peer.decide(&export.model, glance_ms * factor / 1e3, seed)?;
    let node = export
        .node(d.action)
        .ok_or_else(|| format!("the POMCP peer chose {:?}, not in the model", d.action))?;
    let ms = t1.elapsed().as_secs_f64() * 1e3;
    let expected = d.expected.unwrap_or_else(|| node.cost());
    Ok(Ok(PomcpPlan {
        problem,
        node,
        expected,
        ms,
    }))
}
