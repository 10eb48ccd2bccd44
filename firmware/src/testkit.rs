//! Deterministic test helpers (feature `testkit`, always on in this crate's
//! tests): a tiny PRNG and a renderer of synthetic rectified stereo rows of
//! vertical bars standing on the floor, with exact ground truth.
//!
//! Rendering model: ideal pinhole cameras of a [`Rig`], pixel `k` integrates
//! the scene horizontally over `[k − 0.5, k + 0.5]` (area sampling), rows
//! are point-sampled at their centre. Bars are fronto-parallel plates with
//! vertical left and right edges, so every bar edge is an exact vertical
//! 3-D line at a known floor position `(X, Z)` in the camera frame. Noise is
//! an approximately Gaussian (Irwin–Hall, 4 bytes) per-pixel term added
//! before rounding to 8 bits. Everything is `no_std` so boards and the host
//! simulator may reuse it.

use rand_xoshiro::rand_core::{Rng as _, SeedableRng as _};

use crate::config::Rig;
use crate::edge::Polarity;
use crate::segment::Segment;

/// The project's seeded PRNG: splitmix64 (Steele, Lea and Flood 2014;
/// Vigna's `splitmix64.c`), from the `rand_xoshiro` crate, with the
/// derived draws the tests, the benchmarks and the simulator use. The
/// stream of [`next_u64`](Self::next_u64) from a seed is the reference
/// splitmix64 stream (state `seed`, `+ 0x9E37_79B9_7F4A_7C15` per draw;
/// test `tests::stream_is_the_reference_splitmix64`), so outputs derived
/// from it do not depend on where the generator is written.
#[derive(Clone, Debug)]
pub struct SplitMix64(rand_xoshiro::SplitMix64);

impl SplitMix64 {
    /// A generator from a seed (the splitmix64 state).
    pub fn new(seed: u64) -> Self {
        Self(rand_xoshiro::SplitMix64::seed_from_u64(seed))
    }

    /// Next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.0.next_u64()
    }

    /// Uniform in `[0, 1)`, 53 bits (`(next_u64 >> 11) · 2⁻⁵³`).
    pub fn next_f64(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// Uniform in `[0, 1)`.
    pub fn uniform(&mut self) -> f32 {
        (self.next_u64() >> 40) as f32 / (1u64 << 24) as f32
    }

    /// Uniform in `[lo, hi)`.
    pub fn range(&mut self, lo: f32, hi: f32) -> f32 {
        lo + (hi - lo) * self.uniform()
    }

    /// Approximately standard normal (sum of four uniform bytes, scaled to
    /// unit variance; support ±3.5).
    pub fn gauss(&mut self) -> f32 {
        let x = self.next_u64();
        let s = (x & 0xff) + ((x >> 8) & 0xff) + ((x >> 16) & 0xff) + ((x >> 24) & 0xff);
        // Mean 510, variance 4 (256² − 1)/12.
        (s as f32 - 510.0) * (1.0 / 147.801_9)
    }
}

fn to_u8(x: f32) -> u8 {
    let r = libm::roundf(x);
    if r <= 0.0 {
        0
    } else if r >= 255.0 {
        255
    } else {
        r as u8
    }
}

/// Length of `[a, b] ∩ [lo, hi]`.
fn overlap(a: f32, b: f32, lo: f32, hi: f32) -> f32 {
    (b.min(hi) - a.max(lo)).max(0.0)
}

/// A straight vertical segment of polarity `polarity` over rows
/// `v_top..=v_bot` at column `u` (px), as the chain fit gives it for one
/// edge point per row: slope 0, `S_vv = n (n² − 1) / 12`, residual 0.1 px,
/// contrast 40 between sides 60 and 120 (grey levels), edge variance
/// 0.01 px². The matchers' tests build their segments from it.
pub fn vertical_segment(v_top: u16, v_bot: u16, u: f32, polarity: Polarity) -> Segment {
    let n = v_bot - v_top + 1;
    let nf = f32::from(n);
    Segment {
        v_top,
        v_bot,
        n,
        polarity,
        u_mean: u,
        v_mean: 0.5 * (f32::from(v_top) + f32::from(v_bot)),
        slope: 0.0,
        s_vv: nf * (nf * nf - 1.0) / 12.0,
        rms: 0.1,
        contrast: 40.0,
        sides: [60.0, 120.0],
        var_edge: 0.01,
    }
}

/// A row with a step edge at column `u_edge` (px): intensity `left` before,
/// `right` after, area-sampled, plus `noise` (grey levels, std) and 8-bit
/// rounding.
pub fn step_row(
    row: &mut [u8],
    u_edge: f32,
    left: f32,
    right: f32,
    noise: f32,
    rng: &mut SplitMix64,
) {
    for (k, p) in row.iter_mut().enumerate() {
        let lo = k as f32 - 0.5;
        let cov_right = overlap(u_edge, f32::INFINITY, lo, lo + 1.0);
        let x = left + (right - left) * cov_right;
        let n = if noise > 0.0 {
            noise * rng.gauss()
        } else {
            0.0
        };
        *p = to_u8(x + n);
    }
}

/// A fronto-parallel bar (plate) standing on the floor.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Bar {
    /// Lateral position of the bar's centre, camera frame, metres.
    pub x: f32,
    /// Depth of the plate, camera frame, metres (> 0).
    pub z: f32,
    /// Half the bar's width, metres.
    pub half_width: f32,
    /// Height of the top above the floor, metres.
    pub height: f32,
    /// Grey level of the bar (0..=255).
    pub intensity: f32,
}

/// Which camera of the rig.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Camera {
    /// Left camera, optical centre at `X = −b/2`.
    Left,
    /// Right camera, optical centre at `X = +b/2`.
    Right,
}

/// One vertical edge of a bar: its true floor position and appearance.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrueEdge {
    /// Camera-frame floor position `(X, Z)`, metres.
    pub pos: [f32; 2],
    /// Gradient polarity of the edge in both images.
    pub polarity: Polarity,
    /// Column in the left / right image, px.
    pub u: [f32; 2],
    /// First and last image row (inclusive) the edge covers.
    pub rows: (i32, i32),
}

/// A scene of up to `N` bars before a uniform background.
#[derive(Clone, Debug)]
pub struct Scene<const N: usize> {
    /// Bars, far to near (painter's order).
    pub bars: heapless::Vec<Bar, N>,
    /// Background grey level.
    pub background: f32,
    /// Pixel noise, grey levels (std).
    pub noise: f32,
    /// Height of the optical centres above the floor, metres.
    pub mount_height: f32,
}

impl<const N: usize> Scene<N> {
    /// Image column of camera-frame point `(x, z)` in `camera`, px.
    pub fn project(rig: &Rig, camera: Camera, x: f32, z: f32) -> f32 {
        let off = match camera {
            Camera::Left => rig.baseline / 2.0,
            Camera::Right => -rig.baseline / 2.0,
        };
        rig.cx + rig.f * (x + off) / z
    }

    /// Rows `[top, bottom]` (pixel centres, inclusive) a bar covers.
    pub fn bar_rows(&self, rig: &Rig, bar: &Bar) -> (i32, i32) {
        let top = rig.cy - rig.f * (bar.height - self.mount_height) / bar.z;
        let bot = rig.cy + rig.f * self.mount_height / bar.z;
        (libm::ceilf(top) as i32, libm::floorf(bot) as i32)
    }

    /// The bar's columns `[left, right]` in `camera`, px.
    pub fn bar_columns(rig: &Rig, camera: Camera, bar: &Bar) -> (f32, f32) {
        (
            Self::project(rig, camera, bar.x - bar.half_width, bar.z),
            Self::project(rig, camera, bar.x + bar.half_width, bar.z),
        )
    }

    /// Both edges of bar `i` (left edge first), with the polarity they have
    /// against the background.
    pub fn edges(&self, rig: &Rig, i: usize) -> Option<[TrueEdge; 2]> {
        let bar = self.bars.get(i)?;
        let rows = self.bar_rows(rig, bar);
        let (ll, lr) = Self::bar_columns(rig, Camera::Left, bar);
        let (rl, rr) = Self::bar_columns(rig, Camera::Right, bar);
        let brighter = bar.intensity > self.background;
        let (p_left, p_right) = if brighter {
            (Polarity::Rising, Polarity::Falling)
        } else {
            (Polarity::Falling, Polarity::Rising)
        };
        Some([
            TrueEdge {
                pos: [bar.x - bar.half_width, bar.z],
                polarity: p_left,
                u: [ll, rl],
                rows,
            },
            TrueEdge {
                pos: [bar.x + bar.half_width, bar.z],
                polarity: p_right,
                u: [lr, rr],
                rows,
            },
        ])
    }

    /// Render row `v` of `camera` into `row` (its length is the image
    /// width), drawing noise from `rng`.
    pub fn render_row(
        &self,
        rig: &Rig,
        camera: Camera,
        v: i32,
        row: &mut [u8],
        rng: &mut SplitMix64,
    ) {
        for p in row.iter_mut() {
            *p = 0;
        }
        // Bars covering this row and their columns.
        let mut spans: heapless::Vec<(f32, f32, f32), N> = heapless::Vec::new();
        for bar in &self.bars {
            let (t, b) = self.bar_rows(rig, bar);
            if v >= t && v <= b {
                let (l, r) = Self::bar_columns(rig, camera, bar);
                let _ = spans.push((l, r, bar.intensity));
            }
        }
        for (k, p) in row.iter_mut().enumerate() {
            let lo = k as f32 - 0.5;
            let mut x = self.background;
            for &(l, r, i) in &spans {
                let c = overlap(l, r, lo, lo + 1.0);
                x = x * (1.0 - c) + i * c;
            }
            let n = if self.noise > 0.0 {
                self.noise * rng.gauss()
            } else {
                0.0
            };
            *p = to_u8(x + n);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// splitmix64 as it was written in this project before it came from
    /// `rand_xoshiro` (the constants of Vigna's `splitmix64.c`).
    fn reference_next(state: &mut u64) -> u64 {
        *state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = *state;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// The crate's stream is the reference one, draw for draw, for the
    /// seeds the tests and tools use and for random ones; and its first
    /// draws from seed 1477776061723855037 are those of `splitmix64.c`.
    #[test]
    fn stream_is_the_reference_splitmix64() {
        let mut seeds = std::vec![0u64, 1, 3, 5, 7, 9, 11, 42, 77, 0x005e_ede2, u64::MAX];
        let mut pick = 0x0123_4567_89ab_cdefu64;
        seeds.extend((0..50).map(|_| reference_next(&mut pick)));
        for seed in seeds {
            let (mut ours, mut state) = (SplitMix64::new(seed), seed);
            for _ in 0..10_000 {
                assert_eq!(ours.next_u64(), reference_next(&mut state), "seed {seed}");
            }
        }
        let mut r = SplitMix64::new(1_477_776_061_723_855_037);
        let first = [
            1_985_237_415_132_408_290u64,
            2_979_275_885_539_914_483,
            13_511_426_838_097_143_398,
        ];
        for want in first {
            assert_eq!(r.next_u64(), want);
        }
    }

    /// The derived draws are the old formulas of the old stream, bit for bit.
    #[test]
    fn derived_draws_are_unchanged() {
        let (mut r, mut state) = (SplitMix64::new(99), 99u64);
        for _ in 0..10_000 {
            let x = reference_next(&mut state);
            assert_eq!(
                r.uniform().to_bits(),
                ((x >> 40) as f32 / (1u64 << 24) as f32).to_bits()
            );
            let x = reference_next(&mut state);
            assert_eq!(
                r.next_f64().to_bits(),
                ((x >> 11) as f64 / (1u64 << 53) as f64).to_bits()
            );
            let x = reference_next(&mut state);
            let s = (x & 0xff) + ((x >> 8) & 0xff) + ((x >> 16) & 0xff) + ((x >> 24) & 0xff);
            assert_eq!(
                r.gauss().to_bits(),
                ((s as f32 - 510.0) * (1.0 / 147.801_9)).to_bits()
            );
        }
    }

    #[test]
    fn gauss_has_unit_variance() {
        let mut r = SplitMix64::new(7);
        let n = 100_000;
        let (mut s, mut s2) = (0.0f64, 0.0f64);
        for _ in 0..n {
            let g = r.gauss() as f64;
            s += g;
            s2 += g * g;
        }
        let m = s / n as f64;
        let var = s2 / n as f64 - m * m;
        assert!(m.abs() < 0.02 && (var - 1.0).abs() < 0.02, "{m} {var}");
    }

    #[test]
    fn step_row_area_samples() {
        let mut row = [0u8; 8];
        step_row(&mut row, 3.75, 0.0, 200.0, 0.0, &mut SplitMix64::new(1));
        // Pixel 3 covers [2.5, 3.5]: all left; pixel 4 covers [3.5, 4.5]: 3/4 right.
        assert_eq!(row, [0, 0, 0, 0, 150, 200, 200, 200]);
    }
}

pub mod configure;
pub mod paths;

/// The number of cases of a randomised test: `n`, or `n / 100` (at least
/// 2) under Miri, which interprets the code some hundred times slower.
pub const fn scaled(n: usize) -> usize {
    if cfg!(miri) {
        if n / 100 > 2 {
            n / 100
        } else {
            2
        }
    } else {
        n
    }
}
