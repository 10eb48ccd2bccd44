//! Human-readable names of what the board reports: the fields of a
//! `Configure` body and the `Error` codes.

use glance_protocol::ErrorReport;

/// The name of field `i` of a `Configure` body (the `detail` of a
/// `BAD_CONFIG` report).
pub(crate) fn config_field_name(i: u32) -> &'static str {
    const NAMES: [&str; glance_protocol::CONFIG_FIELDS as usize] = [
        "t_g",
        "g",
        "n_min",
        "c_max",
        "r_max",
        "d_min",
        "d_max",
        "rho_min",
        "dc_max",
        "sigma_c",
        "sigma_k",
        "k",
        "rig.f",
        "rig.cx",
        "rig.cy",
        "rig.baseline",
        "rig.mount_height",
        "rig.sigma_e2",
        "matching.link_tol",
        "matching.rho_shorter",
        "matching.merge_d",
        "matching.t_g_right",
        "matching.n_min_right",
        "matching.r_max_right",
        "matching.c_max_right",
        "matching.gap_right",
        "matching.sigma_i",
        "matching.sigma_i_far",
        "matching.uniqueness",
        "matching.corr_var",
        "matching.support",
        "matching.support_radius",
        "matching.support_gap",
        "matching.support_dg",
        "matching.support_iterations",
        "matching.none_w0",
        "matching.none_w1",
        "matching.none_w2",
        "matching.none_w3",
        "matching.none_w4",
        "matching.none_w5",
        "matching.none_w6",
    ];
    NAMES.get(i as usize).copied().unwrap_or("unknown field")
}

pub(crate) fn board_error_text(e: &ErrorReport) -> String {
    use glance_protocol::ErrorCode as C;
    let what = match e.code {
        C::INTERNAL => "internal error",
        C::BAD_CONFIG => "configuration refused",
        C::BUSY => "busy",
        C::CAMERA => "camera error",
        C::FRAME => "bad host frame",
        _ => "unknown error",
    };
    format!(
        "board reports {what} (code {}, detail {})",
        e.code.0, e.detail
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn field_names_follow_the_wire_structs() {
        assert_eq!(
            config_field_name(glance_protocol::CONFIG_RIG_FIELD),
            "rig.f"
        );
        assert_eq!(
            config_field_name(glance_protocol::CONFIG_MATCHING_FIELD),
            "matching.link_tol"
        );
        assert_eq!(config_field_name(17), "rig.sigma_e2");
        assert_eq!(config_field_name(34), "matching.support_iterations");
        assert_eq!(
            config_field_name(glance_protocol::CONFIG_NONE_FIELD),
            "matching.none_w0"
        );
        assert_eq!(config_field_name(41), "matching.none_w6");
        assert_eq!(
            config_field_name(glance_protocol::CONFIG_FIELDS),
            "unknown field"
        );
    }
}
