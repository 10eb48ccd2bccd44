//! Hardware-in-the-loop tests against the ARM firmware in QEMU
//! (`mps2-an386`): the same link, the same rows as the in-process pipeline.
//! Skipped (one line in `GLANCE_SKIP_LOG`) when `qemu-system-arm` or the
//! board ELF (`GLANCE_QEMU_ELF`, else `boards/target/thumbv7em-none-eabihf/
//! release/glance-mps2-an386`, built by `cargo xtask test`) is missing.

use std::time::Duration;

use glance_link::{Link, LinkConfig};
use glance_model::rig::Rig;
use glance_sim::demo::DemoScene;
use glance_sim::native::FirmwareCore;
use glance_sim::qemu::{elf_path, qemu_available, QemuBoard};
use glance_sim::StereoCamera;

use glance_tests::qemu::{repo_root, skip};

fn board(name: &str) -> Option<(QemuBoard, glance_sim::StereoFrame)> {
    let elf = elf_path(&repo_root());
    if !qemu_available() {
        skip(name, "qemu-system-arm is not installed");
        return None;
    }
    if !elf.exists() {
        skip(name, &format!("no board ELF at {}", elf.display()));
        return None;
    }
    let scene = DemoScene::builtin().expect("scene");
    let frame = StereoCamera::new(Rig::default(), 2.0).render(&scene.world, &scene.start_pose(), 3);
    let work = std::env::temp_dir().join(format!("glance-qemu-{}-{name}", std::process::id()));
    let b = QemuBoard::start(&elf, &work, &frame).expect("QEMU starts");
    Some((b, frame))
}

fn open(b: &QemuBoard) -> Link {
    let mut c = LinkConfig::new(&b.pty);
    c.hello_timeout = Duration::from_millis(2000);
    c.capture_timeout = Duration::from_secs(20);
    let mut l = Link::open(c).expect("handshake with the QEMU board");
    l.set_logger(Box::new(|_| {}));
    l
}

#[test]
fn hil_qemu_handshake() {
    let Some((b, _)) = board("hil_qemu_handshake") else {
        return;
    };
    let link = open(&b);
    let h = link.hello().expect("Hello");
    assert_eq!(h.protocol_version, glance_protocol::PROTOCOL_VERSION);
    assert_eq!((h.rig.width, h.rig.height), (320, 240));
}

#[test]
fn hil_qemu_observation_equals_in_process_pipeline() {
    let Some((b, frame)) = board("hil_qemu_observation_equals_in_process_pipeline") else {
        return;
    };
    let mut link = open(&b);
    let obs = link.capture().expect("an observation from QEMU");
    assert!(obs.is_complete());
    let (mixtures, counters) = FirmwareCore::new().run(obs.frame_id, &frame);
    assert!(!mixtures.is_empty());
    // The same firmware code on the Cortex-M4F (IEEE f32, no fused
    // multiply-add) and natively: bit-identical mixtures.
    assert_eq!(obs.mixtures, mixtures);
    assert_eq!(obs.counters, counters);
}

#[test]
fn hil_qemu_full_demo_reaches_the_goal() {
    let name = "hil_qemu_full_demo_reaches_the_goal";
    let elf = elf_path(&repo_root());
    if !qemu_available() {
        return skip(name, "qemu-system-arm is not installed");
    }
    if !elf.exists() {
        return skip(name, &format!("no board ELF at {}", elf.display()));
    }
    let run = |board| {
        let mut opts = glance_sim::demo::DemoOptions::new(DemoScene::builtin().expect("scene"));
        opts.board = board;
        let mut log = Vec::new();
        glance_sim::demo::run(&opts, &mut log)
            .unwrap_or_else(|e| panic!("{e}\n{}", String::from_utf8_lossy(&log)))
            .report
    };
    let r = run(glance_sim::demo::BoardKind::Qemu);
    assert!(r.reached_goal, "{r:?}");
    assert_eq!(r.board, "qemu-mps2-an386");
    assert_eq!(r.frames_bad, 0);
    // Observe, move, observe again, go: as on the simulated board, because
    // the link configures both the same way (σ_e² included).
    assert!(r.observations >= 2, "{r:?}");
    // The board's defmt log (UART1), decoded with the ELF QEMU runs.
    assert!(r.log_messages >= 3, "{r:?}");
    assert_eq!(r.logs_undecodable, 0);
    let sim = run(glance_sim::demo::BoardKind::Sim);
    let actions = |r: &glance_sim::demo::DemoReport| {
        r.steps.iter().map(|s| s.action.clone()).collect::<Vec<_>>()
    };
    assert_eq!(
        actions(&r),
        actions(&sim),
        "QEMU and the simulated board plan alike"
    );
    assert_eq!(r.observations, sim.observations);
}

/// A scripted transport: reads return the queued bytes in chunks of at
/// most 64, then time out (a quiet board); writes are swallowed.
struct Script(std::collections::VecDeque<u8>);

impl std::io::Read for Script {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let n = buf.len().min(64).min(self.0.len());
        if n == 0 {
            std::thread::sleep(Duration::from_millis(5));
            return Err(std::io::ErrorKind::TimedOut.into());
        }
        for b in buf.iter_mut().take(n) {
            *b = self.0.pop_front().unwrap_or(0);
        }
        Ok(n)
    }
}

impl std::io::Write for Script {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        Ok(buf.len())
    }
    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

#[test]
fn hil_qemu_board_log_is_decoded_in_log_frames() {
    use glance_link::defmt_log::DefmtLog;
    use glance_protocol::{BoardMessage, FrameEncoder, Hello, Log, MAX_FRAME_LEN, MAX_LOG};
    let name = "hil_qemu_board_log_is_decoded_in_log_frames";
    let Some((mut b, _)) = board(name) else {
        return;
    };
    // The board's real defmt stream (its UART1) after a handshake and a
    // capture, decoded by the demo's path.
    let elf = elf_path(&repo_root());
    let mut link = open(&b);
    link.set_defmt(DefmtLog::from_elf(&elf).expect("the ELF has a defmt table"));
    link.capture().expect("an observation");
    std::thread::sleep(Duration::from_millis(200));
    let stream = b.new_log_bytes();
    let mut direct = DefmtLog::from_elf(&elf).expect("table");
    let lines = direct.feed(&stream);
    assert!(lines.lines.len() >= 3, "{lines:?}");
    assert_eq!(lines.undecodable, 0);
    assert!(
        lines.lines.iter().any(|l| l.contains("capture 0")),
        "{lines:?}"
    );
    // The same stream in `Log` frames on the protocol link, cut at
    // arbitrary points (defmt frames split across `Log` frames), then one
    // `Log` frame of garbage: every message decoded, the garbage counted.
    let mut enc = FrameEncoder::new();
    let mut bytes = Vec::new();
    let mut push = |m: &BoardMessage, bytes: &mut Vec<u8>| {
        let mut buf = [0u8; MAX_FRAME_LEN];
        bytes.extend_from_slice(enc.encode(m, &mut buf).expect("encodes"));
    };
    let hello = Hello {
        protocol_version: glance_protocol::PROTOCOL_VERSION,
        board: heapless::String::try_from("script").expect("name"),
        firmware: Default::default(),
        rig: Default::default(),
        capacities: Default::default(),
    };
    push(&BoardMessage::Hello(hello), &mut bytes);
    for chunk in stream.chunks(MAX_LOG.min(37)) {
        let data = heapless::Vec::from_slice(chunk).expect("fits");
        push(&BoardMessage::Log(Log { data }), &mut bytes);
    }
    let garbage = heapless::Vec::from_slice(&[0x13, 0x37, 0xff, 0x7f, 0x00]).expect("fits");
    push(&BoardMessage::Log(Log { data: garbage }), &mut bytes);
    let n_frames = stream.chunks(37).count() as u64 + 1;
    let mut script = Some(Script(bytes.into_iter().collect()));
    let mut c = LinkConfig::new("script");
    c.hello_timeout = Duration::from_millis(300);
    c.capture_timeout = Duration::from_millis(200);
    c.capture_attempts = 1;
    c.reconnect_attempts = 1;
    let opener: glance_link::Opener = Box::new(move || {
        script
            .take()
            .map(|s| Box::new(s) as Box<dyn glance_link::Transport>)
            .ok_or_else(|| std::io::Error::other("opened once"))
    });
    let mut l = Link::with_opener(c, opener).expect("handshake");
    let seen = std::sync::Arc::new(std::sync::Mutex::new(Vec::<String>::new()));
    let s2 = seen.clone();
    l.set_logger(Box::new(move |m| {
        s2.lock().expect("lock").push(m.to_string())
    }));
    l.set_defmt(DefmtLog::from_elf(&elf).expect("table"));
    // Nothing answers the capture; the Log frames arrive meanwhile.
    assert!(l.capture().is_err());
    let st = l.stats();
    assert_eq!(st.frames_bad, 0);
    assert_eq!(st.logs, n_frames, "{st:?}");
    assert_eq!(st.log_messages, lines.lines.len() as u64, "{st:?}");
    assert_eq!(st.logs_undecodable, 1, "{st:?}");
    let seen = seen.lock().expect("lock");
    for line in &lines.lines {
        assert!(
            seen.iter().any(|m| m.ends_with(line.as_str())),
            "{line} not logged"
        );
    }
    drop(link);
}
