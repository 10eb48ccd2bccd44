//! The STM32F4 board's own binary (`boards/stm32f4`, built for the
//! NUCLEO-F446RE) on QEMU's `netduinoplus2`, an STM32F405: its serial path
//! end to end — the HAL's USART2 driver, the board link and the firmware
//! core — with the host's link stack on the other end of the pty.
//!
//! QEMU models the STM32F4 USARTs but not the RCC, the DCMI or the DMA: the
//! binary sees an RCC that reads 0, stays on the 16 MHz HSI (see
//! `boards/stm32f4/src/main.rs`), and every capture ends in the camera's
//! time-out, which the board must report as an error and survive. Needs the
//! ELF (built by `cargo xtask test` before the tests) and
//! `qemu-system-arm`; without them each test records itself as skipped in
//! `GLANCE_SKIP_LOG` and returns.

use std::path::PathBuf;
use std::time::Duration;

use glance_firmware::Config;
use glance_link::{Link, LinkConfig};
use glance_tests::qemu::{self, QemuBoard};

/// Time for the first reply (CONTRIBUTING.md: allow 1.5 s; slack for a
/// loaded 2-core machine).
const FIRST_REPLY: Duration = Duration::from_secs(10);

/// The ELF, or `None` (the test is recorded as skipped).
fn setup(test: &str) -> Option<PathBuf> {
    if !qemu::have_qemu() {
        qemu::skip(test, "qemu-system-arm is not installed");
        return None;
    }
    let Some(elf) = qemu::stm32f4_elf() else {
        qemu::skip(
            test,
            "no STM32F4 ELF (run `cargo xtask test`, or set GLANCE_STM32F4_ELF)",
        );
        return None;
    };
    Some(elf)
}

#[test]
fn qemu_stm32f4_link_handshakes_configures_and_reports_the_missing_camera() {
    let test = "qemu_stm32f4_link_handshakes_configures_and_reports_the_missing_camera";
    let Some(elf) = setup(test) else { return };
    let process = qemu::spawn_netduinoplus2(&elf).expect("QEMU starts");
    let mut c = LinkConfig::new(&process.pty);
    c.hello_timeout = Duration::from_secs(3);
    c.capture_timeout = Duration::from_secs(10);
    // What `glance daemon` sends after every handshake.
    c.configuration = Some(Config::REAL_CAMERA_BOARD.to_wire());
    let mut link = Link::open(c).expect("handshake with the STM32F4 binary");
    link.set_logger(Box::new(|_| {}));
    let hello = link.hello().expect("Hello").clone();
    assert_eq!(hello.protocol_version, glance_protocol::PROTOCOL_VERSION);
    assert_eq!(hello.board.as_str(), "nucleo-f446re");
    assert_eq!((hello.rig.width, hello.rig.height), (320, 240));
    // No camera on the emulated DCMI: each capture is refused with a
    // camera error, and the board keeps serving.
    for n in 1..=2u64 {
        let obs = link
            .capture()
            .expect("the link returns the refused capture");
        assert!(obs.mixtures.is_empty(), "{obs:?}");
        assert_eq!(obs.counters.rows, 0, "{obs:?}");
        let s = link.stats();
        assert_eq!(s.board_errors, n, "{s:?}");
        assert_eq!((s.frames_bad, s.frames_missing), (0, 0), "{s:?}");
        assert_eq!((s.handshakes, s.board_resets), (1, 0), "{s:?}");
    }
}

#[test]
fn qemu_stm32f4_survives_garbage_and_a_bad_configuration() {
    let test = "qemu_stm32f4_survives_garbage_and_a_bad_configuration";
    let Some(elf) = setup(test) else { return };
    let process = qemu::spawn_netduinoplus2(&elf).expect("QEMU starts");
    // The binary logs over RTT, not on a QEMU serial port: no defmt file.
    let mut board = QemuBoard::attach(process, &std::env::temp_dir().join("glance-no-defmt.bin"))
        .expect("open the pty");
    board.wait_for_hello(FIRST_REPLY).expect("Hello");
    board
        .garbage_gets_a_frame_error(FIRST_REPLY)
        .expect("FRAME error");
    let mut t = Config::DEFAULT.to_wire();
    t.thresholds.k = 0;
    let field = board
        .refused_config_field(t, FIRST_REPLY)
        .expect("BAD_CONFIG");
    assert_eq!(field, 11, "K is field 11 of Thresholds");
    board.answers_ping(0x5EED, FIRST_REPLY).expect("Pong");
    assert!(
        board.stop().is_none(),
        "the binary must still be running (no panic, no hard fault)"
    );
}
