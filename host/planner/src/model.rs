//! The planning problem and what the planner precomputes from it.
//!
//! [`PlanningProblem`] is the planner's input, built either from a scene file
//! ([`crate::scene`]) or from a live map ([`PlanningProblem::from_map`]). All
//! positions are world-frame metres (SPEC §1), costs are seconds.
//!
//! [`Observability`] is the small seam between the planner and the
//! visibility/disambiguation models: whether a point is seen from a pose
//! (field of view, range, occlusion) and whether a viewpoint resolves a
//! feature's ambiguity (SPEC §5). [`MinimalObservability`] is the planner's
//! own implementation; any other (e.g. the fusion engineer's full SPEC §5
//! check) can be plugged in through [`Tables::build`].

use nalgebra::{Matrix2, Vector2};

use crate::gauss::{Feature, Gaussian2, CHI2_2_99};
use crate::geometry::Pose;
use crate::rig::Rig;
use crate::width::{decided, distance, outcome, predicted_obs_var, Outcome, Width};

/// Largest number of features a problem may have (bitmasks are `u32`).
pub const MAX_FEATURES: usize = 16;
/// Largest number of gaps a problem may have.
pub const MAX_GAPS: usize = 8;
/// Largest number of hypotheses per feature.
pub const MAX_HYPOTHESES: usize = 8;

/// The robot as the planner sees it.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct RobotModel {
    /// Robot width `W`, metres (eq. 5).
    pub width: f64,
    /// Travel speed, m/s: motion cost = path length / speed.
    pub speed: f64,
    /// Time for one observation (capture, match, fuse), seconds.
    pub observation_time: f64,
}

impl Default for RobotModel {
    fn default() -> Self {
        Self {
            width: 0.55,
            speed: 0.4,
            observation_time: 3.0,
        }
    }
}

/// A gap between two features the robot may drive through.
#[derive(Clone, Debug, PartialEq)]
pub struct Gap {
    /// Human-readable name (for plans and figures).
    pub name: String,
    /// Ids of the two features bounding the gap.
    pub features: [u32; 2],
    /// Route through the gap to the goal: world-frame waypoints (m). The
    /// robot drives straight to `route[0]`, then along the polyline.
    pub route: Vec<Vector2<f64>>,
}

/// The detour: always available, never needs an observation.
#[derive(Clone, Debug, PartialEq)]
pub enum Detour {
    /// Waypoints (m) from wherever the robot is: straight to the first one,
    /// then along the polyline to the goal.
    Route(Vec<Vector2<f64>>),
    /// A fixed time (s) from the start pose; from anywhere else the robot
    /// first drives straight back to the start.
    Cost(f64),
}

/// A convex or concave polygon obstacle (world-frame vertices, metres).
#[derive(Clone, Debug, PartialEq)]
pub struct Obstacle {
    /// Vertices in order (either orientation).
    pub polygon: Vec<Vector2<f64>>,
}

impl Obstacle {
    /// True when `p` is inside the polygon (even-odd rule).
    pub fn contains(&self, p: &Vector2<f64>) -> bool {
        let n = self.polygon.len();
        let mut inside = false;
        for i in 0..n {
            let a = self.polygon[i];
            let b = self.polygon[(i + 1) % n];
            if (a.y > p.y) != (b.y > p.y) {
                let x = a.x + (p.y - a.y) * (b.x - a.x) / (b.y - a.y);
                if p.x < x {
                    inside = !inside;
                }
            }
        }
        inside
    }

    /// Distance (m) from `p` to the polygon's boundary.
    pub fn boundary_distance(&self, p: &Vector2<f64>) -> f64 {
        let n = self.polygon.len();
        (0..n)
            .map(|i| point_segment_distance(p, &self.polygon[i], &self.polygon[(i + 1) % n]))
            .fold(f64::INFINITY, f64::min)
    }

    /// True when the open segment from `a` to `b` crosses the boundary,
    /// ignoring crossings within `tol` metres of `b` (a feature on the
    /// obstacle's own corner is not occluded by it).
    pub fn blocks(&self, a: &Vector2<f64>, b: &Vector2<f64>, tol: f64) -> bool {
        let n = self.polygon.len();
        let len = (b - a).norm();
        if len <= tol {
            return false;
        }
        let t_max = 1.0 - tol / len;
        for i in 0..n {
            let c = self.polygon[i];
            let d = self.polygon[(i + 1) % n];
            if let Some(t) = crate::visibility::segment_crossing(a, b, &c, &d) {
                if t < t_max {
                    return true;
                }
            }
        }
        false
    }
}

fn point_segment_distance(p: &Vector2<f64>, a: &Vector2<f64>, b: &Vector2<f64>) -> f64 {
    let ab = b - a;
    let l2 = ab.norm_squared();
    let t = if l2 > 0.0 {
        ((p - a).dot(&ab) / l2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (p - (a + ab * t)).norm()
}

/// Length (m) of a polyline.
pub fn polyline_length(route: &[Vector2<f64>]) -> f64 {
    route.windows(2).map(|w| (w[1] - w[0]).norm()).sum()
}

/// Everything the planner needs. Build it with [`PlanningProblem::from_map`]
/// (the daemon: current map and pose) or from a scene file
/// ([`crate::scene::Scene::problem`]); both validate.
#[derive(Clone, Debug, PartialEq)]
pub struct PlanningProblem {
    /// Where the robot is now (world frame).
    pub pose: Pose,
    /// The pose the current mixtures were captured from: a new viewpoint
    /// resolves an ambiguity when it looks from a different enough direction
    /// (SPEC §5). Usually the same as `pose`.
    pub capture: Pose,
    /// The goal (world frame, m); informational, routes end there.
    pub goal: Vector2<f64>,
    /// Width, speed and observation time.
    pub robot: RobotModel,
    /// The stereo rig (quantization model of predicted observations).
    pub rig: Rig,
    /// Heights (m above the floor) `(bottom, top)` of the vertical segments,
    /// used to predict how many image rows they will cover.
    pub segment: (f64, f64),
    /// The uncertain features: mixtures of hypotheses (world frame).
    pub features: Vec<Feature>,
    /// Gaps, each bounded by two features of `features`.
    pub gaps: Vec<Gap>,
    /// The detour.
    pub detour: Detour,
    /// Obstacles: occlude the view; viewpoints inside them are removed.
    pub obstacles: Vec<Obstacle>,
    /// Candidate viewpoints for the next observations (world frame, m).
    pub viewpoints: Vec<Vector2<f64>>,
    /// Largest number of further observations in a plan.
    pub max_observations: u32,
}

/// Why a problem is not plannable.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{field}: {reason}")]
pub struct ProblemError {
    /// Path of the offending field, e.g. `gaps[1].features[0]`.
    pub field: String,
    /// What is wrong with it.
    pub reason: String,
}

fn err(field: impl Into<String>, reason: impl Into<String>) -> ProblemError {
    ProblemError {
        field: field.into(),
        reason: reason.into(),
    }
}

impl PlanningProblem {
    /// A problem from a live map: the fused `features` (world frame), the
    /// robot `pose` (also taken as the capture pose), the `gaps` (pairs of
    /// feature ids with their routes), the `detour`, the robot and rig, the
    /// candidate `viewpoints` and the observation budget. Obstacles are
    /// optional for a live map (pass an empty list); segment heights default
    /// to `(0, 1)` m. Validates like a scene file.
    #[allow(clippy::too_many_arguments)]
    pub fn from_map(
        pose: Pose,
        features: Vec<Feature>,
        gaps: Vec<Gap>,
        detour: Detour,
        robot: RobotModel,
        rig: Rig,
        viewpoints: Vec<Vector2<f64>>,
        max_observations: u32,
    ) -> Result<Self, ProblemError> {
        let p = Self {
            pose,
            capture: pose,
            goal: gaps
                .first()
                .and_then(|g| g.route.last().copied())
                .unwrap_or(pose.position()),
            robot,
            rig,
            segment: (0.0, 1.0),
            features,
            gaps,
            detour,
            obstacles: Vec::new(),
            viewpoints,
            max_observations,
        };
        p.validate()?;
        Ok(p)
    }

    /// Candidate viewpoints on a lattice: `x` in `[x0, x1]`, `y` in
    /// `[y0, y1]`, `spacing` metres apart, without points inside an obstacle
    /// or closer than `clearance` metres to one.
    pub fn lattice(
        x: (f64, f64),
        y: (f64, f64),
        spacing: f64,
        obstacles: &[Obstacle],
        clearance: f64,
    ) -> Vec<Vector2<f64>> {
        let mut out = Vec::new();
        if spacing <= 0.0 || !spacing.is_finite() {
            return out;
        }
        let nx = ((x.1 - x.0) / spacing + 1e-9).floor().max(0.0) as usize;
        let ny = ((y.1 - y.0) / spacing + 1e-9).floor().max(0.0) as usize;
        for j in 0..=ny {
            for i in 0..=nx {
                let p = Vector2::new(x.0 + i as f64 * spacing, y.0 + j as f64 * spacing);
                if obstacles
                    .iter()
                    .all(|o| !o.contains(&p) && o.boundary_distance(&p) >= clearance)
                {
                    out.push(p);
                }
            }
        }
        out
    }

    /// Check the problem; the error names the field and why.
    pub fn validate(&self) -> Result<(), ProblemError> {
        let r = &self.robot;
        if !(r.width > 0.0 && r.width.is_finite()) {
            return Err(err("robot.width", "must be a positive number of metres"));
        }
        if !(r.speed > 0.0 && r.speed.is_finite()) {
            return Err(err("robot.speed", "must be a positive number of m/s"));
        }
        if !(r.observation_time >= 0.0 && r.observation_time.is_finite()) {
            return Err(err(
                "robot.observation_time",
                "must be a non-negative number of seconds",
            ));
        }
        if self.features.len() > MAX_FEATURES {
            return Err(err(
                "features",
                format!("at most {MAX_FEATURES} features are supported"),
            ));
        }
        for (i, f) in self.features.iter().enumerate() {
            validate_feature(&format!("features[{i}]"), f)?;
            if self.features[..i].iter().any(|g| g.id == f.id) {
                return Err(err(
                    format!("features[{i}].id"),
                    format!("feature id {} is used twice", f.id),
                ));
            }
        }
        if self.gaps.is_empty() {
            return Err(err("gaps", "at least one gap is needed"));
        }
        if self.gaps.len() > MAX_GAPS {
            return Err(err(
                "gaps",
                format!("at most {MAX_GAPS} gaps are supported"),
            ));
        }
        for (i, g) in self.gaps.iter().enumerate() {
            for (k, id) in g.features.iter().enumerate() {
                if !self.features.iter().any(|f| f.id == *id) {
                    return Err(err(
                        format!("gaps[{i}].features[{k}]"),
                        format!("no feature with id {id}"),
                    ));
                }
            }
            if g.features[0] == g.features[1] {
                return Err(err(
                    format!("gaps[{i}].features"),
                    "a gap needs two different features",
                ));
            }
            validate_route(&format!("gaps[{i}].route"), &g.route)?;
        }
        match &self.detour {
            Detour::Route(route) => validate_route("detour.route", route)?,
            Detour::Cost(c) => {
                if !(*c >= 0.0 && c.is_finite()) {
                    return Err(err(
                        "detour.cost",
                        "must be a non-negative number of seconds",
                    ));
                }
            }
        }
        for (i, o) in self.obstacles.iter().enumerate() {
            if o.polygon.len() < 3 {
                return Err(err(
                    format!("obstacles[{i}].polygon"),
                    "needs at least three vertices",
                ));
            }
            if o.polygon
                .iter()
                .any(|p| !(p.x.is_finite() && p.y.is_finite()))
            {
                return Err(err(
                    format!("obstacles[{i}].polygon"),
                    "vertices must be finite",
                ));
            }
        }
        if self.max_observations > 8 {
            return Err(err(
                "max_observations",
                "at most 8 observations are supported",
            ));
        }
        if !(self.segment.0.is_finite()
            && self.segment.1.is_finite()
            && self.segment.1 > self.segment.0)
        {
            return Err(err("segment", "top must be above bottom (metres)"));
        }
        let rig = &self.rig;
        if !(rig.f > 0.0 && rig.baseline > 0.0 && rig.d_min > 0.0 && rig.d_max > rig.d_min) {
            return Err(err(
                "rig",
                "needs f > 0, baseline > 0 and 0 < d_min < d_max",
            ));
        }
        if !(rig.sigma_e2 > 0.0 && rig.sigma_e2.is_finite()) {
            return Err(err("rig.sigma_e2", "must be a positive number of px²"));
        }
        Ok(())
    }

    /// Index of the feature with `id`.
    pub fn feature_index(&self, id: u32) -> Option<usize> {
        self.features.iter().position(|f| f.id == id)
    }
}

fn validate_feature(path: &str, f: &Feature) -> Result<(), ProblemError> {
    if f.hypotheses.is_empty() {
        return Err(err(
            format!("{path}.hypotheses"),
            "a feature needs at least one hypothesis",
        ));
    }
    if f.hypotheses.len() > MAX_HYPOTHESES {
        return Err(err(
            format!("{path}.hypotheses"),
            format!("at most {MAX_HYPOTHESES} hypotheses are supported"),
        ));
    }
    let mut sum = 0.0;
    for (k, h) in f.hypotheses.iter().enumerate() {
        if !(0.0..=1.0).contains(&h.weight) {
            return Err(err(
                format!("{path}.hypotheses[{k}].weight"),
                "must be in [0, 1]",
            ));
        }
        sum += h.weight;
        let m = h.position.mean;
        if !(m.x.is_finite() && m.y.is_finite()) {
            return Err(err(
                format!("{path}.hypotheses[{k}].mean"),
                "must be finite",
            ));
        }
        if !h.position.is_spd() {
            return Err(err(
                format!("{path}.hypotheses[{k}].cov"),
                "must be symmetric positive definite",
            ));
        }
    }
    if (sum - 1.0).abs() > 1e-6 {
        return Err(err(
            format!("{path}.hypotheses"),
            format!("weights must sum to 1 (they sum to {sum})"),
        ));
    }
    Ok(())
}

fn validate_route(path: &str, route: &[Vector2<f64>]) -> Result<(), ProblemError> {
    if route.is_empty() {
        return Err(err(path, "needs at least one waypoint"));
    }
    if route.iter().any(|p| !(p.x.is_finite() && p.y.is_finite())) {
        return Err(err(path, "waypoints must be finite"));
    }
    Ok(())
}

/// What the planner needs from the visibility and disambiguation models.
pub trait Observability {
    /// Whether the world point `p` (m) is seen by the rig at `pose`: in the
    /// field of view, in range, not occluded.
    fn visible(&self, pose: &Pose, p: &Vector2<f64>) -> bool;

    /// Whether an observation from `pose` resolves the ambiguity of
    /// `feature` (SPEC §5): every hypothesis taken as the true one in turn,
    /// a repeated false match could not be confused with the others.
    fn resolves(&self, pose: &Pose, feature: &Feature) -> bool;
}

/// The planner's own visibility and disambiguation predicate, enough to
/// plan with until the full models are plugged in.
///
/// * Visible: range within `[min_range, max_range]` of the rig, bearing
///   within the half field of view, the sight line not crossing an obstacle
///   (crossings within 2 cm of the point are its own corner).
/// * Resolves (SPEC §5, closed form): for each hypothesis `T` and each other
///   hypothesis `F`, a repeated false match lies on the ray from the new
///   left or right optical centre through `T`. On each ray the minimum over
///   positions of the Mahalanobis distance to `F` is found in closed form
///   for the covariance predicted at `T`, then once more with the
///   covariance predicted at that closest point, the position restricted to
///   the rig's depth range. The ambiguity is resolved when the minimum
///   exceeds χ²(2, 0.99) for every pair and every hypothesis is visible.
pub struct MinimalObservability<'a> {
    /// The rig.
    pub rig: &'a Rig,
    /// Occluders.
    pub obstacles: &'a [Obstacle],
    /// Segment heights (m) for the covariance prediction.
    pub segment: (f64, f64),
}

impl Observability for MinimalObservability<'_> {
    fn visible(&self, pose: &Pose, p: &Vector2<f64>) -> bool {
        let c = pose.world_to_camera(p);
        if c.y <= 0.0 {
            return false;
        }
        let range = c.y;
        if range > self.rig.max_range() || range < self.rig.min_range() {
            return false;
        }
        if c.x.atan2(c.y).abs() > self.rig.half_fov() {
            return false;
        }
        let from = pose.position();
        !self.obstacles.iter().any(|o| o.blocks(&from, p, 0.02))
    }

    fn resolves(&self, pose: &Pose, feature: &Feature) -> bool {
        let hs = &feature.hypotheses;
        if hs.len() < 2 {
            return true;
        }
        if hs.iter().any(|h| !self.visible(pose, &h.position.mean)) {
            return false;
        }
        let b = self.rig.baseline / 2.0;
        let cams = [
            pose.camera_to_world(&Vector2::new(-b, 0.0)),
            pose.camera_to_world(&Vector2::new(b, 0.0)),
        ];
        for (i, t) in hs.iter().enumerate() {
            for (j, f) in hs.iter().enumerate() {
                if i == j {
                    continue;
                }
                for c in &cams {
                    if self.min_ray_mahalanobis(pose, c, &t.position.mean, &f.position) <= CHI2_2_99
                    {
                        return false;
                    }
                }
            }
        }
        true
    }
}

impl MinimalObservability<'_> {
    /// Minimum over points `F'` on the ray from optical centre `c` through
    /// `t` (within the depth range) of the Mahalanobis distance between `F'`
    /// (covariance predicted from `pose`) and `f`.
    fn min_ray_mahalanobis(
        &self,
        pose: &Pose,
        c: &Vector2<f64>,
        t: &Vector2<f64>,
        f: &Gaussian2,
    ) -> f64 {
        let dir = t - c;
        let n = dir.norm();
        if n <= 0.0 {
            return 0.0;
        }
        let dir = dir / n;
        // Depth along the optical axis of a point c + s·dir.
        let axis = Vector2::new(pose.theta.cos(), pose.theta.sin());
        let cosang = dir.dot(&axis).max(1e-6);
        let s_lo = self.rig.min_range() / cosang;
        let s_hi = self.rig.max_range() / cosang;
        let (zb, zt) = self.segment;
        let cov_at = |p: &Vector2<f64>| -> Matrix2<f64> {
            self.rig
                .predict_world(pose, p, zb, zt)
                .map(|g| g.cov)
                .unwrap_or_else(|| Matrix2::identity() * 1e-6)
        };
        let mut s = n;
        let mut best = f64::INFINITY;
        for _ in 0..2 {
            let p = c + dir * s;
            let m = match (f.cov + cov_at(&p)).try_inverse() {
                Some(m) => m,
                None => return 0.0,
            };
            // Minimise (c + s d − μ_F)ᵀ M (c + s d − μ_F) over s.
            let q = c - f.mean;
            let a = (dir.transpose() * m * dir)[(0, 0)];
            let bq = (dir.transpose() * m * q)[(0, 0)];
            s = if a > 0.0 { -bq / a } else { n };
            s = s.clamp(s_lo, s_hi);
            let r = c + dir * s - f.mean;
            best = (r.transpose() * m * r)[(0, 0)];
        }
        best
    }
}

/// A position in the search: a candidate viewpoint index or the start.
pub type Pos = usize;

/// What the planner precomputes once per problem: indices, costs from every
/// viewpoint, validity of every (viewpoint, target gap), predicted
/// observation variances and the eq. 5 outcomes of first observations.
///
/// The SPEC §5 disambiguation check (the expensive part: a search along
/// four half-lines per ordered pair of hypotheses) is *not* precomputed: it
/// is evaluated on first use per (viewpoint, target gap, feature) and
/// memoised ([`Tables::resolves_feature`], [`Tables::resolve_mask`]), so
/// only the checks the search actually asks for are paid for.
pub struct Tables<'a> {
    /// Number of candidate viewpoints; position `n_v` is the start.
    pub n_v: usize,
    /// Positions (m): viewpoints then the start.
    pub pos: Vec<Vector2<f64>>,
    /// For each gap, the indices of its two features.
    pub gap_features: Vec<[usize; 2]>,
    /// Hypothesis count per feature.
    pub n_hyp: Vec<usize>,
    /// Hypothesis weights per feature.
    pub weights: Vec<Vec<f64>>,
    /// `through[p * n_g + g]`: time (s) to go through gap `g` from position `p`.
    pub through: Vec<f64>,
    /// `detour[p]`: time (s) of the detour from position `p`.
    pub detour: Vec<f64>,
    /// Prior width of gap `g` under hypotheses `(ha, hb)`:
    /// `prior[g][ha * MAX_HYPOTHESES + hb]`.
    pub prior: Vec<Vec<Width>>,
    /// `valid[v * n_g + g]`: the rig at `v` looking at gap `g` sees both of
    /// its features (every hypothesis).
    pub valid: Vec<bool>,
    /// Memo of the SPEC §5 check, `resolve_memo[(v * n_g + g) * n_f + f]`:
    /// 0 not computed yet, 1 feature `f` not resolved from `v` looking at
    /// `g`, 2 resolved.
    resolve_memo: Vec<std::cell::Cell<u8>>,
    /// Memo of the cell counts, `count_memo[(c * n_g + g) * 4 + need]`
    /// (`u32::MAX`: not computed yet); see [`Tables::cell_count`].
    count_memo: Vec<std::cell::Cell<u32>>,
    /// The observability model the memo is filled from.
    obs: &'a dyn Observability,
    /// The problem's features (world frame).
    features: &'a [Feature],
    /// SPEC §5 checks run so far (statistics).
    pub resolve_checks: std::cell::Cell<u64>,
    /// Heading (rad) of the rig at `v` looking at gap `g`.
    pub heading: Vec<f64>,
    /// Predicted width observation variance (m²) at `v` for gap `g` under
    /// `(ha, hb)`: `obs_var[(v * n_g + g) * H² + ha * H + hb]`, `H = MAX_HYPOTHESES`.
    pub obs_var: Vec<f64>,
    /// Eq. 5 outcome of the first observation, same index as `obs_var`.
    pub first: Vec<Outcome>,
    /// The viewpoint grid for region pruning.
    pub cells: Vec<Cell>,
    /// Smallest predicted width observation variance (m²) over all
    /// viewpoints per `(g, ha, hb)`: index `(g * H + ha) * H + hb`.
    pub min_obs_var: Vec<f64>,
    /// Per gap: first waypoint of the route and the route's length (m).
    pub gap_routes: Vec<(Vector2<f64>, f64)>,
    /// The detour: `Ok((first waypoint, length))` (m) or `Err(cost)` (s)
    /// from the start.
    pub detour_kind: Result<(Vector2<f64>, f64), f64>,
    /// Robot width (m).
    pub robot_width: f64,
    /// Speed (m/s).
    pub speed: f64,
    /// Observation time (s).
    pub t_obs: f64,
}

/// A cell of the viewpoint grid used for region pruning.
#[derive(Clone, Debug)]
pub struct Cell {
    /// Lower-left corner of the members' bounding box (m).
    pub lo: Vector2<f64>,
    /// Upper-right corner (m).
    pub hi: Vector2<f64>,
    /// Viewpoint indices in the cell.
    pub members: Vec<usize>,
    /// Smallest predicted width observation variance (m²) over the members,
    /// per `(g, ha, hb)`: index `(g * H + ha) * H + hb`, `H = MAX_HYPOTHESES`.
    pub min_var: Vec<f64>,
    /// Eq. 5 `P_passable` of a first observation with that smallest
    /// variance (an upper bound over the members), same index.
    pub min_var_pass: Vec<f64>,
}

fn box_distance(lo: &Vector2<f64>, hi: &Vector2<f64>, p: &Vector2<f64>) -> f64 {
    let dx = (lo.x - p.x).max(0.0).max(p.x - hi.x);
    let dy = (lo.y - p.y).max(0.0).max(p.y - hi.y);
    (dx * dx + dy * dy).sqrt()
}

/// Index into the per-(viewpoint, gap, ha, hb) tables.
pub fn hyp_index(n_g: usize, v: usize, g: usize, ha: usize, hb: usize) -> usize {
    ((v * n_g + g) * MAX_HYPOTHESES + ha) * MAX_HYPOTHESES + hb
}

impl<'a> Tables<'a> {
    /// Precompute everything for `problem` with the given observability
    /// model (the SPEC §5 checks are left to first use).
    #[allow(clippy::needless_range_loop)]
    pub fn build(problem: &'a PlanningProblem, obs: &'a dyn Observability) -> Tables<'a> {
        let n_v = problem.viewpoints.len();
        let n_g = problem.gaps.len();
        let mut pos = problem.viewpoints.clone();
        pos.push(problem.pose.position());
        let speed = problem.robot.speed;
        let gap_features: Vec<[usize; 2]> = problem
            .gaps
            .iter()
            .map(|g| {
                [
                    problem.feature_index(g.features[0]).unwrap_or(0),
                    problem.feature_index(g.features[1]).unwrap_or(0),
                ]
            })
            .collect();
        let n_hyp: Vec<usize> = problem
            .features
            .iter()
            .map(|f| f.hypotheses.len())
            .collect();
        let weights: Vec<Vec<f64>> = problem
            .features
            .iter()
            .map(|f| {
                // Renormalise so every joint weight sums to 1 exactly.
                let sum: f64 = f.hypotheses.iter().map(|h| h.weight).sum();
                f.hypotheses
                    .iter()
                    .map(|h| if sum > 0.0 { h.weight / sum } else { 0.0 })
                    .collect()
            })
            .collect();

        let mut through = Vec::with_capacity(pos.len() * n_g);
        let mut detour = Vec::with_capacity(pos.len());
        let start = problem.pose.position();
        for p in &pos {
            for g in &problem.gaps {
                let first = g.route.first().copied().unwrap_or(*p);
                through.push(((p - first).norm() + polyline_length(&g.route)) / speed);
            }
            detour.push(match &problem.detour {
                Detour::Route(r) => {
                    let first = r.first().copied().unwrap_or(*p);
                    ((p - first).norm() + polyline_length(r)) / speed
                }
                Detour::Cost(c) => c + (p - start).norm() / speed,
            });
        }

        let h2 = MAX_HYPOTHESES * MAX_HYPOTHESES;
        let mut prior = vec![
            vec![
                Width {
                    mean: 0.0,
                    var: 0.0
                };
                h2
            ];
            n_g
        ];
        for (g, [fa, fb]) in gap_features.iter().enumerate() {
            for (ha, a) in problem.features[*fa].hypotheses.iter().enumerate() {
                for (hb, b) in problem.features[*fb].hypotheses.iter().enumerate() {
                    let (mean, var) = distance(&a.position, &b.position);
                    prior[g][ha * MAX_HYPOTHESES + hb] = Width { mean, var };
                }
            }
        }

        let mut valid = vec![false; n_v * n_g];
        let mut heading = vec![0.0; n_v * n_g];
        let mut obs_var = vec![f64::NAN; n_v * n_g * h2];
        let mut first = vec![
            Outcome {
                passable: 0.0,
                impassable: 0.0,
                undecided: 1.0,
                band_low: 0.0,
                band_high: 0.0,
                posterior_sigma: 0.0,
                mean_sigma: 0.0,
            };
            n_v * n_g * h2
        ];
        let (zb, zt) = problem.segment;
        for v in 0..n_v {
            let vp = pos[v];
            for (g, [fa, fb]) in gap_features.iter().enumerate() {
                let fa_ = &problem.features[*fa];
                let fb_ = &problem.features[*fb];
                // Look at the midpoint of the two mixtures' means.
                let mid = (mixture_mean(fa_) + mixture_mean(fb_)) / 2.0;
                let pose = Pose::looking_at(vp, mid);
                let i = v * n_g + g;
                heading[i] = pose.theta;
                let sees_all = |f: &Feature| {
                    f.hypotheses
                        .iter()
                        .all(|h| obs.visible(&pose, &h.position.mean))
                };
                if !(sees_all(fa_) && sees_all(fb_)) {
                    continue;
                }
                let mut ok = true;
                for (ha, a) in fa_.hypotheses.iter().enumerate() {
                    for (hb, b) in fb_.hypotheses.iter().enumerate() {
                        let k = hyp_index(n_g, v, g, ha, hb);
                        match predicted_obs_var(
                            &problem.rig,
                            &pose,
                            &a.position.mean,
                            &b.position.mean,
                            zb,
                            zt,
                        ) {
                            Some(var) if var.is_finite() => {
                                obs_var[k] = var;
                                first[k] = outcome(
                                    &prior[g][ha * MAX_HYPOTHESES + hb],
                                    var,
                                    problem.robot.width,
                                );
                            }
                            _ => ok = false,
                        }
                    }
                }
                valid[i] = ok;
            }
        }
        // Viewpoint grid: about 25 viewpoints per cell.
        let mut cells = Vec::new();
        if n_v > 0 {
            let (mut lo, mut hi) = (pos[0], pos[0]);
            for p in &pos[..n_v] {
                lo = lo.inf(p);
                hi = hi.sup(p);
            }
            let area = ((hi.x - lo.x) * (hi.y - lo.y)).max(1e-6);
            let side = (area * 25.0 / n_v as f64).sqrt().max(1e-3);
            let nx = (((hi.x - lo.x) / side).floor() as usize + 1).min(1024);
            let ny = (((hi.y - lo.y) / side).floor() as usize + 1).min(1024);
            let mut grid: Vec<Vec<usize>> = vec![Vec::new(); nx * ny];
            for (v, p) in pos[..n_v].iter().enumerate() {
                let ix = (((p.x - lo.x) / side) as usize).min(nx - 1);
                let iy = (((p.y - lo.y) / side) as usize).min(ny - 1);
                grid[iy * nx + ix].push(v);
            }
            for members in grid.into_iter().filter(|m| !m.is_empty()) {
                let (mut clo, mut chi) = (pos[members[0]], pos[members[0]]);
                for &v in &members {
                    clo = clo.inf(&pos[v]);
                    chi = chi.sup(&pos[v]);
                }
                let h2 = MAX_HYPOTHESES * MAX_HYPOTHESES;
                let mut min_var = vec![f64::INFINITY; n_g * h2];
                for &v in &members {
                    for g in 0..n_g {
                        for k in 0..h2 {
                            let x = obs_var[(v * n_g + g) * h2 + k];
                            if x.is_finite() && x < min_var[g * h2 + k] {
                                min_var[g * h2 + k] = x;
                            }
                        }
                    }
                }
                let min_var_pass = (0..n_g * h2)
                    .map(|i| {
                        let var = min_var[i];
                        if var.is_finite() {
                            outcome(&prior[i / h2][i % h2], var, problem.robot.width).passable
                        } else {
                            1.0
                        }
                    })
                    .collect();
                cells.push(Cell {
                    lo: clo,
                    hi: chi,
                    members,
                    min_var,
                    min_var_pass,
                });
            }
        }
        let gap_routes = problem
            .gaps
            .iter()
            .map(|g| {
                (
                    g.route.first().copied().unwrap_or_default(),
                    polyline_length(&g.route),
                )
            })
            .collect();
        let detour_kind = match &problem.detour {
            Detour::Route(r) => Ok((r.first().copied().unwrap_or_default(), polyline_length(r))),
            Detour::Cost(c) => Err(*c),
        };
        let n_f = problem.features.len();
        let n_cells = cells.len();
        let mut min_obs_var = vec![f64::INFINITY; n_g * h2];
        for c in &cells {
            for (m, x) in min_obs_var.iter_mut().zip(&c.min_var) {
                *m = m.min(*x);
            }
        }
        Tables {
            resolve_memo: (0..n_v * n_g * n_f)
                .map(|_| std::cell::Cell::new(0))
                .collect(),
            count_memo: (0..n_cells * n_g * 4)
                .map(|_| std::cell::Cell::new(u32::MAX))
                .collect(),
            obs,
            features: &problem.features,
            resolve_checks: std::cell::Cell::new(0),
            min_obs_var,
            cells,
            gap_routes,
            detour_kind,
            n_v,
            pos,
            gap_features,
            n_hyp,
            weights,
            through,
            detour,
            prior,
            valid,
            heading,
            obs_var,
            first,
            robot_width: problem.robot.width,
            speed,
            t_obs: problem.robot.observation_time,
        }
    }

    /// Whether an observation from viewpoint `v` looking at gap `g` resolves
    /// the ambiguity of feature `f` (SPEC §5; false for an unambiguous
    /// feature or one not seen under every hypothesis). Memoised.
    pub fn resolves_feature(&self, v: usize, g: usize, f: usize) -> bool {
        let n_f = self.features.len();
        let i = (v * self.n_g() + g) * n_f + f;
        match self.resolve_memo[i].get() {
            1 => return false,
            2 => return true,
            _ => {}
        }
        let feature = &self.features[f];
        let pose = Pose::new(
            self.pos[v].x,
            self.pos[v].y,
            self.heading[v * self.n_g() + g],
        );
        let ok = feature.is_ambiguous()
            && feature
                .hypotheses
                .iter()
                .all(|h| self.obs.visible(&pose, &h.position.mean))
            && {
                self.resolve_checks.set(self.resolve_checks.get() + 1);
                self.obs.resolves(&pose, feature)
            };
        self.resolve_memo[i].set(if ok { 2 } else { 1 });
        ok
    }

    /// The features of `mask` (bit per feature) that an observation from
    /// `v` looking at gap `g` resolves (memoised SPEC §5 checks).
    pub fn resolve_mask(&self, v: usize, g: usize, mask: u32) -> u32 {
        let mut out = 0;
        let mut m = mask;
        while m != 0 {
            let f = m.trailing_zeros() as usize;
            m &= m - 1;
            if f < self.features.len() && self.resolves_feature(v, g, f) {
                out |= 1 << f;
            }
        }
        out
    }

    /// Whether viewpoint `v` is a candidate for observing gap `g` when the
    /// features of `need` (a subset of the gap's two) must be resolved: it
    /// sees the gap and resolves every feature of `need`. Short-circuits.
    pub fn candidate(&self, v: usize, g: usize, need: u32) -> bool {
        if !self.valid[v * self.n_g() + g] {
            return false;
        }
        let mut m = need;
        while m != 0 {
            let f = m.trailing_zeros() as usize;
            m &= m - 1;
            if !self.resolves_feature(v, g, f) {
                return false;
            }
        }
        true
    }

    /// Number of members of cell `c` that are candidates for gap `g` when
    /// neither, the first, the second or both of its features must be
    /// resolved (`need = need_a | need_b << 1`). Memoised.
    pub fn cell_count(&self, c: usize, g: usize, need: u32) -> u32 {
        let i = (c * self.n_g() + g) * 4 + (need as usize & 3);
        let m = self.count_memo[i].get();
        if m != u32::MAX {
            return m;
        }
        let [fa, fb] = self.gap_features[g];
        let mut mask = 0u32;
        if need & 1 != 0 {
            mask |= 1 << fa;
        }
        if need & 2 != 0 {
            mask |= 1 << fb;
        }
        let n = self.cells[c]
            .members
            .iter()
            .filter(|&&v| self.candidate(v, g, mask))
            .count() as u32;
        self.count_memo[i].set(n);
        n
    }

    /// Prior width of the gap of per-hypothesis table index `k` under
    /// hypotheses `(ha, hb)`.
    pub fn prior_of(&self, ha: usize, hb: usize, k: usize) -> Width {
        let per_v = self.n_g() * MAX_HYPOTHESES * MAX_HYPOTHESES;
        let g = (k % per_v) / (MAX_HYPOTHESES * MAX_HYPOTHESES);
        self.prior[g][ha * MAX_HYPOTHESES + hb]
    }

    /// Lower bounds over a cell of the motion time from `p` and of the
    /// terminal costs (s): `(motion, detour, through per gap)`.
    pub fn cell_costs(&self, cell: &Cell, p: Pos) -> (f64, f64, Vec<f64>) {
        let s = self.speed;
        let m = box_distance(&cell.lo, &cell.hi, &self.pos[p]) / s;
        let det = match self.detour_kind {
            Ok((first, len)) => (box_distance(&cell.lo, &cell.hi, &first) + len) / s,
            Err(c) => c + box_distance(&cell.lo, &cell.hi, &self.pos[self.n_v]) / s,
        };
        let thr = self
            .gap_routes
            .iter()
            .map(|(first, len)| (box_distance(&cell.lo, &cell.hi, first) + len) / s)
            .collect();
        (m, det, thr)
    }

    /// Number of gaps.
    pub fn n_g(&self) -> usize {
        self.gap_features.len()
    }

    /// Motion time (s) between two positions (straight line).
    pub fn motion(&self, a: Pos, b: Pos) -> f64 {
        (self.pos[a] - self.pos[b]).norm() / self.speed
    }

    /// Whether a width is already decided (3σ rule).
    pub fn decided(&self, w: &Width) -> Option<bool> {
        decided(w, self.robot_width)
    }
}

/// Weighted mean of a mixture (m).
pub fn mixture_mean(f: &Feature) -> Vector2<f64> {
    let mut m = Vector2::zeros();
    let mut s = 0.0;
    for h in &f.hypotheses {
        m += h.position.mean * h.weight;
        s += h.weight;
    }
    if s > 0.0 {
        m / s
    } else {
        f.hypotheses
            .first()
            .map(|h| h.position.mean)
            .unwrap_or_default()
    }
}
