//! glance on a NUCLEO-F446RE (STM32F446RE, Cortex-M4F at 180 MHz).
//!
//! * USART2 (PA2 TX, PA3 RX, AF7) is the serial link to the host through
//!   the ST-LINK virtual COM port, at [`LINK_BAUD`].
//! * Camera rows arrive on DCMI by DMA, one side-by-side stereo line at a
//!   time (`dcmi.rs` documents the interface).
//! * Logs go out with defmt over RTT (`probe-rs run` shows them).
//!
//! See `boards/stm32f4/README.md` for wiring and flashing.
#![no_std]
#![no_main]

mod dcmi;
mod usart;

use cortex_m_rt::{entry, exception, ExceptionFrame};
use defmt_rtt as _;
use stm32f4xx_hal::{pac, prelude::*, rcc::Config, serial};

/// Baud rate of the host link (the ST-LINK/V2-1 VCP handles up to 2 Mbaud).
pub const LINK_BAUD: u32 = 921_600;
/// Polls of the DMA flags before a missing camera line is reported.
const LINE_TIMEOUT_POLLS: u32 = 2_000_000;

#[entry]
fn main() -> ! {
    let (Some(dp), Some(mut cp)) = (pac::Peripherals::take(), cortex_m::Peripherals::take()) else {
        defmt::panic!("peripherals taken twice");
    };
    // DCMI and DMA2 clocks (AHB2 and AHB1).
    dp.RCC.ahb1enr().modify(|_, w| w.dma2en().set_bit());
    dp.RCC.ahb2enr().modify(|_, w| w.dcmien().set_bit());
    // Real silicon runs on the HSI after reset, so HSIRDY reads 1. QEMU's
    // `netduinoplus2` (an STM32F405) models no RCC: every RCC register reads
    // 0, and the PLL and overdrive ready flags would never come. There the
    // board stays on the 16 MHz HSI, and the serial path runs unchanged
    // (`cargo xtask test` runs it, tests/tests/qemu_stm32f4.rs).
    let emulated = dp.RCC.cr().read().hsirdy().bit_is_clear();
    let clocks = if emulated {
        Config::hsi()
    } else {
        Config::hsi().sysclk(180.MHz())
    };
    let mut rcc = dp.RCC.freeze(clocks);
    let gpioa = dp.GPIOA.split(&mut rcc);
    let gpiob = dp.GPIOB.split(&mut rcc);
    let gpioc = dp.GPIOC.split(&mut rcc);

    // DCMI pins, AF13 (STM32F446RE LQFP64, datasheet table 11).
    let _hsync = gpioa.pa4.into_alternate::<13>();
    let _pixclk = gpioa.pa6.into_alternate::<13>();
    let _vsync = gpiob.pb7.into_alternate::<13>();
    let _d0 = gpioc.pc6.into_alternate::<13>();
    let _d1 = gpioc.pc7.into_alternate::<13>();
    let _d2 = gpioc.pc8.into_alternate::<13>();
    let _d3 = gpioc.pc9.into_alternate::<13>();
    let _d4 = gpioc.pc11.into_alternate::<13>();
    let _d5 = gpiob.pb6.into_alternate::<13>();
    let _d6 = gpiob.pb8.into_alternate::<13>();
    let _d7 = gpiob.pb9.into_alternate::<13>();
    let mut camera = dcmi::Dcmi::new(dp.DCMI, dp.DMA2, LINE_TIMEOUT_POLLS);

    let link = match dp.USART2.serial(
        (gpioa.pa2, gpioa.pa3),
        serial::Config::default().baudrate(LINK_BAUD.bps()),
        &mut rcc,
    ) {
        Ok(s) => s,
        Err(_) => defmt::panic!("USART2 configuration rejected"),
    };
    let (tx, rx) = link.split();
    let mut link = usart::Usart { tx, rx };
    defmt::info!(
        "glance stm32f4 (NUCLEO-F446RE): protocol v{=u16}{=str}",
        glance_protocol::PROTOCOL_VERSION,
        if emulated {
            " (emulated: no RCC, 16 MHz HSI)"
        } else {
            ""
        }
    );
    // SAFETY: the only reference ever taken to CORE; `main` never returns.
    let core = unsafe { &mut *core::ptr::addr_of_mut!(CORE) };
    core.set_config(glance_firmware::Config::DEFAULT);
    let mut board = glance_board_link::Board::new(
        core,
        glance_board_link::BoardInfo {
            name: "nucleo-f446re",
        },
    );
    if !emulated {
        // Time each capture's core work in core clock cycles (QEMU models
        // no DWT, so the emulated board goes without).
        cp.DCB.enable_trace();
        cp.DWT.enable_cycle_counter();
        board = board.with_clock(glance_board_link::Clock {
            now: cortex_m::peripheral::DWT::cycle_count,
            hz: rcc.clocks.sysclk().raw(),
        });
    }
    loop {
        let glance_board_link::LinkError(e) = board.serve(&mut link, &mut camera);
        // A USART reception error (framing, noise, overrun): keep serving;
        // the frame decoder resynchronises at the next delimiter.
        defmt::warn!(
            "link: {}; camera lines lost so far: {=u32}",
            e,
            camera.lines_lost()
        );
    }
}

/// The firmware core: in a `static`, never on the stack; all zero bytes
/// (`.bss`: no flash image, no copy at boot), configured in `main`.
static mut CORE: glance_firmware::Qvga = glance_firmware::Qvga::unconfigured();

impl glance_board_link::Camera<{ dcmi::W }> for dcmi::Dcmi {
    type Error = dcmi::CameraError;
    fn start_frame(&mut self) -> Result<u32, dcmi::CameraError> {
        Ok(dcmi::Dcmi::start_frame(self))
    }
    fn next_row(
        &mut self,
        left: &mut [u8; dcmi::W],
        right: &mut [u8; dcmi::W],
    ) -> Result<Option<u16>, dcmi::CameraError> {
        dcmi::Dcmi::next_row(self, left, right)
    }
}

#[panic_handler]
fn panic(info: &core::panic::PanicInfo) -> ! {
    cortex_m::interrupt::disable();
    if let Some(loc) = info.location() {
        defmt::error!("panic at {=str}:{=u32}", loc.file(), loc.line());
    } else {
        defmt::error!("panic");
    }
    // A breakpoint stops `probe-rs run`, which then exits with an error.
    cortex_m::asm::bkpt();
    loop {
        cortex_m::asm::wfi();
    }
}

#[exception]
unsafe fn HardFault(ef: &ExceptionFrame) -> ! {
    defmt::error!("HardFault at pc={=u32:#x}", ef.pc());
    cortex_m::asm::bkpt();
    loop {
        cortex_m::asm::wfi();
    }
}

#[defmt::panic_handler]
fn defmt_panic() -> ! {
    cortex_m::asm::bkpt();
    loop {
        cortex_m::asm::wfi();
    }
}
