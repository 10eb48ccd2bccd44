//! Hardware-in-the-loop tests against the ARM firmware in QEMU
//! (`mps2-an386`): the same link, the same rows as the in-process pipeline.
//! Skipped (one line in `GLANCE_SKIP_LOG`) when `qemu-system-arm` or the
//! board ELF (`GLANCE_QEMU_ELF`, else `boards/target/thumbv7em-none-eabihf/
//! release/glance-mps2-an386`, built by `cargo xtask test`) is missing.

use std::path::{Path, PathBuf};
use std::time::Duration;

use glance::demo::DemoScene;
use glance::emulator::qemu::{elf_path, qemu_available, QemuBoard};
use glance::emulator::FirmwareCore;
use glance::link::{Link, LinkConfig};
use glance::rig::Rig;
use glance::sim::StereoCamera;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .map(Path::to_path_buf)
        .unwrap_or_default()
}

fn skip(name: &str, why: &str) {
    if let Some(p) = std::env::var_os("GLANCE_SKIP_LOG") {
        use std::io::Write;
        if let Ok(mut f) = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(p)
        {
            let _ = writeln!(f, "{name}: {why}");
        }
    }
    eprintln!("{name}: skipped: {why}");
}

fn board(name: &str) -> Option<(QemuBoard, glance::sim::StereoFrame)> {
    let elf = elf_path(&root());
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
    let elf = elf_path(&root());
    if !qemu_available() {
        return skip(name, "qemu-system-arm is not installed");
    }
    if !elf.exists() {
        return skip(name, &format!("no board ELF at {}", elf.display()));
    }
    let run = |board| {
        let mut opts = glance::demo::DemoOptions::new(DemoScene::builtin().expect("scene"));
        opts.board = board;
        let mut log = Vec::new();
        glance::demo::run(&opts, &mut log)
            .unwrap_or_else(|e| panic!("{e}\n{}", String::from_utf8_lossy(&log)))
    };
    let r = run(glance::demo::BoardKind::Qemu);
    assert!(r.reached_goal, "{r:?}");
    assert_eq!(r.board, "qemu-mps2-an386");
    assert_eq!(r.frames_bad, 0);
    // Observe, move, observe again, go: as on the simulated board, because
    // the link configures both the same way (σ_e² included).
    assert!(r.observations >= 2, "{r:?}");
    let sim = run(glance::demo::BoardKind::Sim);
    let actions =
        |r: &glance::demo::DemoReport| r.steps.iter().map(|s| s.action.clone()).collect::<Vec<_>>();
    assert_eq!(
        actions(&r),
        actions(&sim),
        "QEMU and the simulated board plan alike"
    );
    assert_eq!(r.observations, sim.observations);
}
