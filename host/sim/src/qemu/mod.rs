//! The ARM firmware in QEMU as a board: the one QEMU launcher of the
//! project (`cargo xtask qemu` and `bench firmware`, the QEMU tests and the
//! demo's `--board qemu` all start QEMU through [`QemuRun`]), the camera's
//! row file ([`rows`]), and the demo's closed-loop board ([`QemuBoard`]).

mod board;
mod launch;
pub mod rows;

use std::path::{Path, PathBuf};

pub use board::QemuBoard;
pub use launch::{qemu_available, run_to_exit, Echo, Machine, QemuProcess, QemuRun, Serial};

/// The mps2-an386 board's ELF, relative to the repository root.
pub const ELF_REL: &str = "boards/target/thumbv7em-none-eabihf/release/glance-mps2-an386";

/// The STM32F4 board's ELF, relative to the repository root (its serial
/// path runs on QEMU's netduinoplus2 in the tests).
pub const STM32F4_ELF_REL: &str = "boards/target/thumbv7em-none-eabihf/release/glance-stm32f4";

/// The repository root (this crate lives in `host/sim`).
pub fn repo_root() -> PathBuf {
    let here = Path::new(env!("CARGO_MANIFEST_DIR"));
    here.ancestors()
        .nth(2)
        .map(Path::to_path_buf)
        .unwrap_or_else(|| here.to_path_buf())
}

/// Where the mps2-an386 ELF is: `GLANCE_QEMU_ELF` (which `cargo xtask
/// test` sets to the ELF it built), else [`ELF_REL`] under `root`.
pub fn elf_path(root: &Path) -> PathBuf {
    std::env::var_os("GLANCE_QEMU_ELF")
        .map(PathBuf::from)
        .unwrap_or_else(|| root.join(ELF_REL))
}

/// Where the STM32F4 ELF is: `GLANCE_STM32F4_ELF`, else
/// [`STM32F4_ELF_REL`] under `root`.
pub fn stm32f4_elf_path(root: &Path) -> PathBuf {
    std::env::var_os("GLANCE_STM32F4_ELF")
        .map(PathBuf::from)
        .unwrap_or_else(|| root.join(STM32F4_ELF_REL))
}
