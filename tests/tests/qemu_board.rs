//! The firmware on QEMU's mps2-an386 board, end to end over its UART.
//!
//! Needs the board ELF (built by `cargo xtask test` before the tests),
//! `qemu-system-arm` and the stereo data; without them each test records
//! itself as skipped in `GLANCE_SKIP_LOG` and returns.

use std::path::PathBuf;
use std::time::Duration;

use glance_firmware::{wire::FrameSink, Config, Qvga};
use glance_protocol::{
    BoardMessage, ErrorCode, FrameDecoder, FrameEncoder, HostMessage, Mixture, ObservationBegin,
    ObservationEnd,
};
use glance_tests::qemu::{self, QemuBoard};

/// The pair every test feeds the board (384×288, exactly 1.2× the board's
/// 320×240 in both axes).
const SCENE: &str = "tsukuba";
/// Time for the first reply (CONTRIBUTING.md: allow 1.5 s; slack for a
/// loaded 2-core machine).
const FIRST_REPLY: Duration = Duration::from_secs(10);
/// Time for a whole capture's stream.
const CAPTURE: Duration = Duration::from_secs(30);

struct Setup {
    elf: PathBuf,
    dir: PathBuf,
}

fn setup(test: &str) -> Option<Setup> {
    let Some(elf) = qemu::board_elf() else {
        qemu::skip(test, "board ELF not built (run `cargo xtask test`)");
        return None;
    };
    if !qemu::have_qemu() {
        qemu::skip(test, "qemu-system-arm not installed");
        return None;
    }
    let dir = std::env::temp_dir().join(format!("glance-qemu-{test}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).ok()?;
    Some(Setup { elf, dir })
}

/// The real pair `SCENE` at 320×240 and its row file in the test's folder;
/// `None` (the test reported as skipped) without the stereo data.
fn pair_rows(test: &str, s: &Setup) -> Option<(qemu::Grey, qemu::Grey, std::path::PathBuf)> {
    let (left, right) = match qemu::stereo_pair_320x240(SCENE) {
        Ok(p) => p,
        Err(e) => {
            qemu::skip(test, &format!("stereo data: {e}"));
            return None;
        }
    };
    let rows = s.dir.join("pair.rows");
    qemu::write_rows_file(&rows, &left, &right).expect("write the row file");
    Some((left, right, rows))
}

/// An `embedded_io::Write` into a `Vec` (the host-native run's "UART").
struct VecWriter(Vec<u8>);

impl embedded_io::ErrorType for VecWriter {
    type Error = core::convert::Infallible;
}

impl embedded_io::Write for VecWriter {
    fn write(&mut self, buf: &[u8]) -> Result<usize, Self::Error> {
        self.0.extend_from_slice(buf);
        Ok(buf.len())
    }
    fn flush(&mut self) -> Result<(), Self::Error> {
        Ok(())
    }
}

/// The host-native run of the same core on the same rows: its mixtures and
/// `ObservationEnd`, decoded from the frames its `FrameSink` wrote.
fn host_native(
    config: Config,
    left: &qemu::Grey,
    right: &qemu::Grey,
    seq: u16,
    frame_id: u32,
) -> (Vec<Mixture>, ObservationEnd) {
    let mut core = Box::new(Qvga::new(config));
    core.begin(frame_id);
    for v in 0..left.height {
        core.push_rows(
            left.row(v).unwrap_or_default(),
            right.row(v).unwrap_or_default(),
        )
        .expect("rows of the board width");
    }
    let mut out = VecWriter(Vec::new());
    let mut enc = FrameEncoder::new();
    let mut sink = FrameSink::new(&mut out, &mut enc);
    let summary = core.finish(&mut sink);
    let end = sink.observation_end(seq, &summary);
    let mut dec = FrameDecoder::<BoardMessage>::new();
    let mixtures = dec
        .feed(&out.0)
        .map(|f| match f.expect("host-native frames decode").message {
            BoardMessage::Mixture(m) => m,
            other => panic!("unexpected host-native message {other:?}"),
        })
        .collect();
    (mixtures, end)
}

/// A board started on the real pair's row file, its preamble read.
struct OnPair {
    s: Setup,
    left: qemu::Grey,
    right: qemu::Grey,
    /// The board's defmt log (UART1).
    log: PathBuf,
    board: QemuBoard,
}

/// [`setup`], [`pair_rows`] and a connected board on them (`None`: skipped).
fn board_on_pair(test: &str) -> Option<OnPair> {
    let s = setup(test)?;
    let (left, right, rows) = pair_rows(test, &s)?;
    let log = s.dir.join("defmt.bin");
    let mut board = QemuBoard::start(&s.elf, &[format!("rows={}", rows.display())], &log)
        .expect("QEMU starts and names its pty");
    board.connect().expect("preamble");
    Some(OnPair {
        s,
        left,
        right,
        log,
        board,
    })
}

#[test]
fn qemu_board_streams_the_host_native_mixtures_of_a_real_pair() {
    let test = "qemu_board_streams_the_host_native_mixtures_of_a_real_pair";
    let Some(OnPair {
        s,
        left,
        right,
        log,
        mut board,
    }) = board_on_pair(test)
    else {
        return;
    };

    // Handshake.
    board.send(&HostMessage::Identify).expect("identify");
    let got = board
        .receive_until(FIRST_REPLY, |m| matches!(m, BoardMessage::Hello(_)))
        .expect("Hello");
    let Some(BoardMessage::Hello(hello)) = got.last() else {
        panic!("no Hello in {got:?}");
    };
    assert_eq!(hello.protocol_version, glance_protocol::PROTOCOL_VERSION);
    assert_eq!(hello.board.as_str(), "qemu-mps2-an386");
    assert_eq!((hello.rig.width, hello.rig.height), (320, 240));
    assert_eq!(hello.rig, Config::DEFAULT.rig_params(320));

    // Capture.
    let seq = 7;
    let (begin, board_mixtures, board_end) = capture(&mut board, seq);

    let (native, native_end) = host_native(Config::DEFAULT, &left, &right, seq, begin.frame_id);
    assert!(
        native.len() >= 10,
        "a real pair should give many matched segments, got {}",
        native.len()
    );
    assert_eq!(board_mixtures.len(), native.len(), "mixture count");
    for (k, (b, n)) in board_mixtures.iter().zip(&native).enumerate() {
        assert_eq!(b, n, "mixture {k} differs between the board and the host");
    }
    assert_eq!(board_end, native_end, "ObservationEnd differs");
    assert_eq!(usize::from(board_end.mixtures_sent), board_mixtures.len());
    assert_eq!(board_end.counters.rows, 240);

    // The defmt log on UART1 decodes with the ELF and tells the story.
    let lines = qemu::decode_defmt(&s.elf, &std::fs::read(&log).unwrap_or_default())
        .expect("defmt stream decodes");
    assert!(
        lines
            .iter()
            .any(|l| l.starts_with("INFO") && l.contains("capture 7")),
        "defmt log lacks the capture line: {lines:?}"
    );
    // The link's capture timing (timer 0 ticks): the rows' work, its worst
    // row pair and the finish are logged and consistent.
    let timing = lines
        .iter()
        .find(|l| l.starts_with("INFO") && l.contains("capture 7 timing at 25000000 counts/s"))
        .unwrap_or_else(|| panic!("defmt log lacks the capture timing: {lines:?}"));
    let count = |label: &str| -> u64 {
        let rest = timing
            .split_once(label)
            .unwrap_or_else(|| panic!("`{label}` missing in {timing:?}"))
            .1;
        rest.trim_start()
            .split(|c: char| !c.is_ascii_digit())
            .next()
            .and_then(|n| n.parse().ok())
            .unwrap_or_else(|| panic!("no count after `{label}` in {timing:?}"))
    };
    let (rows, worst, finish) = (
        count("rows "),
        count("worst row pair "),
        count("finish and send "),
    );
    eprintln!("{timing}");
    assert!(rows > 0 && finish > 0, "{timing}");
    assert!(0 < worst && worst <= rows, "{timing}");
    drop(board);
    let _ = std::fs::remove_dir_all(&s.dir);
}

/// One capture: the board's `ObservationBegin`, mixtures and
/// `ObservationEnd` (no `Error` in between).
fn capture(board: &mut QemuBoard, seq: u16) -> (ObservationBegin, Vec<Mixture>, ObservationEnd) {
    board.send(&HostMessage::Capture { seq }).expect("capture");
    let stream = board
        .receive_until(CAPTURE, |m| matches!(m, BoardMessage::ObservationEnd(_)))
        .expect("a whole observation");
    assert!(
        !stream.iter().any(|m| matches!(m, BoardMessage::Error(_))),
        "the board reported an error: {stream:?}"
    );
    let begin = stream
        .iter()
        .find_map(|m| match m {
            BoardMessage::ObservationBegin(b) => Some(*b),
            _ => None,
        })
        .expect("ObservationBegin");
    let mixtures = stream
        .iter()
        .filter_map(|m| match m {
            BoardMessage::Mixture(x) => Some(x.clone()),
            _ => None,
        })
        .collect();
    let Some(BoardMessage::ObservationEnd(end)) = stream.last() else {
        panic!("stream does not end with ObservationEnd");
    };
    assert_eq!(begin.seq, seq);
    (begin, mixtures, *end)
}

/// Protocol versions 3 and 4: a board booted with `Config::DEFAULT` and
/// configured over the wire with `Config::REAL_CAMERA` (neighbourhood
/// support on) runs exactly the host-native core of that configuration,
/// also with a "none of these" model set (version 4: the same `p_none`);
/// `Reset` brings back the boot configuration.
#[test]
fn qemu_board_configured_real_camera_streams_the_host_native_mixtures() {
    let test = "qemu_board_configured_real_camera_streams_the_host_native_mixtures";
    let Some(OnPair {
        s,
        left,
        right,
        mut board,
        ..
    }) = board_on_pair(test)
    else {
        return;
    };
    let real = Config::REAL_CAMERA;
    assert!(
        real.thresholds.support > 0.0,
        "the preset has the support on"
    );
    board
        .send(&HostMessage::Configure(real.to_wire()))
        .expect("configure");
    board.send(&HostMessage::Identify).expect("identify");
    let got = board
        .receive_until(FIRST_REPLY, |m| matches!(m, BoardMessage::Hello(_)))
        .expect("Hello");
    assert!(
        !got.iter().any(|m| matches!(m, BoardMessage::Error(_))),
        "REAL_CAMERA refused: {got:?}"
    );
    let Some(BoardMessage::Hello(hello)) = got.last() else {
        panic!("no Hello in {got:?}");
    };
    assert_eq!(hello.protocol_version, glance_protocol::PROTOCOL_VERSION);
    assert_eq!(hello.rig, real.rig_params(320));

    let (begin, board_mixtures, board_end) = capture(&mut board, 11);
    let (native, native_end) = host_native(real, &left, &right, 11, begin.frame_id);
    assert!(native.len() >= 10, "{} mixtures", native.len());
    assert_eq!(board_mixtures.len(), native.len(), "mixture count");
    for (k, (b, n)) in board_mixtures.iter().zip(&native).enumerate() {
        assert_eq!(b, n, "mixture {k} differs between the board and the host");
    }
    assert_eq!(board_end, native_end, "ObservationEnd differs");
    // The configuration took effect: the same rows give other mixtures
    // under the contract's thresholds, and other weights without the support.
    let (spec, _) = host_native(Config::DEFAULT, &left, &right, 11, begin.frame_id);
    assert_ne!(spec, native, "REAL_CAMERA and DEFAULT agree: not applied?");
    let mut no_support = real;
    no_support.thresholds.support = 0.0;
    let (unsupported, _) = host_native(no_support, &left, &right, 11, begin.frame_id);
    assert_ne!(unsupported, native, "the support changed nothing");
    // The preset's "none of these" model is on: the board sends the
    // host-native p_none (compared above), and it is not all 0.
    assert!(native.iter().any(|m| m.none_q16 > 0));

    // Protocol version 4: a none model set by `Configure` (fields 35–41)
    // gives the board's mixtures the host-native core's p_none, bit for
    // bit (`expf`, `logf` are libm's on both).
    let mut none = real;
    none.thresholds.none.w = [-2.0, 0.5, -0.25, -1.0, -0.125, 0.25, 3.0];
    board
        .send(&HostMessage::Configure(none.to_wire()))
        .expect("configure");
    let (begin, board_none, _) = capture(&mut board, 13);
    let (native_none, _) = host_native(none, &left, &right, 13, begin.frame_id);
    assert_eq!(
        board_none, native_none,
        "p_none differs between board and host"
    );
    assert!(
        board_none
            .iter()
            .any(|m| m.none_q16 > 0 && m.none_q16 < u16::MAX),
        "the model gave no p_none strictly inside (0, 1)"
    );

    // Reset: back to the boot configuration, DEFAULT.
    board.send(&HostMessage::Reset).expect("reset");
    board
        .receive_until(FIRST_REPLY, |m| matches!(m, BoardMessage::Hello(_)))
        .expect("Hello after Reset");
    let (begin, after_reset, _) = capture(&mut board, 12);
    let (spec, _) = host_native(Config::DEFAULT, &left, &right, 12, begin.frame_id);
    assert_eq!(after_reset, spec, "Reset restores Config::DEFAULT");
    drop(board);
    let _ = std::fs::remove_dir_all(&s.dir);
}

#[test]
fn qemu_board_survives_garbage_bad_config_and_answers_ping() {
    let test = "qemu_board_survives_garbage_bad_config_and_answers_ping";
    let Some(s) = setup(test) else { return };
    let log = s.dir.join("defmt.bin");
    // No row file: captures must fail cleanly, not hang.
    let mut board = QemuBoard::start(&s.elf, &[], &log).expect("QEMU starts");
    board.connect().expect("preamble");
    // Garbage, then a frame with a broken CRC.
    board
        .garbage_gets_a_frame_error(FIRST_REPLY)
        .expect("FRAME error");
    // A bad configuration (K = 0) is refused with its field index.
    let mut refused_field = |t| {
        board
            .refused_config_field(t, FIRST_REPLY)
            .expect("BAD_CONFIG")
    };
    let mut t = Config::DEFAULT.to_wire();
    t.thresholds.k = 0;
    assert_eq!(refused_field(t), 11, "K is field 11 of Thresholds");
    // A non-finite σ_e² is refused with its field index too (17).
    let mut t = Config::DEFAULT.to_wire();
    t.rig.sigma_e2 = f32::NAN;
    assert_eq!(
        refused_field(t),
        17,
        "sigma_e2 is field 17 of Configuration"
    );
    // Protocol v3's matching settings: fields 18–34.
    let mut t = Config::REAL_CAMERA.to_wire();
    t.matching.support = f32::NAN;
    assert_eq!(refused_field(t), 30, "support is field 30 of Configuration");
    let mut t = Config::REAL_CAMERA.to_wire();
    t.matching.support_iterations = 17;
    assert_eq!(
        refused_field(t),
        34,
        "support_iterations is field 34 of Configuration"
    );
    // Protocol v4's none-model weights: fields 35–41.
    let mut t = Config::REAL_CAMERA.to_wire();
    t.matching.none_w6 = f32::INFINITY;
    assert_eq!(
        refused_field(t),
        glance_protocol::CONFIG_FIELDS - 1,
        "none_w6 is the last field (41)"
    );
    // A capture without a camera reports a camera error.
    board
        .send(&HostMessage::Capture { seq: 1 })
        .expect("capture");
    board
        .receive_until(
            FIRST_REPLY,
            |m| matches!(m, BoardMessage::Error(e) if e.code == ErrorCode::CAMERA),
        )
        .expect("CAMERA error");
    // And the board still answers.
    board.answers_ping(0xC0FFEE, FIRST_REPLY).expect("Pong");
    drop(board);
    let _ = std::fs::remove_dir_all(&s.dir);
}

#[test]
fn qemu_board_panic_and_hard_fault_end_qemu_with_failure() {
    let test = "qemu_board_panic_and_hard_fault_end_qemu_with_failure";
    let Some(s) = setup(test) else { return };
    for (word, says) in [("panic", "glance: panic"), ("fault", "glance: HardFault")] {
        let (status, out) = qemu::run_to_exit(&s.elf, &[word.to_string()], Duration::from_secs(30))
            .expect("QEMU runs to its exit");
        assert!(!status.success(), "{word}: QEMU exited with {status}");
        assert!(out.contains(says), "{word}: output lacks `{says}`: {out}");
    }
    let _ = std::fs::remove_dir_all(&s.dir);
}

#[test]
fn qemu_board_serves_the_host_link() {
    let test = "qemu_board_serves_the_host_link";
    let Some(s) = setup(test) else { return };
    let Some((left, right, rows)) = pair_rows(test, &s) else {
        return;
    };
    let log = s.dir.join("defmt.bin");
    let mut process =
        qemu::spawn(&s.elf, &[format!("rows={}", rows.display())], &log).expect("QEMU starts");
    // The host daemon's own link (`glance_link`): handshake, the
    // configuration `glance daemon` sends by default (`--preset
    // real-camera-board`), and capture.
    use glance::cli::daemon::configuration;
    use glance_eval::preset::Preset;
    let mut lc = glance_link::LinkConfig::new(process.pty.clone());
    lc.configuration = Some(configuration(Preset::RealCameraBoard, None).expect("the preset"));
    let mut link =
        glance_link::Link::open(lc).expect("the host link handshakes with the QEMU board");
    let hello = link.hello().expect("Hello kept by the link").clone();
    assert_eq!(hello.board.as_str(), "qemu-mps2-an386");
    let obs = link.capture().expect("an observation");
    assert!(obs.is_complete(), "mixtures missing: {}", obs.missing);
    let (native, native_end) = host_native(
        Config::REAL_CAMERA_BOARD,
        &left,
        &right,
        obs.seq,
        obs.frame_id,
    );
    assert_eq!(
        obs.mixtures, native,
        "the link's mixtures differ from the host-native run"
    );
    assert_eq!(obs.counters, native_end.counters);
    assert!(process.running(), "the board is still up");
    let _ = std::fs::remove_dir_all(&s.dir);
}
