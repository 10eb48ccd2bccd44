//! glance on QEMU's mps2-an386 board (Cortex-M4F).
//!
//! * UART0 (CMSDK APB UART at 0x4000_4000) is the serial link to the host
//!   and carries `glance-protocol` frames (`link.rs`).
//! * Camera rows come from a host file through semihosting (`rows.rs`,
//!   which documents the format); its path is on the semihosting command
//!   line as `rows=PATH`.
//! * defmt logs go out on UART1 (`log.rs`).
//! * A panic or a HardFault is reported (defmt and semihosting stderr) and
//!   ends QEMU through semihosting with a failing exit code.
//!
//! Command line words (QEMU `-semihosting-config enable=on,target=native,arg=...`):
//! `rows=PATH` (the row file), `bench` (run the benchmark over every frame
//! of the row file, print one `glance-bench ...` line on semihosting stdout
//! and exit, see `bench.rs`), `preset=real-camera` (with `bench`: run the
//! benchmark with `Config::REAL_CAMERA` instead of the boot configuration
//! `Config::DEFAULT`; on the link the host sets the thresholds with
//! `Configure`), `th.NAME=0xBITS` (with `bench`: set one threshold over
//! the preset to the `f64` with these bits in hex, names as
//! `Thresholds::set`), `digest` (with `bench`: also
//! hash the mixture bytes, see `bench.rs`), `panic` / `fault` (self-tests of the failure path).
#![no_std]
#![no_main]

mod bench;
mod log;
mod rows;
mod semihost;
mod stack;
mod timer;
mod uart;

use cortex_m_rt::{entry, exception, ExceptionFrame};
use cortex_m_semihosting::{debug, hprintln};

/// Pixels per camera row on this board (model.md §1 default rig).
pub const WIDTH: usize = 320;
/// Rows per frame on this board.
pub const HEIGHT: u16 = 240;

/// The firmware core: in a `static` (about 23 KiB), never on the stack;
/// all zero bytes, so it lives in `.bss` (no flash image); `main` gives it
/// the default configuration.
static mut CORE: glance_firmware::Qvga = glance_firmware::Qvga::unconfigured();

/// The row file as the board's camera controller.
struct FileCamera(Option<rows::RowSource<WIDTH>>);

impl glance_board_link::Camera<WIDTH> for FileCamera {
    type Error = rows::RowsError;
    fn start_frame(&mut self) -> Result<u32, rows::RowsError> {
        self.0
            .as_mut()
            .ok_or(rows::RowsError::NoPath)?
            .start_frame()
    }
    fn next_row(
        &mut self,
        left: &mut [u8; WIDTH],
        right: &mut [u8; WIDTH],
    ) -> Result<Option<u16>, rows::RowsError> {
        self.0
            .as_mut()
            .ok_or(rows::RowsError::NoPath)?
            .next_row(left, right)
    }
}

#[entry]
fn main() -> ! {
    // No interrupt is ever taken on this board: PRIMASK stays set, and
    // UART0's receive interrupt only wakes `WFI` (see `uart.rs`).
    cortex_m::interrupt::disable();
    stack::paint();
    log::init();
    let cmdline = semihost::Cmdline::get();
    if !cmdline.ok {
        defmt::error!(
            "no semihosting command line (longer than {=usize} bytes?)",
            semihost::CMDLINE_CAP
        );
        hprintln!("glance: cannot read the semihosting command line");
    }
    defmt::info!(
        "glance mps2-an386: protocol v{=u16}",
        glance_protocol::PROTOCOL_VERSION
    );
    if cmdline.has("panic") {
        panic!("panic requested on the command line");
    }
    if cmdline.has("fault") {
        // Read from an address with nothing behind it: a BusFault that
        // escalates to HardFault (the fault handlers are not enabled).
        // SAFETY: deliberately faulting; never returns.
        let v = unsafe { core::ptr::read_volatile(0xF000_0000 as *const u32) };
        defmt::error!("fault self-test read {=u32} without faulting", v);
        exit(false);
    }
    // SAFETY: timer 0 is used only here.
    let ticks = unsafe { timer::Ticks::start() };
    let rows = match cmdline.value("rows") {
        Some(path) => match rows::RowSource::<WIDTH>::open(path, Some(HEIGHT)) {
            Ok(r) => Some(r),
            Err(e) => {
                defmt::error!("row file {=str}: {}", path, e);
                hprintln!("glance: cannot use row file {}: {:?}", path, e);
                None
            }
        },
        None => None,
    };
    // SAFETY: the only reference ever taken to CORE; `main` never returns.
    let core = unsafe { &mut *core::ptr::addr_of_mut!(CORE) };
    core.set_config(glance_firmware::Config::DEFAULT);
    if cmdline.has("bench") {
        match cmdline.value("preset") {
            None | Some("spec") => {}
            Some("real-camera") => core.set_config(glance_firmware::Config::REAL_CAMERA),
            Some("real-camera-board") => {
                core.set_config(glance_firmware::Config::REAL_CAMERA_BOARD)
            }
            Some(other) => {
                hprintln!(
                    "glance-bench error: unknown preset={} (real-camera-board, real-camera, spec)",
                    other
                );
                exit(false);
            }
        }
        // `th.NAME=VALUE` words override single thresholds of the preset.
        let mut th = core.config().thresholds;
        for (name, value) in cmdline
            .words()
            .filter_map(|w| w.strip_prefix("th.")?.split_once('='))
        {
            // The value is an f64's bits in hex (the xtask parses the
            // decimal, exactly as the host does; no float parser here).
            let bits = value.strip_prefix("0x").unwrap_or(value);
            let set = match u64::from_str_radix(bits, 16) {
                Ok(b) => th.set(name, f64::from_bits(b)),
                Err(_) => Err(glance_firmware::SetError::NotANumber),
            };
            if let Err(e) = set {
                hprintln!("glance-bench error: th.{}={}: {}", name, value, e);
                exit(false);
            }
        }
        core.set_thresholds(th);
        let Some(rows) = rows else {
            hprintln!("glance-bench error: no usable rows=PATH");
            exit(false);
        };
        let ok = bench::run(
            core,
            rows,
            &ticks,
            cmdline.has("digest"),
            !cmdline.has("nocheck"),
        );
        exit(ok);
    }
    // SAFETY: UART0 is used only by the link.
    let mut link = unsafe { uart::Uart::new(uart::UART0_BASE, 16, Some(uart::UART0_RX_IRQ)) };
    let mut camera = FileCamera(rows);
    let mut board = glance_board_link::Board::new(
        core,
        glance_board_link::BoardInfo {
            name: "qemu-mps2-an386",
        },
    )
    .with_clock(ticks.clock());
    defmt::info!("waiting for the host on UART0");
    let glance_board_link::LinkError(e) = board.serve(&mut link, &mut camera);
    defmt::error!("link failed: {}", defmt::Debug2Format(&e));
    hprintln!("glance: link failed: {:?}", e);
    exit(false)
}

/// End the QEMU run through semihosting with a passing or failing code.
pub fn exit(ok: bool) -> ! {
    debug::exit(if ok {
        debug::EXIT_SUCCESS
    } else {
        debug::EXIT_FAILURE
    });
    loop {
        cortex_m::asm::wfi();
    }
}

extern "C" {
    fn DefaultHandler();
}

/// The 32 external interrupt vectors of mps2-an386, all to `DefaultHandler`
/// (no interrupt is ever taken: UART0's receive line only wakes `WFI`).
#[used]
#[link_section = ".vector_table.interrupts"]
static __INTERRUPTS: [unsafe extern "C" fn(); 32] = [DefaultHandler; 32];

#[panic_handler]
fn panic(info: &core::panic::PanicInfo) -> ! {
    cortex_m::interrupt::disable();
    if let Some(loc) = info.location() {
        defmt::error!("panic at {=str}:{=u32}", loc.file(), loc.line());
    } else {
        defmt::error!("panic");
    }
    hprintln!("glance: panic: {}", info);
    exit(false)
}

#[exception]
unsafe fn HardFault(ef: &ExceptionFrame) -> ! {
    defmt::error!("HardFault at pc={=u32:#x} lr={=u32:#x}", ef.pc(), ef.lr());
    hprintln!("glance: HardFault: {:?}", ef);
    exit(false)
}

#[exception]
unsafe fn DefaultHandler(irqn: i16) {
    defmt::error!("unexpected exception {=i16}", irqn);
    hprintln!("glance: unexpected exception {}", irqn);
    exit(false)
}
