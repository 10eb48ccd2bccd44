//! The rigs of a multi-view set in one world frame, and the firmware's
//! mixtures of each pair in it.
//!
//! **World frame** (model.md §1): the rig of the reference pair, `x` right,
//! `y` forward (the optical axes), metres. Every rig looks along `+y`
//! (`θ = π/2`) and sits on the `x` axis: the pair `(k, k + step)` at
//! `x_k = spacing · (k − ref)`, its left optical centre at `x_k − b/2`.
//!
//! **Cropped images.** The views were cropped, so a pair's right principal
//! column is its left one plus `doffs` and true disparity is
//! `d + doffs` ([`super::set::principal_column`]). The model's rig
//! ([`glance_model::rig::Rig`]) has one principal column, so each pair is
//! described as the uncropped rig: left columns `u_l + doffs`, right columns
//! as they are, `cx` = the right view's principal column, image width
//! `W + doffs` (rounded), disparity range `[d_min + doffs, d_max + doffs]`.
//! Triangulation (model.md §3.3) is then exact (`d' = d + doffs`, the
//! column sum unchanged), and so is visibility (model.md §5.1: the right
//! column `≥ 0`, the left column `≤ W − 1`, up to the rounding of `doffs`).

use nalgebra::Vector2;

use glance_firmware::Mixture;
use glance_model::fusion::{ObservedHypothesis, ObservedMixture, ObservedSegment};
use glance_model::gauss::Gaussian2;
use glance_model::geometry::Pose;
use glance_model::rig::Rig;

use super::calib::ViewSetCalib;
use crate::scene::Scene;
use crate::truth::SegmentLine;

/// The geometry of a view set at the scale evaluated (full size or board).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Geometry {
    /// Focal length, px.
    pub f: f64,
    /// Principal column of the reference pair's left view, px.
    pub cx_ref: f64,
    /// Principal row, px.
    pub cy: f64,
    /// Disparity offset of a pair `step` views apart, px.
    pub doffs: f64,
    /// Baseline of a pair, m.
    pub baseline: f64,
    /// Distance between adjacent views, m.
    pub spacing: f64,
    /// Views between a pair's two views.
    pub step: usize,
    /// The reference pair's left view.
    pub reference: usize,
    /// Image width, px.
    pub width: usize,
    /// Image height, px.
    pub height: usize,
    /// The matcher's disparity range, stored (cropped) px.
    pub d_range: (f64, f64),
    /// Per-edge variance σ_e² the core ran with, px².
    pub sigma_e2: f64,
}

impl Geometry {
    /// The geometry of `calib` at the scale of `reference` (the reference
    /// pair's scene, full size or as [`crate::board::board_scene`] scaled
    /// it: focal length, principal point and `doffs` are read from it) with
    /// the core's range and σ_e².
    pub fn new(
        calib: &ViewSetCalib,
        reference: &Scene,
        d_range: (f64, f64),
        sigma_e2: f64,
    ) -> Result<Geometry, String> {
        let c = &reference.calib;
        let (Some(f), Some(cx), Some(cy)) = (c.f, c.cx, c.cy) else {
            return Err(format!(
                "{}: no focal length or principal point",
                reference.name
            ));
        };
        Ok(Geometry {
            f,
            cx_ref: cx,
            cy,
            doffs: c.doffs.unwrap_or(0.0),
            baseline: calib.baseline,
            spacing: calib.spacing,
            step: calib.step(),
            reference: calib.reference_pair.0,
            width: reference.left.width,
            height: reference.left.height,
            d_range,
            sigma_e2,
        })
    }

    /// Views from the reference view to view `k` (signed).
    fn steps(&self, k: usize) -> f64 {
        k as f64 - self.reference as f64
    }

    /// Principal column of view `k`, px.
    pub fn principal_column(&self, k: usize) -> f64 {
        self.cx_ref + self.doffs * self.steps(k) / self.step as f64
    }

    /// World `x` of the optical centre of view `k`, m.
    pub fn camera_x(&self, k: usize) -> f64 {
        self.spacing * self.steps(k) - self.baseline / 2.0
    }

    /// The pose of the rig of the pair whose left view is `k`.
    pub fn pose(&self, k: usize) -> Pose {
        Pose::new(
            self.spacing * self.steps(k),
            0.0,
            core::f64::consts::FRAC_PI_2,
        )
    }

    /// Height of the optical centres above the floor, m. The data has no
    /// floor; this puts it below the lowest image row at the farthest
    /// depth the matcher reaches (`(H − 1 − cy) · b / (d_min + doffs)`,
    /// plus 0.1 m), so that every segment's heights are positive and give
    /// back its rows ([`ObservedSegment::heights`], [`Rig::expected_rows`]).
    pub fn mount_height(&self) -> f64 {
        let below = (self.height as f64 - 1.0 - self.cy).max(0.0);
        below * self.baseline / (self.d_range.0 + self.doffs).max(1e-9) + 0.1
    }

    /// The model's (uncropped) rig of the pair whose left view is `k`
    /// (module docs).
    pub fn rig(&self, k: usize) -> Rig {
        Rig {
            f: self.f,
            cx: self.principal_column(k) + self.doffs,
            cy: self.cy,
            baseline: self.baseline,
            width: (self.width as f64 + self.doffs).round().max(1.0) as u32,
            height: self.height as u32,
            mount_height: self.mount_height(),
            sigma_e2: self.sigma_e2,
            d_min: self.d_range.0 + self.doffs,
            d_max: self.d_range.1 + self.doffs,
        }
    }

    /// Stored (cropped) disparity of a pair `step` views apart of a point
    /// at depth `y` (m): `f b / y − doffs`, px.
    pub fn stored_disparity(&self, y: f64) -> f64 {
        self.f * self.baseline / y - self.doffs
    }

    /// `∂d/∂y` of [`Self::stored_disparity`], px/m.
    pub fn disparity_slope(&self, y: f64) -> f64 {
        -self.f * self.baseline / (y * y)
    }

    /// Column of world point `p` in view `k`, px.
    pub fn column(&self, k: usize, p: &Vector2<f64>) -> f64 {
        self.principal_column(k) + self.f * (p.x - self.camera_x(k)) / p.y
    }

    /// The firmware's mixture of pair `k` as the model's camera-frame
    /// mixture (module docs): every hypothesis triangulated from its image
    /// measurement with the uncropped rig (`J diag(σ_l², σ_r²) Jᵀ`, the
    /// core's column variances), the segment's image geometry. Hypotheses
    /// that do not triangulate to a finite, SPD Gaussian are dropped and
    /// the rest renormalised; `None` when none remains.
    pub fn observed_mixture(&self, k: usize, m: &Mixture) -> Option<ObservedMixture> {
        let rig = self.rig(k);
        let mut hs = Vec::new();
        for h in &m.hypotheses {
            let im = &h.image;
            let ul = f64::from(im.u_left) + self.doffs;
            let ur = f64::from(im.u_right);
            let (vl, vr) = (f64::from(im.var_left), f64::from(im.var_right));
            let Some(mean) = rig.triangulate(ul, ur) else {
                continue;
            };
            let g = Gaussian2::new(mean, rig.covariance(ul, ur, vl, vr));
            let w = f64::from(h.weight);
            if w > 0.0 && w.is_finite() && mean.iter().all(|x| x.is_finite()) && g.is_spd() {
                hs.push(ObservedHypothesis {
                    weight: w,
                    position: g,
                });
            }
        }
        let total: f64 = hs.iter().map(|h| h.weight).sum();
        if hs.is_empty() || total.is_nan() || total <= 0.0 {
            return None;
        }
        for h in &mut hs {
            h.weight /= total;
        }
        let g = &m.geometry;
        let mid = 0.5 * (f64::from(g.v_top) + f64::from(g.v_bot));
        Some(ObservedMixture {
            hypotheses: hs,
            segment: Some(ObservedSegment {
                v_top: f64::from(g.v_top),
                v_bottom: f64::from(g.v_bot),
                column: f64::from(g.u) + f64::from(g.slope) * (mid - f64::from(g.v_mean)),
                slope: f64::from(g.slope),
                contrast: f64::from(g.contrast),
            }),
            p_none: f64::from(m.p_none),
        })
    }
}

/// The image rows of a feature's segment, for its ground truth: rows
/// `v_top..=v_bot`, slope `c` (px/row) and the row `v_m` at which its
/// position was triangulated (the top hypothesis's, model.md §3.1).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SegmentRows {
    /// First row.
    pub v_top: u32,
    /// Last row (inclusive).
    pub v_bot: u32,
    /// Slope `du/dv`, px/row.
    pub slope: f64,
    /// Row of the triangulated position, px.
    pub v_m: f64,
    /// Mean of the two column variances of the top hypothesis, px² (what
    /// the pair measured for this edge, `corr_var` included).
    pub column_var: f64,
    /// Gradient polarity of the left segment (`true`: rising).
    pub rising: bool,
}

impl SegmentRows {
    /// The rows of a firmware mixture (`None` without hypotheses).
    pub fn of(m: &Mixture) -> Option<SegmentRows> {
        let top = m
            .hypotheses
            .iter()
            .max_by(|a, b| a.weight.total_cmp(&b.weight))?;
        Some(SegmentRows {
            v_top: u32::from(m.geometry.v_top),
            v_bot: u32::from(m.geometry.v_bot),
            slope: f64::from(m.geometry.slope),
            v_m: f64::from(top.image.v_m),
            column_var: 0.5 * f64::from(top.image.var_left + top.image.var_right),
            rising: m.geometry.polarity == glance_firmware::edge::Polarity::Rising,
        })
    }

    /// The segment line of a point in view `k`: through column
    /// `geometry.column(k, p)` at row `v_m`, with this slope and rows.
    pub fn line_in(&self, geometry: &Geometry, k: usize, p: &Vector2<f64>) -> SegmentLine {
        SegmentLine {
            v_top: self.v_top,
            v_bot: self.v_bot,
            a: geometry.column(k, p),
            c: self.slope,
            v_mean: self.v_m,
        }
    }

    /// Rows covered.
    pub fn rows(&self) -> f64 {
        f64::from(self.v_bot.saturating_sub(self.v_top)) + 1.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn books() -> Geometry {
        Geometry {
            f: 3740.0,
            cx_ref: 694.5,
            cy: 554.5,
            doffs: 200.0,
            baseline: 0.16,
            spacing: 0.04,
            step: 4,
            reference: 1,
            width: 1390,
            height: 1110,
            d_range: (1.0, 255.0),
            sigma_e2: 3e-5,
        }
    }

    /// A point seen by views 1 and 5 with the stored disparity the data's
    /// README gives (`Z = f b / (d + doffs)`): the uncropped rig of pair 1
    /// triangulates it back, and view k sees it at `x − d (k − 1)/4`.
    #[test]
    fn uncropped_rig_triangulates_the_stored_disparity() {
        let g = books();
        let p = Vector2::new(0.1, 2.0);
        let d = g.stored_disparity(p.y);
        assert!((d - (3740.0 * 0.16 / 2.0 - 200.0)).abs() < 1e-9);
        let (u1, u5) = (g.column(1, &p), g.column(5, &p));
        assert!((u1 - u5 - d).abs() < 1e-9);
        for k in 0..7 {
            let want = u1 - d * (k as f64 - 1.0) / 4.0;
            assert!((g.column(k, &p) - want).abs() < 1e-9, "view {k}");
        }
        let rig = g.rig(1);
        let q = rig.triangulate(u1 + g.doffs, u5).unwrap();
        assert!((q - (p - Vector2::new(g.pose(1).x, 0.0))).norm() < 1e-9);
        // Pair 0 sits 40 mm to the left; in its camera frame the point is
        // 40 mm further right.
        let rig0 = g.rig(0);
        let q0 = rig0
            .triangulate(g.column(0, &p) + g.doffs, g.column(4, &p))
            .unwrap();
        assert!((g.pose(0).camera_to_world(&q0) - p).norm() < 1e-9);
        assert!((g.pose(0).x + 0.04).abs() < 1e-12);
        // Visible from pair 1: both columns inside their images.
        assert!(glance_model::visibility::is_visible(
            &rig,
            &g.pose(1),
            &p,
            &[]
        ));
        // A point whose right column falls left of the right image.
        let edge = Vector2::new(-0.45, 2.0);
        assert!(g.column(5, &edge) < 0.0);
        assert!(!glance_model::visibility::is_visible(
            &rig,
            &g.pose(1),
            &edge,
            &[]
        ));
        assert!(g.mount_height() > 0.5);
    }
}
