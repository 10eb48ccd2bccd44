//! The host's link settings for a board the simulator drives (the simulated
//! board on a pty, or the QEMU board): timeouts sized for them, and the
//! configuration they are sent after every handshake: [`SIM_CONFIG`] (the
//! firmware's default thresholds and the simulator's calibrated σ_e²) with
//! the rendering camera's intrinsics.

use std::time::Duration;

use glance_link::LinkConfig;
use glance_model::rig::Rig;

use crate::native::SIM_CONFIG;

/// The link settings for the board on `port` rendering with `camera`;
/// `qemu` gives the emulated board's longer timeouts (its UART moves about
/// 20 KB/s).
pub fn link_config(port: impl Into<String>, camera: &Rig, qemu: bool) -> LinkConfig {
    let mut lc = LinkConfig::new(port);
    lc.capture_timeout = Duration::from_millis(if qemu { 20_000 } else { 600 });
    lc.hello_timeout = Duration::from_millis(if qemu { 2000 } else { 600 });
    lc.hello_attempts = 8;
    lc.capture_attempts = 32;
    let mut config = SIM_CONFIG;
    config.rig.f = camera.f as f32;
    config.rig.cx = camera.cx as f32;
    config.rig.cy = camera.cy as f32;
    config.rig.baseline = camera.baseline as f32;
    lc.configuration = Some(config.to_wire());
    lc
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_board_gets_the_camera_and_the_simulators_sigma() {
        let camera = Rig {
            f: 400.0,
            baseline: 0.2,
            ..Rig::default()
        };
        let lc = link_config("/dev/pts/9", &camera, false);
        let wire = lc.configuration.unwrap();
        assert_eq!(wire.rig.f, 400.0);
        assert_eq!(wire.rig.baseline, 0.2);
        assert_eq!(wire.rig.sigma_e2, SIM_CONFIG.rig.sigma_e2);
        assert!(link_config("p", &camera, true).capture_timeout > lc.capture_timeout);
    }
}
