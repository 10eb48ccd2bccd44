//! The simulated stereo camera: renders a rectified 8-bit grey stereo pair of
//! a [`World`] from any robot pose, for any [`Rig`] (model.md §1 default:
//! 320×240, `f = 320 px`, `b = 0.15 m`, optical centres 0.5 m above the floor).
//!
//! Because every obstacle is a vertical prism and the optical axes are
//! parallel to the floor, all pixels of one image column lie on one ray of
//! the top view. A column is rendered by casting that ray once against the
//! prism faces (back faces culled), then painting, far to near, the row span
//! each hit face covers: a face hit at depth `Z` (metres along the optical
//! axis) with height `H` covers rows `v ∈ [cy − f (H − h)/Z, cy + f h / Z]`,
//! `h` the rig height. Rows no face covers are floor (below the horizon) or
//! background (above). Each column is the average of `supersample`
//! sub-columns (a box filter, so edges land at sub-pixel positions), then
//! Gaussian noise of `noise_sigma` grey levels is added and the result
//! rounded and clamped to 0–255.
//!
//! Camera frame: left optical centre at `X = −b/2`, right at `X = +b/2`.
//! A world point at camera-frame `(X, Z)` appears in the left image at column
//! `cx + f (X + b/2)/Z`, in the right at `cx + f (X − b/2)/Z` (as
//! [`Rig::project`]).

use nalgebra::Vector2;

use crate::world::{Texture, World};
use glance_model::geometry::Pose;
use glance_model::rig::Rig;
use glance_model::rng::SeededRng;

/// One rendered, rectified stereo pair, row-major, `width × height` bytes each.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct StereoFrame {
    /// Columns per row.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// Left image, row-major.
    pub left: Vec<u8>,
    /// Right image, row-major.
    pub right: Vec<u8>,
}

impl StereoFrame {
    /// An all-black frame of the given size.
    pub fn new(width: usize, height: usize) -> Self {
        Self {
            width,
            height,
            left: vec![0; width * height],
            right: vec![0; width * height],
        }
    }

    /// Row `v` of the left and right image, `None` past the last row.
    pub fn row(&self, v: usize) -> Option<(&[u8], &[u8])> {
        if v >= self.height {
            return None;
        }
        let r = v * self.width..(v + 1) * self.width;
        Some((&self.left[r.clone()], &self.right[r]))
    }

    /// The rows top to bottom, as a camera controller streams them.
    pub fn rows(&self) -> impl Iterator<Item = (&[u8], &[u8])> {
        self.left
            .chunks_exact(self.width)
            .zip(self.right.chunks_exact(self.width))
    }
}

/// A face prepared for ray casting (world frame, metres).
struct Face<'a> {
    a: Vector2<f64>,
    e: Vector2<f64>,
    n: Vector2<f64>,
    len: f64,
    height: f64,
    shade: f64,
    texture: &'a Texture,
}

#[derive(Clone, Copy)]
struct Hit {
    depth: f64,
    face: usize,
    s: f64,
}

/// Rows `top..=bottom` painted with one grey level.
type Span = (usize, usize, f32);

/// Number of entries of the noise table.
const NOISE_TABLE: usize = 4096;

/// The simulated stereo camera.
#[derive(Clone, Debug)]
pub struct StereoCamera {
    /// Intrinsics, baseline and mount height.
    pub rig: Rig,
    /// Standard deviation of the additive pixel noise, grey levels.
    pub noise_sigma: f64,
    /// Sub-columns averaged per pixel column (≥ 1).
    pub supersample: u32,
    /// Gain of the right camera relative to the left (1: equal): the right
    /// image's levels are scaled by it before the noise.
    pub right_gain: f64,
    /// Horizontal blur of both images, standard deviation in pixels (0:
    /// none): a Gaussian across the columns of each row, after the noise.
    pub blur_px: f64,
    noise: Vec<f32>,
}

impl StereoCamera {
    /// A camera for `rig` with `noise_sigma` grey levels of noise and
    /// 16× horizontal supersampling (edges land within 1/32 px).
    pub fn new(rig: Rig, noise_sigma: f64) -> Self {
        // A table of standard normal samples (Box–Muller, fixed seed); pixels
        // draw from it with random indices, far cheaper than one Box–Muller
        // per pixel and plenty for simulated sensor noise.
        let mut g = SeededRng::new(0x5eed_ca3e);
        let mut noise = Vec::with_capacity(NOISE_TABLE);
        while noise.len() < NOISE_TABLE {
            let (a, b) = g.normal_pair();
            noise.push(a as f32);
            noise.push(b as f32);
        }
        Self {
            rig,
            noise_sigma,
            supersample: 16,
            right_gain: 1.0,
            blur_px: 0.0,
            noise,
        }
    }

    /// Render the stereo pair seen from robot pose `pose`; `seed` fixes the
    /// noise (same inputs, same bytes).
    pub fn render(&self, world: &World, pose: &Pose, seed: u64) -> StereoFrame {
        let mut frame = StereoFrame::new(self.rig.width as usize, self.rig.height as usize);
        self.render_into(world, pose, seed, &mut frame);
        frame
    }

    /// Render into an existing frame (resized if needed).
    pub fn render_into(&self, world: &World, pose: &Pose, seed: u64, frame: &mut StereoFrame) {
        let (w, h) = (self.rig.width as usize, self.rig.height as usize);
        if frame.width != w || frame.height != h {
            *frame = StereoFrame::new(w, h);
        }
        let faces = prepare_faces(world);
        let b2 = self.rig.baseline / 2.0;
        let mut rng = SeededRng::new(seed);
        let left_eye = pose.camera_to_world(&Vector2::new(-b2, 0.0));
        let right_eye = pose.camera_to_world(&Vector2::new(b2, 0.0));
        self.render_eye(
            world,
            &faces,
            pose,
            (&left_eye, 1.0),
            &mut rng,
            &mut frame.left,
        );
        let gain = self.right_gain as f32;
        self.render_eye(
            world,
            &faces,
            pose,
            (&right_eye, gain),
            &mut rng,
            &mut frame.right,
        );
        if self.blur_px > 0.0 {
            blur_rows(&mut frame.left, w, self.blur_px);
            blur_rows(&mut frame.right, w, self.blur_px);
        }
    }

    fn render_eye(
        &self,
        world: &World,
        faces: &[Face<'_>],
        pose: &Pose,
        (eye, gain): (&Vector2<f64>, f32),
        rng: &mut SeededRng,
        out: &mut [u8],
    ) {
        let rig = &self.rig;
        let (w, h) = (rig.width as usize, rig.height as usize);
        let ss = self.supersample.max(1) as usize;
        let rot = pose.rotation();
        let inv_ss = 1.0 / ss as f32;
        let mut acc = vec![0f32; h];
        let mut sub = vec![0f32; h];
        let mut base = vec![0f32; h];
        for (v, b) in base.iter_mut().enumerate() {
            *b = if (v as f64) > rig.cy {
                world.floor as f32
            } else {
                world.background as f32
            };
        }
        let mut hits: Vec<Hit> = Vec::with_capacity(16);
        let mut bits = 0u64;
        let mut nbits = 0u32;
        let sigma = self.noise_sigma as f32;
        // Row spans `(top, bottom, level)` of one sub-column, far to near;
        // neighbouring sub-columns usually see the same spans, and a span
        // list is painted once per pixel with the count of sub-columns that
        // share it.
        let mut spans: Vec<Span> = Vec::with_capacity(16);
        let mut groups: Vec<(Vec<Span>, f32)> = Vec::with_capacity(ss);
        for u in 0..w {
            groups.iter_mut().for_each(|g| g.1 = 0.0);
            let mut used = 0usize;
            for k in 0..ss {
                let uc = u as f64 - 0.5 + (k as f64 + 0.5) / ss as f64;
                // Ray direction with unit Z: its parameter is the depth.
                let dc = Vector2::new((uc - rig.cx) / rig.f, 1.0);
                let d = rot * dc;
                hits.clear();
                for (i, f) in faces.iter().enumerate() {
                    if d.dot(&f.n) >= 0.0 {
                        continue; // back face
                    }
                    let den = d.x * f.e.y - d.y * f.e.x;
                    if den.abs() < 1e-15 {
                        continue;
                    }
                    let ao = f.a - eye;
                    let t = (ao.x * f.e.y - ao.y * f.e.x) / den;
                    let s = (ao.x * d.y - ao.y * d.x) / den;
                    if t > 1e-6 && (0.0..1.0).contains(&s) {
                        hits.push(Hit {
                            depth: t,
                            face: i,
                            s: s * f.len,
                        });
                    }
                }
                // Far to near: nearer faces overwrite.
                hits.sort_unstable_by(|a, b| b.depth.total_cmp(&a.depth));
                spans.clear();
                for hit in &hits {
                    let f = &faces[hit.face];
                    let v_top = rig.cy - rig.f * (f.height - rig.mount_height) / hit.depth;
                    let v_bot = rig.cy + rig.f * rig.mount_height / hit.depth;
                    let top = v_top.ceil().max(0.0);
                    let bot = v_bot.floor().min(h as f64 - 1.0);
                    if bot < top {
                        continue;
                    }
                    let level = (f.texture.level(hit.s) * f.shade) as f32;
                    spans.push((top as usize, bot as usize, level));
                }
                match groups[..used].iter_mut().find(|g| g.0 == spans) {
                    Some(g) => g.1 += 1.0,
                    None => {
                        if used == groups.len() {
                            groups.push((Vec::new(), 0.0));
                        }
                        groups[used].0.clone_from(&spans);
                        groups[used].1 = 1.0;
                        used += 1;
                    }
                }
            }
            for (gi, (list, weight)) in groups[..used].iter().enumerate() {
                sub.copy_from_slice(&base);
                for &(top, bot, level) in list {
                    sub[top..=bot].iter_mut().for_each(|p| *p = level);
                }
                if gi == 0 {
                    for (a, s) in acc.iter_mut().zip(&sub) {
                        *a = *s * weight;
                    }
                } else {
                    for (a, s) in acc.iter_mut().zip(&sub) {
                        *a += *s * weight;
                    }
                }
            }
            for (v, a) in acc.iter().enumerate() {
                if nbits < 12 {
                    bits = rng.next_u64();
                    nbits = 64;
                }
                let n = self.noise[(bits as usize) & (NOISE_TABLE - 1)];
                bits >>= 12;
                nbits -= 12;
                let g = a * inv_ss * gain + sigma * n;
                out[v * w + u] = g.round().clamp(0.0, 255.0) as u8;
            }
        }
    }
}

/// Blur each row of a `w`-column image with a Gaussian of `sigma` pixels
/// (radius `⌈2σ⌉`, edges clamped).
fn blur_rows(img: &mut [u8], w: usize, sigma: f64) {
    let r = (2.0 * sigma).ceil() as usize;
    let k: Vec<f32> = (0..=2 * r)
        .map(|i| (-((i as f64 - r as f64).powi(2)) / (2.0 * sigma * sigma)).exp() as f32)
        .collect();
    let sum: f32 = k.iter().sum();
    let mut row = vec![0u8; w];
    for line in img.chunks_exact_mut(w) {
        row.copy_from_slice(line);
        for (u, out) in line.iter_mut().enumerate() {
            let mut acc = 0f32;
            for (i, kw) in k.iter().enumerate() {
                let c = (u + i).saturating_sub(r).min(w - 1);
                acc += kw * row[c] as f32;
            }
            *out = (acc / sum).round().clamp(0.0, 255.0) as u8;
        }
    }
}

fn prepare_faces(world: &World) -> Vec<Face<'_>> {
    let mut faces = Vec::new();
    for p in &world.prisms {
        for (i, (a, b)) in p.face_segments().enumerate() {
            let e = b - a;
            let len = e.norm();
            if len <= 0.0 {
                continue;
            }
            let n = Vector2::new(e.y, -e.x) / len;
            faces.push(Face {
                a,
                e,
                n,
                len,
                height: p.height,
                shade: world.shade(&n),
                texture: p.face_texture(i),
            });
        }
    }
    faces
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::world::Prism;

    fn one_box() -> World {
        let mut w = World::default();
        w.prisms.push(Prism::rect(
            "box",
            -0.3,
            3.0,
            0.3,
            3.5,
            1.0,
            Texture::Plain { level: 250.0 },
        ));
        w.validate().unwrap();
        w
    }

    /// Column where the row's intensity crosses `level` between two
    /// samples, linearly interpolated (sub-pixel).
    fn crossing(row: &[u8], level: f64, rising: bool) -> Option<f64> {
        row.windows(2).enumerate().find_map(|(u, p)| {
            let (a, b) = (p[0] as f64, p[1] as f64);
            let hit = if rising {
                a < level && b >= level
            } else {
                a >= level && b < level
            };
            hit.then(|| u as f64 + (level - a) / (b - a))
        })
    }

    #[test]
    fn box_edges_land_at_projected_columns() {
        let world = one_box();
        let cam = StereoCamera::new(Rig::default(), 0.0);
        let pose = Pose::new(0.0, 0.0, core::f64::consts::FRAC_PI_2);
        let frame = cam.render(&world, &pose, 1);
        let rig = cam.rig;
        // Front face of the box at y = 3: corners (-0.3, 3) and (0.3, 3).
        let left_corner = pose.world_to_camera(&Vector2::new(-0.3, 3.0));
        let right_corner = pose.world_to_camera(&Vector2::new(0.3, 3.0));
        let (ul0, ur0) = rig.project(&left_corner).unwrap();
        let (ul1, ur1) = rig.project(&right_corner).unwrap();
        // Row at the horizon: the box (lit level ≥ 0.55·250) against the
        // background (200) is not a strong contrast; use a row on the floor
        // (70) below the horizon but above the box's bottom.
        let v = 150;
        let (l, r) = frame.row(v).unwrap();
        let front = 250.0 * world.shade(&Vector2::new(0.0, -1.0));
        let mid = (front + 70.0) / 2.0;
        // Pixel u averages the scene over columns [u − ½, u + ½], so with
        // linear interpolation between pixel centres a step at sub-pixel
        // column e crosses the half level at e.
        let el = crossing(l, mid, true).unwrap();
        let er = crossing(r, mid, true).unwrap();
        assert!((el - ul0).abs() < 0.06, "left image edge {el} vs {ul0}");
        assert!((er - ur0).abs() < 0.06, "right image edge {er} vs {ur0}");
        let fl = crossing(l, mid, false).unwrap();
        let fr = crossing(r, mid, false).unwrap();
        assert!((fl - ul1).abs() < 0.06, "{fl} vs {ul1}");
        assert!((fr - ur1).abs() < 0.06, "{fr} vs {ur1}");
        // Disparity 320·0.15/3 = 16 px.
        assert!(((el - er) - 16.0).abs() < 0.1);
    }

    #[test]
    fn row_span_follows_height_and_depth() {
        let world = one_box();
        let cam = StereoCamera::new(Rig::default(), 0.0);
        let pose = Pose::new(0.0, 0.0, core::f64::consts::FRAC_PI_2);
        let frame = cam.render(&world, &pose, 1);
        let u = 160;
        let col: Vec<u8> = (0..240).map(|v| frame.left[v * 320 + u]).collect();
        // Box top at 1 m, depth 3 m: v = 119.5 − 320·0.5/3 = 66.17 → first
        // row 67; bottom at v = 119.5 + 320·0.5/3 = 172.8 → last row 172.
        let front = (250.0 * world.shade(&Vector2::new(0.0, -1.0))).round() as u8;
        assert_eq!(col[66], 200, "background above the box");
        assert_eq!(col[67], front);
        assert_eq!(col[172], front);
        assert_eq!(col[173], 70, "floor below the box");
    }

    #[test]
    fn noise_has_the_requested_spread_and_is_seeded() {
        let world = World::default();
        let cam = StereoCamera::new(Rig::default(), 3.0);
        let pose = Pose::new(0.0, 0.0, 0.0);
        let a = cam.render(&world, &pose, 7);
        let b = cam.render(&world, &pose, 7);
        let c = cam.render(&world, &pose, 8);
        assert_eq!(a, b);
        assert_ne!(a, c);
        // Above the horizon everything is background 200.
        let sky = &a.left[..100 * 320];
        let n = sky.len() as f64;
        let mean = sky.iter().map(|&x| x as f64).sum::<f64>() / n;
        let var = sky.iter().map(|&x| (x as f64 - mean).powi(2)).sum::<f64>() / n;
        assert!((mean - 200.0).abs() < 0.1, "{mean}");
        // Rounding adds 1/12.
        assert!(
            (var.sqrt() - (9.0f64 + 1.0 / 12.0).sqrt()).abs() < 0.1,
            "{}",
            var.sqrt()
        );
    }

    #[test]
    fn nearer_prism_occludes_farther() {
        let mut world = one_box();
        world.prisms.push(Prism::rect(
            "near",
            -0.1,
            1.5,
            0.1,
            1.6,
            0.8,
            Texture::Plain { level: 20.0 },
        ));
        world.validate().unwrap();
        let cam = StereoCamera::new(Rig::default(), 0.0);
        let pose = Pose::new(0.0, 0.0, core::f64::consts::FRAC_PI_2);
        let frame = cam.render(&world, &pose, 1);
        // Left camera at x = −0.075: the near post (x ∈ [−0.1, 0.1]) covers
        // the left image's centre column, rows 119.5 ± …; the near post is
        // lower (0.8 m) than the far box (1 m), so above it the box shows.
        let near = (20.0 * world.shade(&Vector2::new(0.0, -1.0))).round() as u8;
        let far = (250.0 * world.shade(&Vector2::new(0.0, -1.0))).round() as u8;
        let u = 170; // inside the post's image in the left camera
        let px = |v: usize| frame.left[v * 320 + u];
        // Post top: v = 119.5 − 320·0.3/1.5 = 55.5; bottom 119.5 + 106.7.
        assert_eq!(px(120), near);
        assert_eq!(px(60), near);
        // The post is taller in the image (nearer): above its top, background.
        assert_eq!(px(50), 200);
        // Column 198 passes just right of the post (x ≈ 0.105 at y = 1.5)
        // and hits the box (x ≈ 0.29 at y = 3).
        assert_eq!(frame.left[120 * 320 + 198], far);
        assert_eq!(frame.left[120 * 320 + 170], near);
    }
}
