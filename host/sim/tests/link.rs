//! The host's link ([`glance_link::Link`]) against the simulated board,
//! which runs the boards' own request loop: configuration, refusals,
//! another protocol version, a reset in the middle of an observation, a
//! pulled cable, and damaged bytes.

use std::sync::Arc;
use std::time::Duration;

use glance_link::{Link, LinkConfig, LinkError};
use glance_protocol::Configuration;
use glance_sim::board::{EmulatorConfig, SimBoard};
use glance_sim::demo::DemoScene;
use glance_sim::native::SIM_CONFIG;
/// A board looking at the demo world from its start, booting with `config`.
fn board(config: EmulatorConfig) -> SimBoard {
    let scene = DemoScene::builtin().unwrap();
    SimBoard::start(Arc::new(scene.world.clone()), scene.start_pose(), config).unwrap()
}

fn link_config(b: &SimBoard) -> LinkConfig {
    let mut c = LinkConfig::new(b.path().to_string_lossy());
    c.capture_timeout = Duration::from_millis(400);
    c.hello_timeout = Duration::from_millis(400);
    c
}

fn quiet(mut l: Link) -> Link {
    l.set_logger(Box::new(|_| {}));
    l
}

fn sim_configuration(sigma_e2: f32) -> Configuration {
    let mut c = SIM_CONFIG.to_wire();
    c.rig.sigma_e2 = sigma_e2;
    c
}

#[test]
fn configuration_is_set_checked_and_set_again_after_a_reset() {
    let mut config = EmulatorConfig::default();
    config.faults.reset_at_capture = Some(0);
    let b = board(config);
    let mut c = link_config(&b);
    c.configuration = Some(sim_configuration(0.963));
    let mut link = quiet(Link::open(c).unwrap());
    assert_eq!(link.hello().unwrap().rig.sigma_e2, 0.963);
    // The board resets in the first capture (back to its boot
    // configuration); the link sees its frame numbers start again and
    // configures it again before capturing again.
    link.capture().unwrap();
    assert_eq!(link.stats().board_resets, 1);
    assert_eq!(link.hello().unwrap().rig.sigma_e2, 0.963);
}

#[test]
fn a_refused_configuration_names_the_field() {
    let b = board(EmulatorConfig::default());
    let mut c = link_config(&b);
    c.configuration = Some(sim_configuration(f32::NAN));
    let e = Link::open(c).err().expect("refused");
    let text = e.to_string();
    assert!(matches!(e, LinkError::Configure(_)), "{text}");
    assert!(text.contains("rig.sigma_e2"), "{text}");
}

#[test]
fn a_refused_matching_setting_names_the_field() {
    let b = board(EmulatorConfig::default());
    let mut c = link_config(&b);
    let mut t = glance_firmware::Config::REAL_CAMERA.to_wire();
    t.matching.support_iterations = 200;
    c.configuration = Some(t);
    let e = Link::open(c).err().expect("refused");
    let text = e.to_string();
    assert!(matches!(e, LinkError::Configure(_)), "{text}");
    assert!(
        text.contains("field 34 of Configure (matching.support_iterations)"),
        "{text}"
    );
}

/// Protocol version 4: the none-model weights are Configure fields 35–41,
/// checked by the board like the others.
#[test]
fn a_refused_none_weight_names_the_field() {
    let b = board(EmulatorConfig::default());
    let mut c = link_config(&b);
    let mut t = SIM_CONFIG.to_wire();
    t.matching.none_w6 = f32::INFINITY;
    c.configuration = Some(t);
    let e = Link::open(c).err().expect("refused");
    let text = e.to_string();
    assert!(matches!(e, LinkError::Configure(_)), "{text}");
    assert!(
        text.contains("field 41 of Configure (matching.none_w6)"),
        "{text}"
    );
}

/// The board's `p_none` reaches the host: 0 with the default model
/// (`NoneModel::OFF`), 1/2 for every mixture with a model of bias 0.
#[test]
fn a_configured_none_model_reaches_the_host() {
    for (bias, code) in [(None, 0u16), (Some(0.0f32), 32768)] {
        let b = board(EmulatorConfig::default());
        let mut c = link_config(&b);
        let mut t = SIM_CONFIG.to_wire();
        if let Some(w0) = bias {
            t.matching.none_w0 = w0;
        }
        c.configuration = Some(t);
        let mut link = quiet(Link::open(c).unwrap());
        let obs = link.capture().unwrap();
        assert!(obs.mixtures.len() >= 5, "{}", obs.mixtures.len());
        for m in &obs.mixtures {
            assert_eq!(m.none_q16, code);
        }
        let model =
            glance_link::wire::observation(glance_model::geometry::Pose::new(0.0, 0.0, 1.0), &obs);
        let expect = f64::from(code) / 65535.0;
        assert!(model.mixtures.iter().all(|m| m.p_none == expect));
    }
}

#[test]
fn handshake_and_capture_over_a_pty() {
    let b = board(EmulatorConfig::default());
    let mut link = quiet(Link::open(link_config(&b)).unwrap());
    assert_eq!(link.hello().unwrap().board.as_str(), "sim-pty");
    let obs = link.capture().unwrap();
    assert!(obs.is_complete());
    let sent = b.stats();
    assert_eq!(obs.mixtures.len(), sent.mixtures.len());
    assert!(obs.mixtures.len() >= 5, "{}", obs.mixtures.len());
    for (got, s) in obs.mixtures.iter().zip(&sent.mixtures) {
        assert_eq!(got, &s.mixture);
    }
    let st = link.stats();
    assert_eq!(st.frames_bad, 0);
    assert_eq!(st.frames_missing, 0);
    assert_eq!(st.frames_ok, sent.frames_sent);
}

/// A later board, and a board of the previous version (3: mixtures
/// without `p_none`): refused at the handshake, naming both versions.
#[test]
fn another_protocol_version_is_a_clear_error() {
    let host = glance_protocol::PROTOCOL_VERSION;
    assert_eq!(host, 4);
    for version in [host + 1, 3] {
        let mut config = EmulatorConfig::default();
        config.protocol_version = version;
        let b = board(config);
        let e = match Link::open(link_config(&b)) {
            Err(e) => e,
            Ok(_) => panic!("a board of version {version} was accepted"),
        };
        let text = e.to_string();
        assert!(matches!(e, LinkError::Version(_)), "{text}");
        assert!(
            text.contains(&format!("host speaks version {host}")),
            "{text}"
        );
        assert!(
            text.contains(&format!("board speaks version {version}")),
            "{text}"
        );
    }
}

#[test]
fn reset_in_mid_observation_is_discarded_and_captured_again() {
    let mut config = EmulatorConfig::default();
    config.faults.reset_at_capture = Some(0);
    let b = board(config);
    let mut link = quiet(Link::open(link_config(&b)).unwrap());
    let obs = link.capture().unwrap();
    let st = link.stats().clone();
    // The reset board is silent (capture 0 times out), then answers the
    // next capture with its frame numbers from 0 again (capture 1 is
    // discarded: the board reset), and capture 2 is accepted.
    assert_eq!(st.board_resets, 1);
    assert_eq!(st.capture_timeouts, 1);
    assert_eq!(st.observations_discarded, 2);
    assert!(obs.is_complete());
    assert_eq!(obs.attempts, 3);
    let sent = b.stats();
    assert_eq!(sent.resets_injected, 1);
    // The accepted mixtures are those of the second capture, whole.
    let second: Vec<_> = sent
        .mixtures
        .iter()
        .filter(|m| m.frame_id == obs.frame_id)
        .map(|m| m.mixture.clone())
        .collect();
    assert_eq!(obs.frame_id, 2);
    assert_eq!(obs.mixtures, second);
}

#[test]
fn port_closed_and_reopened() {
    let mut config = EmulatorConfig::default();
    config.faults.close_at_capture = Some(1);
    config.faults.reopen_after = Duration::from_millis(300);
    let b = board(config);
    let mut link = quiet(Link::open(link_config(&b)).unwrap());
    let first = link.capture().unwrap();
    let second = link.capture().unwrap();
    assert!(first.is_complete() && second.is_complete());
    assert_eq!(second.frame_id, 2, "capture 1 was cut off and redone");
    let st = link.stats();
    assert!(st.reconnects >= 1, "{st:?}");
    assert_eq!(st.handshakes, 2);
    assert_eq!(b.stats().closes_injected, 1);
}

#[test]
fn corrupted_and_dropped_bytes_are_counted_never_accepted() {
    let mut config = EmulatorConfig::default();
    // 1 % of the bytes damaged: half corrupted, half dropped.
    config.faults.corrupt_rate = 0.005;
    config.faults.drop_rate = 0.005;
    config.faults.seed = 3;
    let b = board(config);
    let mut cfg = link_config(&b);
    cfg.hello_attempts = 10;
    let mut link = quiet(Link::open(cfg).unwrap());
    let mut accepted = Vec::new();
    for _ in 0..5 {
        accepted.extend(link.capture().unwrap().mixtures);
    }
    let sent = b.stats();
    assert!(sent.frames_damaged > 0);
    // Every accepted mixture is one the board sent, bit for bit.
    for m in &accepted {
        assert!(sent.mixtures.iter().any(|s| &s.mixture == m));
    }
    let st = link.stats();
    assert!(st.frames_bad > 0, "{st:?}");
    // Every frame the board sent arrived good or is counted missing,
    // except frames after the last good one (none: the link read up to
    // the last ObservationEnd, or timed out counting).
    assert!(st.frames_ok + st.frames_missing <= sent.frames_sent);
    assert!(
        st.frames_ok + st.frames_missing + 3 >= sent.frames_sent,
        "{st:?} vs {}",
        sent.frames_sent
    );
}
