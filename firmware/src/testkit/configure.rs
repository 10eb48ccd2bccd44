//! `Configure` bodies from arbitrary bytes, for the fuzzers of the
//! firmware core and of the board's request loop: one of the firmware's
//! presets with a few fields overwritten, so that both accepted and
//! refused configurations are common (field indices as in
//! `BAD_CONFIG`'s `detail`, `glance_protocol::CONFIG_FIELDS`).

use glance_protocol::{Configuration, CONFIG_FIELDS};

use crate::config::Config;

/// Take `N` bytes from the front of `data` (zeros past its end).
fn take<const N: usize>(data: &mut &[u8]) -> [u8; N] {
    let mut out = [0u8; N];
    let n = data.len().min(N);
    if let (Some(dst), Some(src)) = (out.get_mut(..n), data.get(..n)) {
        dst.copy_from_slice(src);
    }
    *data = data.get(n..).unwrap_or(&[]);
    out
}

/// A `Configure` body from the front of `data` (consumed): byte 0 picks
/// the preset (`Config::DEFAULT`, `REAL_CAMERA`, `REAL_CAMERA_BOARD`) and
/// the number of overrides (0–7); each override is a field index byte and
/// four value bytes. A value byte with its top bit set makes a moderate
/// value (`raw % 4096 / 256`, the field's type; minus 8 for the
/// none-model weights, fields 35–41), else the raw bits.
pub fn configuration(data: &mut &[u8]) -> Configuration {
    let [head] = take::<1>(data);
    let mut c = match head % 3 {
        0 => Config::DEFAULT,
        1 => Config::REAL_CAMERA,
        _ => Config::REAL_CAMERA_BOARD,
    }
    .to_wire();
    for _ in 0..(head >> 5) {
        let [field, a, b, d, e] = take::<5>(data);
        let raw = u32::from_le_bytes([a, b, d, e]);
        let moderate = e & 0x80 != 0;
        set_field(&mut c, u32::from(field) % CONFIG_FIELDS, raw, moderate);
    }
    c
}

/// Overwrite field `index` of `c` from `raw` (see [`configuration`]).
pub fn set_field(c: &mut Configuration, index: u32, raw: u32, moderate: bool) {
    let r = if moderate {
        (raw % 4096) as f32 / 256.0
    } else {
        f32::from_bits(raw)
    };
    let h = if moderate {
        (raw % 64) as u16
    } else {
        raw as u16
    };
    let b = h as u8;
    let (t, g, m) = (&mut c.thresholds, &mut c.rig, &mut c.matching);
    match index {
        0 => t.t_g = h,
        1 => t.g = h,
        2 => t.n_min = h,
        3 => t.c_max = r,
        4 => t.r_max = r,
        5 => t.d_min = r,
        6 => t.d_max = r,
        7 => t.rho_min = r,
        8 => t.dc_max = r,
        9 => t.sigma_c = r,
        10 => t.sigma_k = r,
        11 => t.k = b,
        12 => g.f = r,
        13 => g.cx = r,
        14 => g.cy = r,
        15 => g.baseline = r,
        16 => g.mount_height = r,
        17 => g.sigma_e2 = r,
        18 => m.link_tol = r,
        19 => m.rho_shorter = raw & 1 == 1,
        20 => m.merge_d = r,
        21 => m.t_g_right = h,
        22 => m.n_min_right = h,
        23 => m.r_max_right = r,
        24 => m.c_max_right = r,
        25 => m.gap_right = h,
        26 => m.sigma_i = r,
        27 => m.sigma_i_far = r,
        28 => m.uniqueness = r,
        29 => m.corr_var = r,
        30 => m.support = r,
        31 => m.support_radius = r,
        32 => m.support_gap = h,
        33 => m.support_dg = r,
        34 => m.support_iterations = b,
        // The none-model weights (protocol version 4), signed: a moderate
        // value is in `[-8, 8)`.
        _ => {
            let mut w = m.none_w();
            let i = (index.saturating_sub(35) as usize).min(w.len() - 1);
            if let Some(x) = w.get_mut(i) {
                *x = if moderate { r - 8.0 } else { r };
            }
            m.set_none_w(w);
        }
    }
}
