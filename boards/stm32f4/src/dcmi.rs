//! The stereo camera controller on DCMI, one line at a time by DMA.
//!
//! Interface (documented in `boards/stm32f4/README.md`): the camera
//! controller (for example an FPGA or a stereo bridge that drives two global
//! shutter sensors in lock step) outputs 8-bit grey pixels on the DCMI
//! parallel port with hardware synchronisation:
//!
//! * one frame = `H` = 240 lines between VSYNC pulses;
//! * one line = `2W` = 640 pixel clocks while HSYNC marks the line valid:
//!   the left camera's row (`u = 0..320`) followed by the right camera's
//!   row of the same `v` (side-by-side stereo);
//! * data sampled on the rising edge of PIXCLK; HSYNC and VSYNC are low
//!   during blanking (`HSPOL = VSPOL = 0`, "active low" in the reference
//!   manual's sense of "the level during which data is not valid").
//!
//! DCMI packs four pixels per 32-bit word (first pixel in bits 7:0). DMA2
//! stream 1 channel 1 moves the words into two line buffers of 160 words in
//! double-buffer mode: while the core copies out the line just completed,
//! the DMA fills the other. A transfer-complete flag that is already set
//! again when a line is taken means the core fell a full line behind: that
//! line is counted in [`Dcmi::lines_lost`] (never a hang or a panic).
//!
//! Capture is snapshot mode: `start_frame` arms DCMI for exactly one frame.
//!
//! Tested: this module compiles against the STM32F446 PAC; it has not run
//! on hardware in this project (no board in CI). The register sequence
//! follows RM0390 §16 (DCMI) and §9 (DMA).

use core::sync::atomic::{compiler_fence, Ordering};

use stm32f4xx_hal::pac;

/// Pixels per camera row.
pub const W: usize = 320;
/// Words per side-by-side line (2W bytes, four per word).
const LINE_WORDS: usize = 2 * W / 4;
/// Lines per frame.
pub const H: u16 = 240;
/// DMA2 stream and channel wired to DCMI (RM0390 table 29).
const STREAM: usize = 1;
const CHANNEL: u8 = 1;
/// DCMI_CR.CAPTURE.
const DCMI_CR_CAPTURE: u32 = 1 << 0;

/// The two DMA line buffers.
static mut LINES: [[u32; LINE_WORDS]; 2] = [[0; LINE_WORDS]; 2];

/// Errors of the camera.
#[derive(Clone, Copy, Debug, PartialEq, Eq, defmt::Format)]
pub enum CameraError {
    /// No line arrived within the time-out (no camera, or no PIXCLK).
    Timeout,
    /// DMA transfer error (bus error on the buffer address).
    Dma,
    /// DCMI reported an overrun (its FIFO overflowed before the DMA read it).
    Overrun,
}

/// The DCMI camera port with its DMA stream.
pub struct Dcmi {
    dcmi: pac::DCMI,
    dma: pac::DMA2,
    next_row: u16,
    frames: u32,
    lines_lost: u32,
    /// Polls of the flag register before `next_row` gives up.
    timeout_polls: u32,
}

impl Dcmi {
    /// Configure DCMI (8-bit, hardware sync, snapshot) and DMA2 stream 1.
    /// The DCMI and DMA2 clocks must be enabled and the pins in AF13.
    pub fn new(dcmi: pac::DCMI, dma: pac::DMA2, timeout_polls: u32) -> Self {
        dcmi.cr().write(|w| {
            w.cm().snapshot();
            w.ess().hardware();
            w.pckpol().rising_edge();
            w.hspol().active_low();
            w.vspol().active_low();
            w.fcrc().all();
            w.edm().bit_width8();
            w.crop().full();
            w.jpeg().uncompressed()
        });
        dcmi.icr().write(|w| {
            w.frame_isc().clear();
            w.ovr_isc().clear();
            w.err_isc().clear();
            w.vsync_isc().clear();
            w.line_isc().clear()
        });
        dcmi.cr().modify(|_, w| w.enable().enabled());
        Dcmi {
            dcmi,
            dma,
            next_row: 0,
            frames: 0,
            lines_lost: 0,
            timeout_polls,
        }
    }

    /// Lines lost because the core fell behind the DMA, since power-up.
    pub fn lines_lost(&self) -> u32 {
        self.lines_lost
    }

    fn clear_stream_flags(&self) {
        self.dma.lifcr().write(|w| {
            w.ctcif1().clear();
            w.chtif1().clear();
            w.cteif1().clear();
            w.cdmeif1().clear();
            w.cfeif1().clear()
        });
    }

    /// Arm the DMA (double buffer, one line per buffer) and DCMI for one
    /// frame; returns the frame's number (frames started since power-up).
    pub fn start_frame(&mut self) -> u32 {
        let st = self.dma.st(STREAM);
        st.cr().modify(|_, w| w.en().disabled());
        while st.cr().read().en().is_enabled() {}
        self.clear_stream_flags();
        let bufs = core::ptr::addr_of_mut!(LINES) as *mut [u32; LINE_WORDS];
        // DCMI_DR is at offset 0x28 of the DCMI block.
        let dr = self.dcmi.dr().as_ptr() as u32;
        st.par().write(|w| unsafe { w.pa().bits(dr) });
        // SAFETY: the buffers are only written by this DMA stream and read
        // by `next_row` after the DMA has moved on to the other buffer.
        st.m0ar().write(|w| unsafe { w.m0a().bits(bufs as u32) });
        st.m1ar()
            .write(|w| unsafe { w.m1a().bits(bufs.wrapping_add(1) as u32) });
        st.ndtr().write(|w| w.ndt().set(LINE_WORDS as u16));
        st.fcr().write(|w| {
            w.dmdis().disabled();
            w.fth().full()
        });
        st.cr().write(|w| {
            w.chsel().set(CHANNEL);
            w.dir().peripheral_to_memory();
            w.psize().bits32();
            w.msize().bits32();
            w.pinc().fixed();
            w.minc().incremented();
            w.dbm().enabled();
            w.ct().memory0();
            w.pl().very_high();
            w.pfctrl().dma()
        });
        compiler_fence(Ordering::SeqCst);
        st.cr().modify(|_, w| w.en().enabled());
        self.dcmi.icr().write(|w| {
            w.frame_isc().clear();
            w.ovr_isc().clear()
        });
        // CAPTURE is bit 0 of DCMI_CR; the PAC marks it read-only, so set it
        // through the raw bits.
        // SAFETY: setting CAPTURE with the other bits unchanged is a valid
        // DCMI_CR value.
        self.dcmi
            .cr()
            .modify(|r, w| unsafe { w.bits(r.bits() | DCMI_CR_CAPTURE) });
        self.next_row = 0;
        self.frames = self.frames.wrapping_add(1);
        self.frames
    }

    /// Wait for the next line of the frame and copy it out; `None` after
    /// the frame's last line.
    pub fn next_row(
        &mut self,
        left: &mut [u8; W],
        right: &mut [u8; W],
    ) -> Result<Option<u16>, CameraError> {
        if self.next_row >= H {
            self.dma.st(STREAM).cr().modify(|_, w| w.en().disabled());
            return Ok(None);
        }
        let mut polls = 0u32;
        loop {
            let isr = self.dma.lisr().read();
            if isr.teif1().is_error() {
                return Err(CameraError::Dma);
            }
            if self.dcmi.ris().read().ovr_ris().bit_is_set() {
                return Err(CameraError::Overrun);
            }
            if isr.tcif1().is_complete() {
                break;
            }
            polls = polls.saturating_add(1);
            if polls >= self.timeout_polls {
                return Err(CameraError::Timeout);
            }
        }
        self.dma.lifcr().write(|w| w.ctcif1().clear());
        // The DMA now fills buffer CT; the finished line is the other one.
        let filling = usize::from(self.dma.st(STREAM).cr().read().ct().is_memory1());
        let done = 1 - filling;
        compiler_fence(Ordering::SeqCst);
        // SAFETY: the DMA is writing the other buffer; this one is stable
        // until the next transfer-complete.
        let line = unsafe { core::ptr::read_volatile(core::ptr::addr_of!(LINES[done])) };
        for (k, word) in line.iter().enumerate() {
            let b = word.to_le_bytes();
            for (j, &px) in b.iter().enumerate() {
                let u = 4 * k + j;
                if let Some(p) = left.get_mut(u) {
                    *p = px;
                } else if let Some(p) = right.get_mut(u - W) {
                    *p = px;
                }
            }
        }
        if self.dma.lisr().read().tcif1().is_complete() {
            // Another line completed while this one was being copied: the
            // DMA has overwritten the line after it. Skip one line.
            self.lines_lost = self.lines_lost.saturating_add(1);
        }
        let v = self.next_row;
        self.next_row += 1;
        Ok(Some(v))
    }
}
