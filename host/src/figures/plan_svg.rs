//! The plan on the top view, as in the paper's Fig. 11.
use std::path::Path;

use crate::planner::{Plan, PlanningProblem};

/// Write `plan` over `problem`'s top view as SVG to `out`.
pub fn write(_problem: &PlanningProblem, _plan: &Plan, _out: &Path) -> Result<(), String> {
    Err("plan SVG not implemented yet".into())
}
