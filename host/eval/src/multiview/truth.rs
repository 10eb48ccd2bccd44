//! Ground truth of a world-frame hypothesis, from the views that have it.
//!
//! **Rule.** A hypothesis says "the segment stands at floor point `p`".
//! For every view `r` with ground truth, the segment's rows
//! ([`SegmentRows`], the same in every view: the rigs move along `x` only)
//! are projected into view `r` through `p` (column
//! [`Geometry::column`] at the triangulation row, the segment's slope), and
//! the single-pair rule of [`crate::truth`] gives the disparity of the
//! surface along that ray: per row the largest known value within
//! ±[`GT_WINDOW`] px (the nearer surface), the median over rows, known when
//! at least half the rows have a value. `p`'s own disparity in the same
//! units is `f b / y − doffs` ([`Geometry::stored_disparity`]). Then
//!
//! * **true** when, in some view with a known surface, `p` lies within
//!   [`TOLERANCE`] px of disparity of it (a point occluded from one of the
//!   views is true by the other);
//! * **false** when at least one view knows the surface along its ray and
//!   `p` lies on none of them;
//! * **unknown** when neither view knows a surface along its ray (outside
//!   both images, or ground truth unknown there): the hypothesis is left
//!   out of every rate.
//!
//! The tolerance is the single-pair evaluation's (1 px of the reference
//! pair's disparity, at board scale 1 board pixel).

use nalgebra::Vector2;

use super::geometry::{Geometry, SegmentRows};
use crate::metrics::TOLERANCE;
use crate::scene::DisparityMap;
use crate::truth::{segment_truth, GT_WINDOW};

/// What the ground truth says of a hypothesis.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Verdict {
    /// On a known surface within the tolerance.
    True,
    /// Off every known surface along its rays.
    False,
    /// No view knows a surface along its ray.
    Unknown,
}

/// The ground truth of the set at the evaluated scale.
pub struct Truth<'a> {
    /// The rigs.
    pub geometry: &'a Geometry,
    /// `(view, ground truth)` of the views that have it.
    pub views: Vec<(usize, &'a DisparityMap)>,
}

/// A hypothesis judged: the verdict, and for a true one
/// `(stored disparity − ground truth, view)` of the view that confirmed it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Judged {
    /// The verdict.
    pub verdict: Verdict,
    /// Residual in disparity, px, and the view, for a true hypothesis.
    pub residual: Option<(f64, usize)>,
    /// The residual of smallest magnitude over the views that know a
    /// surface along their ray, px (true or not; `None` when unknown).
    pub nearest: Option<f64>,
}

impl Truth<'_> {
    /// Judge the hypothesis "the segment with `rows` stands at `p`"
    /// (module docs).
    pub fn judge(&self, rows: &SegmentRows, p: &Vector2<f64>) -> Judged {
        let g = self.geometry;
        if !(p.y > 0.0 && p.iter().all(|x| x.is_finite())) {
            return Judged {
                verdict: Verdict::Unknown,
                residual: None,
                nearest: None,
            };
        }
        let d = g.stored_disparity(p.y);
        let mut nearest: Option<f64> = None;
        let mut best: Option<(f64, usize)> = None;
        for &(view, gt) in &self.views {
            let Some(t) = segment_truth(gt, &rows.line_in(g, view, p), GT_WINDOW) else {
                continue;
            };
            let r = d - t.d;
            if nearest.is_none_or(|n| r.abs() < n.abs()) {
                nearest = Some(r);
            }
            if r.abs() <= TOLERANCE && best.is_none_or(|(b, _)| r.abs() < b.abs()) {
                best = Some((r, view));
            }
        }
        let verdict = match (best, nearest) {
            (Some(_), _) => Verdict::True,
            (None, Some(_)) => Verdict::False,
            (None, None) => Verdict::Unknown,
        };
        Judged {
            verdict,
            residual: best,
            nearest,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Views 1 and 5 of a 200 × 20 set, f = 1000 px, b = 0.16 m, doffs 10:
    /// view 1 sees a wall at 2 m (stored disparity 80 − 10 = 70 px), view 5
    /// something nearer (90 px) in front of it.
    #[test]
    fn true_on_a_surface_false_off_it_unknown_outside() {
        let g = Geometry {
            f: 1000.0,
            cx_ref: 29.5,
            cy: 9.5,
            doffs: 10.0,
            baseline: 0.16,
            spacing: 0.04,
            step: 4,
            reference: 1,
            width: 200,
            height: 20,
            d_range: (1.0, 150.0),
            sigma_e2: 3e-5,
        };
        let wall = |d: f32| DisparityMap {
            width: 200,
            height: 20,
            data: vec![d; 200 * 20],
        };
        let v1 = wall(70.0);
        // View 5 sees something nearer everywhere (an occluder).
        let v5 = wall(90.0);
        let truth = Truth {
            geometry: &g,
            views: vec![(1, &v1), (5, &v5)],
        };
        let rows = SegmentRows {
            v_top: 2,
            v_bot: 17,
            slope: 0.0,
            v_m: 9.5,
            column_var: 0.04,
            rising: true,
        };
        // On the wall seen from view 1 (occluded from view 5): true by view 1.
        let on = Vector2::new(0.1, 2.0);
        let j = truth.judge(&rows, &on);
        assert_eq!(j.verdict, Verdict::True);
        let (r, view) = j.residual.unwrap();
        assert!(r.abs() < 1e-9 && view == 1, "{j:?}");
        // 1.5 px of disparity in front of it: false.
        let y = g.f * g.baseline / (80.0 + 1.5);
        let j = truth.judge(&rows, &Vector2::new(0.1, y));
        assert_eq!(j.verdict, Verdict::False);
        assert!((j.nearest.unwrap() - 1.5).abs() < 1e-9, "{j:?}");
        // 0.8 px off: still true.
        let y = g.f * g.baseline / (80.0 - 0.8);
        assert_eq!(
            truth.judge(&rows, &Vector2::new(0.1, y)).verdict,
            Verdict::True
        );
        // Far outside both images: unknown.
        assert_eq!(
            truth.judge(&rows, &Vector2::new(5.0, 2.0)).verdict,
            Verdict::Unknown
        );
        assert_eq!(
            truth.judge(&rows, &Vector2::new(0.0, -1.0)).verdict,
            Verdict::Unknown
        );
    }
}
