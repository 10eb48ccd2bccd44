//! Viewpoints that resolve a matching ambiguity (model.md §5, paper §3.4).
//!
//! A feature seen from a first viewpoint has a true position `T` and a false
//! one `F` (unknown which is which, so every hypothesis is taken as `T` in
//! turn). Seen again from a viewpoint with optical centres `L2, R2`, a false
//! match — if one occurs again — pairs `T`'s left segment with a wrong right
//! segment (it lies on the ray `L2→T`) or `T`'s right segment with a wrong
//! left one (on `R2→T`), in front of `T` or behind it: the four cases
//! [`Case`] `F'_1..F'_4`.
//!
//! For each case this module slides `F'` along its half-line **in disparity**:
//! on the ray `L2→T` the left column `u_l(T)` is fixed and the false right
//! column is `u_l − d`; on `R2→T` the right column `u_r(T)` is fixed and the
//! false left column is `u_r + d`. `d` ranges over the matcher's disparity
//! range `[d_min, d_max]` with the false column inside its image; the front
//! half-line is `d > d_T`, the one behind `d < d_T`. At every position the
//! covariance of `F'` follows from the quantization model at that viewpoint
//! ([`Rig::covariance`], edge variance `σ_e² / n` with `n` the rows `T`'s
//! segment covers there, [`Rig::expected_rows`]); the squared Mahalanobis
//! distance (eq. 4) to `F` is minimised over `d`: from seeds every
//! [`DisambiguationModel::seed_step`] px, each step jumps to the exact
//! minimum over the whole line for the covariance at the current point
//! (the covariance varies slowly along the ray, the distance can vary
//! fast: the valley near `F` is a few hundredths of a pixel wide), clamped
//! to the half-line.
//!
//! The viewpoint **resolves** the pair when the minimum over the four cases
//! exceeds the χ²(2) threshold and both hypotheses are visible
//! ([`crate::visibility`]). The **search area** is the set of viewpoints of a
//! lattice that resolve every ordered pair of a feature's hypotheses.

use nalgebra::{Matrix2, Vector2};
use serde::{Deserialize, Serialize};

use crate::gauss::{Feature, Gaussian2, CHI2_2_99};
use crate::geometry::Pose;
use crate::rig::Rig;
use crate::visibility::{is_visible, Obstacle};

/// The four half-lines on which a false match of the second observation can
/// lie (paper Fig. 7).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum Case {
    /// `F'_1`: on the ray from the left centre `L2` through `T`, in front of
    /// `T` (larger disparity).
    LeftFront,
    /// `F'_2`: on the ray `L2→T`, behind `T` (smaller disparity).
    LeftBehind,
    /// `F'_3`: on the ray from the right centre `R2` through `T`, in front.
    RightFront,
    /// `F'_4`: on the ray `R2→T`, behind `T`.
    RightBehind,
}

impl Case {
    /// The four cases in the order `F'_1..F'_4`.
    pub const ALL: [Case; 4] = [
        Case::LeftFront,
        Case::LeftBehind,
        Case::RightFront,
        Case::RightBehind,
    ];

    /// Whether the false match lies on the left camera's ray (`F'_1`,
    /// `F'_2`).
    pub fn left_ray(self) -> bool {
        matches!(self, Case::LeftFront | Case::LeftBehind)
    }

    /// The disparities `[lo, hi]` (px) a false match of this case can take
    /// for a target seen at columns `ul`, `ur`: in front of the target
    /// (`d > u_l − u_r`) or behind it, within the rig's range, and with
    /// the false column inside its image (`u_l − d ≥ 0` on the left ray,
    /// `u_r + d ≤ width − 1` on the right ray). `None` when empty.
    pub fn disparity_range(self, rig: &Rig, ul: f64, ur: f64) -> Option<(f64, f64)> {
        let dt = ul - ur;
        let d_image = if self.left_ray() {
            ul
        } else {
            rig.width as f64 - 1.0 - ur
        };
        let (lo, hi) = if matches!(self, Case::LeftFront | Case::RightFront) {
            (dt.max(rig.d_min), rig.d_max.min(d_image))
        } else {
            (rig.d_min, dt.min(rig.d_max).min(d_image))
        };
        if hi < lo || hi.is_nan() || lo.is_nan() || hi <= 0.0 {
            None
        } else {
            Some((lo, hi))
        }
    }

    /// The ray's camera-frame origin `x` (m, the left or right optical
    /// centre) and its image column (px).
    fn ray(self, rig: &Rig, ul: f64, ur: f64) -> (f64, f64) {
        if self.left_ray() {
            (-rig.baseline / 2.0, ul)
        } else {
            (rig.baseline / 2.0, ur)
        }
    }
}

/// The closest a false match of one [`Case`] can come to `F`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct CaseMinimum {
    /// Which half-line.
    pub case: Case,
    /// Minimum squared Mahalanobis distance (eq. 4) between `F'` and `F`;
    /// `+∞` when the half-line holds no position inside the disparity range
    /// and the image.
    pub distance2: f64,
    /// The false position `F'` (world frame) at the minimum, with its
    /// predicted covariance; `None` when the half-line is empty.
    pub position: Option<Gaussian2>,
}

/// The rig and the knobs of the check.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[non_exhaustive]
pub struct DisambiguationModel {
    /// The stereo rig (intrinsics, baseline, disparity range, `σ_e²`).
    pub rig: Rig,
    /// Height of the segment's bottom above the floor (m), for its row count.
    pub z_bottom: f64,
    /// Height of the segment's top above the floor (m).
    pub z_top: f64,
    /// Threshold on the squared Mahalanobis distance (χ²(2) quantile).
    pub threshold: f64,
    /// Spacing (px) of the seeds in disparity from which the minimum along
    /// each half-line is searched.
    pub seed_step: f64,
}

impl Default for DisambiguationModel {
    fn default() -> Self {
        Self::new(Rig::default())
    }
}

impl DisambiguationModel {
    /// The check for `rig`, segments from the floor to 1.5 m, the 0.99
    /// χ²(2) threshold and seeds every 4 px of disparity.
    pub fn new(rig: Rig) -> Self {
        Self {
            rig,
            z_bottom: 0.0,
            z_top: 1.5,
            threshold: CHI2_2_99,
            seed_step: 4.0,
        }
    }

    /// The check for a segment spanning `heights = (z_bottom, z_top)` metres
    /// above the floor, e.g. [`crate::fusion::MapFeature::heights_or_default`].
    pub fn with_heights(rig: Rig, heights: (f64, f64)) -> Self {
        Self {
            z_bottom: heights.0,
            z_top: heights.1,
            ..Self::new(rig)
        }
    }

    /// The minimum distance of each case `F'_1..F'_4` for true position `t`
    /// (world, m) and false hypothesis `f` (world Gaussian) seen from
    /// `viewpoint`. `None` when `t` is behind the rig or covers no image rows.
    pub fn case_minima(
        &self,
        viewpoint: &Pose,
        t: &Vector2<f64>,
        f: &Gaussian2,
    ) -> Option<[CaseMinimum; 4]> {
        let rig = &self.rig;
        let tc = viewpoint.world_to_camera(t);
        let (ul, ur) = rig.project(&tc)?;
        let rows = rig.expected_rows(tc.y, self.z_bottom, self.z_top);
        if rows < 1.0 {
            return None;
        }
        let var = rig.sigma_e2 / rows;
        let dist = |left_ray: bool, d: f64| match self
            .false_match_cols(viewpoint, ul, ur, var, left_ray, d)
        {
            Some(g) => g.mahalanobis2(f),
            None => f64::INFINITY,
        };
        let mut out = [CaseMinimum {
            case: Case::LeftFront,
            distance2: f64::INFINITY,
            position: None,
        }; 4];
        for (k, case) in Case::ALL.into_iter().enumerate() {
            let left_ray = case.left_ray();
            out[k].case = case;
            let Some((lo, hi)) = case.disparity_range(rig, ul, ur) else {
                continue;
            };
            // The half-line in the world: optical centre `a` plus camera
            // depth `Z` times `u`; disparity `d = f b / Z`.
            let (cx, col) = case.ray(rig, ul, ur);
            let a = viewpoint.camera_to_world(&Vector2::new(cx, 0.0));
            let u = viewpoint.rotation() * Vector2::new((col - rig.cx) / rig.f, 1.0);
            // From a seed, jump to the exact minimum over the whole line for
            // the covariance at the current point, and repeat: the
            // covariance varies slowly along the ray, the distance does not.
            let line_min = |d0: f64| {
                let mut d = d0;
                for _ in 0..3 {
                    let Some(g) = self.false_match_cols(viewpoint, ul, ur, var, left_ray, d) else {
                        break;
                    };
                    let Some(ci) = (g.cov + f.cov).try_inverse() else {
                        break;
                    };
                    let den = (u.transpose() * ci * u)[(0, 0)];
                    if den.is_nan() || den <= 0.0 {
                        break;
                    }
                    let z = (u.transpose() * ci * (f.mean - a))[(0, 0)] / den;
                    d = if z > 0.0 {
                        (rig.f * rig.baseline / z).clamp(lo, hi)
                    } else {
                        hi
                    };
                }
                d
            };
            let n = (((hi - lo) / self.seed_step.max(1e-3)).ceil() as usize).clamp(1, 10_000);
            let mut best = (f64::INFINITY, lo);
            for i in 0..=n {
                let seed = lo + (hi - lo) * i as f64 / n as f64;
                for d in [seed, line_min(seed)] {
                    let v = dist(left_ray, d);
                    if v < best.0 {
                        best = (v, d);
                    }
                }
            }
            let d = best.1;
            out[k].distance2 = dist(left_ray, d);
            out[k].position = self.false_match_cols(viewpoint, ul, ur, var, left_ray, d);
        }
        Some(out)
    }

    /// The predicted observation of a real segment at world point `t` from
    /// `viewpoint` (world-frame Gaussian, quantization model). `None` when it
    /// is behind the rig or covers no rows.
    pub fn true_match(&self, viewpoint: &Pose, t: &Vector2<f64>) -> Option<Gaussian2> {
        self.rig
            .predict_world(viewpoint, t, self.z_bottom, self.z_top)
    }

    /// A false match of the segment at world point `t` seen from
    /// `viewpoint`, at disparity `disparity` (px): on the ray from the left
    /// centre through `t` when `left_ray` (the left column of `t` paired with
    /// a wrong right column `u_l − d`), else on the ray from the right
    /// centre (right column of `t`, wrong left column `u_r + d`). World-frame
    /// Gaussian with the quantization-model covariance for `t`'s row count.
    /// `None` when `t` cannot be seen or `disparity ≤ 0`.
    pub fn false_match(
        &self,
        viewpoint: &Pose,
        t: &Vector2<f64>,
        left_ray: bool,
        disparity: f64,
    ) -> Option<Gaussian2> {
        let tc = viewpoint.world_to_camera(t);
        let (ul, ur) = self.rig.project(&tc)?;
        let rows = self.rig.expected_rows(tc.y, self.z_bottom, self.z_top);
        if rows < 1.0 {
            return None;
        }
        self.false_match_cols(
            viewpoint,
            ul,
            ur,
            self.rig.sigma_e2 / rows,
            left_ray,
            disparity,
        )
    }

    fn false_match_cols(
        &self,
        viewpoint: &Pose,
        ul: f64,
        ur: f64,
        var: f64,
        left_ray: bool,
        d: f64,
    ) -> Option<Gaussian2> {
        let (a, b) = if left_ray { (ul, ul - d) } else { (ur + d, ur) };
        let p = self.rig.triangulate(a, b)?;
        let cov = viewpoint.covariance_to_world(&self.rig.covariance(a, b, var, var));
        Some(Gaussian2::new(viewpoint.camera_to_world(&p), cov))
    }

    /// The smallest of [`Self::case_minima`] (squared Mahalanobis), `+∞`
    /// when no false match can occur, `None` as there.
    pub fn min_distance2(&self, viewpoint: &Pose, t: &Vector2<f64>, f: &Gaussian2) -> Option<f64> {
        self.case_minima(viewpoint, t, f)
            .map(|c| c.iter().map(|m| m.distance2).fold(f64::INFINITY, f64::min))
    }

    /// Whether `viewpoint` resolves the ambiguity between true position `t`
    /// and false hypothesis `f` (one ordering): `t` and `f`'s mean visible
    /// and every case's minimum above the threshold.
    ///
    /// The same boolean as `min_distance2(..) > threshold` (the reference,
    /// kept in the tests), computed by the viewpoint's precomputed view
    /// (`View::exceeds_threshold`): no result is built and the search stops at the first position within
    /// the threshold.
    pub fn resolves_pair(
        &self,
        viewpoint: &Pose,
        t: &Vector2<f64>,
        f: &Gaussian2,
        obstacles: &[Obstacle],
    ) -> bool {
        is_visible(&self.rig, viewpoint, t, obstacles)
            && is_visible(&self.rig, viewpoint, &f.mean, obstacles)
            && View::new(self, viewpoint).exceeds_threshold(t, f)
    }

    /// Whether `viewpoint` resolves the ambiguity of `feature`: every
    /// hypothesis, taken as the true one in turn, against every other as
    /// the false one. An unambiguous feature is trivially resolved if seen.
    ///
    /// Each hypothesis' visibility is tested once, the viewpoint's rotation
    /// computed once (the private `View`); the boolean is that of
    /// [`Self::resolves_pair`] over every ordered pair.
    pub fn resolves(&self, viewpoint: &Pose, feature: &Feature, obstacles: &[Obstacle]) -> bool {
        let hs = &feature.hypotheses;
        if hs.is_empty() {
            return false;
        }
        if hs.len() == 1 {
            return is_visible(&self.rig, viewpoint, &hs[0].position.mean, obstacles);
        }
        if !hs
            .iter()
            .all(|h| is_visible(&self.rig, viewpoint, &h.position.mean, obstacles))
        {
            return false;
        }
        let view = View::new(self, viewpoint);
        hs.iter().enumerate().all(|(i, t)| {
            hs.iter()
                .enumerate()
                .all(|(j, f)| i == j || view.exceeds_threshold(&t.position.mean, &f.position))
        })
    }

    /// The search area: for every viewpoint, whether it resolves `feature`.
    pub fn search_area(
        &self,
        viewpoints: &[Pose],
        feature: &Feature,
        obstacles: &[Obstacle],
    ) -> Vec<bool> {
        viewpoints
            .iter()
            .map(|v| self.resolves(v, feature, obstacles))
            .collect()
    }
}

/// One viewpoint of the model.md §5 check with its rotation computed once: the
/// fast form of [`DisambiguationModel::case_minima`] that only answers
/// whether every case's minimum exceeds the threshold.
///
/// It evaluates the same positions with the same floating-point
/// operations as `case_minima` (seeds, then up to three jumps to the line
/// minimum), so each distance is bit-identical; it only skips work that
/// cannot change the boolean: a jump that reached a fixed point (the next
/// ones would repeat it), a position evaluated just before, the rest of
/// the search once one position lies within the threshold, and a whole
/// case when a rigorous lower bound on eq. 4 over its half-line exceeds the
/// threshold (`case_hint`). The order of evaluation does not matter to the
/// boolean. Compared with the reference on random inputs in the tests.
struct View<'a> {
    model: &'a DisambiguationModel,
    /// Rotation camera → world of the viewpoint ([`Pose::rotation`]).
    r: Matrix2<f64>,
    /// Its transpose (world → camera).
    rt: Matrix2<f64>,
    /// The viewpoint's position (world, m).
    position: Vector2<f64>,
}

impl<'a> View<'a> {
    fn new(model: &'a DisambiguationModel, viewpoint: &Pose) -> Self {
        let r = viewpoint.rotation();
        Self {
            model,
            r,
            rt: r.transpose(),
            position: viewpoint.position(),
        }
    }

    /// `Pose::camera_to_world` with the cached rotation.
    fn to_world(&self, p: &Vector2<f64>) -> Vector2<f64> {
        self.r * p + self.position
    }

    /// `DisambiguationModel::false_match_cols` with the cached rotation.
    fn false_match(&self, ul: f64, ur: f64, var: f64, left_ray: bool, d: f64) -> Option<Gaussian2> {
        let rig = &self.model.rig;
        let (a, b) = if left_ray { (ul, ul - d) } else { (ur + d, ur) };
        let p = rig.triangulate(a, b)?;
        let cov = self.r * rig.covariance(a, b, var, var) * self.r.transpose();
        Some(Gaussian2::new(self.to_world(&p), cov))
    }

    /// `None` when no position of a case's half-line, disparities `[lo, hi]`
    /// (px), can come within the threshold of `f`, else the disparity
    /// where the bound is lowest in the first piece not proven far (where
    /// the search starts): a rigorous lower bound
    /// on eq. 4 over every seed interval `[d_a, d_b]` exceeds it with a
    /// relative margin of 1e-6 (far above the rounding of the distances).
    ///
    /// On the half-line the false match is `a + Z u` with `Z = f b / d`
    /// (world, m); its covariance `Σ_g` has `λ_max ≤ tr Σ_g = σ² ‖J‖²_F =
    /// σ² (b² (d² + s²) / 2 + 2 f² b²) / d⁴` (model.md §3's Jacobian, `s` linear
    /// in `d`), so over the interval `λ_max(Σ_g + Σ_f) ≤ σ² (b² (d_b² +
    /// max s²) / 2 + 2 f² b²) / d_a⁴ + tr Σ_f` and eq. 4 is at least the
    /// squared distance from `F` to the interval's segment over that.
    #[allow(clippy::too_many_arguments)]
    fn case_hint(
        &self,
        left_ray: bool,
        ul: f64,
        ur: f64,
        var: f64,
        lo: f64,
        hi: f64,
        a: &Vector2<f64>,
        u: &Vector2<f64>,
        f: &Gaussian2,
    ) -> Option<f64> {
        let model = self.model;
        let rig = &model.rig;
        let usable = f.cov[(0, 0)] > 0.0 && f.cov.determinant() > 0.0 && lo > 0.0;
        if !usable {
            return Some(lo);
        }
        let limit = model.threshold * (1.0 + 1e-6) + 1e-12;
        let (b, fl) = (rig.baseline, rig.f);
        // s = a_col + b_col − 2 cx along the half-line.
        let s_at = |d: f64| {
            if left_ray {
                2.0 * ul - d - 2.0 * rig.cx
            } else {
                2.0 * ur + d - 2.0 * rig.cx
            }
        };
        let w = a - f.mean;
        let (f00, f01, f11) = (f.cov[(0, 0)], f.cov[(0, 1)], f.cov[(1, 1)]);
        // The bound over the piece `[d_a, d_b]` of the disparity range.
        let piece_bound = |d_a: f64, d_b: f64| {
            // Pad the piece a little so it covers every rounded seed and
            // jump end inside it.
            let (pa, pb) = (d_a * (1.0 - 1e-9), d_b * (1.0 + 1e-9));
            // Camera frame: Σ_g = σ² b² / d⁴ · C(d), C = [(d² + s²)/2, f s;
            // f s, 2 f²] (model.md §3's Jacobian). Over the piece, with `s`
            // between `s_1` and `s_2` (linear in `d`), mid-point `s_m` and
            // half-range `h`: C(d) ⪯ C̄ = [(d_b² + max s²)/2 + f h, f s_m;
            // f s_m, 2 f² + f h] (the difference has diagonal ≤ −f h and
            // off-diagonal ≤ f h in size), and 1/d⁴ ≤ 1/d_a⁴.
            let (s1, s2) = (s_at(pa), s_at(pb));
            let (s_m, h) = ((s1 + s2) / 2.0, (s2 - s1).abs() / 2.0);
            let smax2 = (s1 * s1).max(s2 * s2);
            let k = var * b * b / pa.powi(4);
            let c = Matrix2::new(
                k * ((pb * pb + smax2) / 2.0 + fl * h),
                k * fl * s_m,
                k * fl * s_m,
                k * (2.0 * fl * fl + fl * h),
            );
            let g = self.r * c * self.r.transpose();
            // eq. 4 with Σ_g replaced by the world-frame `R C̄ Rᵀ σ² b² /
            // d_a⁴` (⪰ Σ_g): with `M = Σ_f + that` and its adjugate `A`,
            // `(w + z u)ᵀ A (w + z u) / det M` is a quadratic in the depth
            // `z` along the half-line, minimised over the piece.
            let (m00, m01, m11) = (
                f00 + g[(0, 0)],
                f01 + 0.5 * (g[(0, 1)] + g[(1, 0)]),
                f11 + g[(1, 1)],
            );
            let det = m00 * m11 - m01 * m01;
            if det.is_nan() || det <= 0.0 {
                return (f64::NAN, fl * b / pa);
            }
            let q = |x: &Vector2<f64>, y: &Vector2<f64>| {
                m11 * x.x * y.x - m01 * (x.x * y.y + x.y * y.x) + m00 * x.y * y.y
            };
            let (quu, quw) = (q(u, u), q(u, &w));
            let (z_near, z_far) = (fl * b / pb, fl * b / pa);
            let z = if quu > 0.0 { -quw / quu } else { z_near };
            let z = z.clamp(z_near, z_far);
            let delta = w + u * z;
            (q(&delta, &delta) / det, fl * b / z)
        };
        // Bisect the range in log-disparity until every piece is proven
        // far, failing once a piece no wider than a ratio of `MIN_PIECE`
        // is not: over such a piece the bound loses at most a factor
        // `MIN_PIECE⁴` in the `1/d⁴`.
        const MIN_PIECE: f64 = 1.05;
        let mut stack = [(0.0, 0.0); 32];
        stack[0] = (lo, hi);
        let mut top = 1;
        while top > 0 {
            top -= 1;
            let (d_a, d_b) = stack[top];
            let (bound, d_near) = piece_bound(d_a, d_b);
            if bound > limit {
                continue;
            }
            if bound.is_nan() || d_b <= d_a * MIN_PIECE || top + 2 > stack.len() {
                return Some(d_near);
            }
            let mid = (d_a * d_b).sqrt();
            stack[top] = (mid, d_b);
            stack[top + 1] = (d_a, mid);
            top += 2;
        }
        None
    }

    /// Whether the minimum over the four cases for true position `t` and
    /// false hypothesis `f` exceeds the model's threshold: exactly
    /// `min_distance2(..).is_some_and(|d| d > threshold)`.
    fn exceeds_threshold(&self, t: &Vector2<f64>, f: &Gaussian2) -> bool {
        let model = self.model;
        let threshold = model.threshold;
        let rig = &model.rig;
        let tc = self.rt * (t - self.position);
        let Some((ul, ur)) = rig.project(&tc) else {
            return false;
        };
        let rows = rig.expected_rows(tc.y, model.z_bottom, model.z_top);
        if rows < 1.0 {
            return false;
        }
        if !threshold.is_finite() {
            // Outside the early-out's argument (every finite minimum
            // fails a NaN or +∞ threshold, an empty case passes −∞).
            return threshold == f64::NEG_INFINITY;
        }
        let var = rig.sigma_e2 / rows;
        // Distance (eq. 4) of a false match to `f` and, for the jumps, the
        // inverse it used; `+∞` with no inverse when there is no match.
        let eval = |left_ray: bool, d: f64| -> (f64, Option<Matrix2<f64>>) {
            match self.false_match(ul, ur, var, left_ray, d) {
                Some(g) => {
                    let delta = g.mean - f.mean;
                    match (g.cov + f.cov).try_inverse() {
                        Some(inv) => ((delta.transpose() * inv * delta)[(0, 0)], Some(inv)),
                        None => (f64::INFINITY, None),
                    }
                }
                None => (f64::INFINITY, None),
            }
        };
        for case in Case::ALL {
            let left_ray = case.left_ray();
            let Some((lo, hi)) = case.disparity_range(rig, ul, ur) else {
                continue;
            };
            let (cx, col) = case.ray(rig, ul, ur);
            let a = self.to_world(&Vector2::new(cx, 0.0));
            let u = self.r * Vector2::new((col - rig.cx) / rig.f, 1.0);
            // Cases the cheap bound rules out need no search; the others
            // start from the seed nearest the bound's lowest point.
            let Some(hint) = self.case_hint(left_ray, ul, ur, var, lo, hi, &a, &u, f) else {
                continue;
            };
            let fa = f.mean - a;
            // One jump from `d` given the match `g` there and the inverse
            // `ci` of its summed covariance (as in `case_minima`).
            let jump = |ci: &Matrix2<f64>| -> Option<f64> {
                let den = (u.transpose() * ci * u)[(0, 0)];
                if den.is_nan() || den <= 0.0 {
                    return None;
                }
                let z = (u.transpose() * ci * fa)[(0, 0)] / den;
                Some(if z > 0.0 {
                    (rig.f * rig.baseline / z).clamp(lo, hi)
                } else {
                    hi
                })
            };
            let n = (((hi - lo) / model.seed_step.max(1e-3)).ceil() as usize).clamp(1, 10_000);
            // The end of the previous seed's jumps (already evaluated).
            let mut last_end = f64::NAN;
            // The order of the seeds does not change the boolean.
            let i0 = (((hint - lo) / (hi - lo) * n as f64).round().max(0.0) as usize).min(n);
            for i in (i0..=n).chain((0..i0).rev()) {
                let seed = lo + (hi - lo) * i as f64 / n as f64;
                let (v, mut ci) = eval(left_ray, seed);
                if v <= threshold {
                    return false;
                }
                // Up to three jumps (only their end is evaluated, as in
                // `case_minima`); a jump that lands where it started is a
                // fixed point: the remaining ones would repeat it.
                let mut d = seed;
                // The distance at `d`, when already computed.
                let mut v_d = Some(v);
                for k in 0..3 {
                    let Some(inv) = ci else { break };
                    let Some(next) = jump(&inv) else { break };
                    if next == d {
                        break;
                    }
                    d = next;
                    v_d = None;
                    if k < 2 {
                        let (vn, cn) = eval(left_ray, d);
                        v_d = Some(vn);
                        ci = cn;
                    }
                }
                if d != seed && d != last_end {
                    let vd = match v_d {
                        Some(vd) => vd,
                        None => eval(left_ray, d).0,
                    };
                    if vd <= threshold {
                        return false;
                    }
                }
                last_end = d;
            }
        }
        // No evaluated position lies within the threshold: every case's
        // minimum (or `+∞` for an empty one) exceeds it.
        true
    }
}

/// A rectangular lattice of candidate viewpoint positions (world frame, m).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Lattice {
    /// Smallest `x`.
    pub x0: f64,
    /// Largest `x`.
    pub x1: f64,
    /// Smallest `y`.
    pub y0: f64,
    /// Largest `y`.
    pub y1: f64,
    /// Spacing, metres (> 0).
    pub step: f64,
}

impl Lattice {
    /// Number of columns and rows.
    pub fn dims(&self) -> (usize, usize) {
        let n = |a: f64, b: f64| (((b - a) / self.step).floor().max(0.0) as usize) + 1;
        (n(self.x0, self.x1), n(self.y0, self.y1))
    }

    /// The lattice positions, row by row (`y` outer, `x` inner).
    pub fn positions(&self) -> Vec<Vector2<f64>> {
        let (nx, ny) = self.dims();
        (0..ny)
            .flat_map(|j| {
                (0..nx).map(move |i| {
                    Vector2::new(
                        self.x0 + i as f64 * self.step,
                        self.y0 + j as f64 * self.step,
                    )
                })
            })
            .collect()
    }

    /// The lattice positions as poses looking at `target`.
    pub fn poses_looking_at(&self, target: &Vector2<f64>) -> Vec<Pose> {
        self.positions()
            .into_iter()
            .map(|p| Pose::looking_at(p, *target))
            .collect()
    }
}

/// The weighted mean of a feature's hypotheses (world frame, m): where a
/// viewpoint aims to look at it.
pub fn aim_point(feature: &Feature) -> Vector2<f64> {
    let s: f64 = feature.hypotheses.iter().map(|h| h.weight).sum();
    if s > 0.0 {
        feature
            .hypotheses
            .iter()
            .map(|h| h.position.mean * (h.weight / s))
            .sum()
    } else {
        Vector2::zeros()
    }
}

#[cfg(test)]
mod tests;
