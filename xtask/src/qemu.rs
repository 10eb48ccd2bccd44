//! `cargo xtask qemu [ELF] [--rows FILE] [--scene NAME]`: run the firmware on
//! QEMU's mps2-an386 board with UART0 on a pseudo-terminal.
//!
//! QEMU runs with `-display none -monitor none`, UART0 as `-serial pty`
//! (the protocol link; this command prints the pty path as
//! `glance: link on /dev/pts/N` as soon as QEMU names it), UART1 as a file
//! carrying the board's defmt stream (decoded here with `defmt-decoder` and
//! the ELF, and printed as `defmt: ...` lines), and semihosting on, with the
//! board's command line `rows=FILE`. Without `ELF` the board is built in
//! release first; without `--rows` a row file is made from a real stereo
//! pair (`--scene`, default `tsukuba`) scaled to 320×240 grey.
//!
//! QEMU is started through the project's one launcher
//! (`glance_sim::qemu::QemuRun`), the row file written by its one writer
//! (`glance_sim::qemu::rows`). Also the shared pieces of `bench firmware`:
//! locating the stereo data, a pair at the board's size (decoded and
//! area-resampled by `glance_eval::image`, as `glance eval stereo --board`
//! does), the ELF's section sizes.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Duration;

use glance_link::defmt_log::DefmtLog;
pub use glance_sim::qemu::{rows, QemuRun, Serial, ELF_REL, STM32F4_ELF_REL};
use glance_sim::qemu::{Echo, QemuProcess};

use crate::setup;
use crate::sh::{self, step};
use crate::test::boards_cargo;
/// The board's row width and frame height (model.md §1 default rig).
pub const BOARD_W: usize = 320;
/// Rows per frame on the board.
pub const BOARD_H: usize = 240;
/// Stereo pair used when none is named.
pub const DEFAULT_SCENE: &str = "tsukuba";

/// An 8-bit grey image, row-major, `u` fastest: the evaluation's
/// (`glance_eval::image`), so a bench frame is the pair `glance eval stereo
/// --board` reads.
pub use glance_eval::image::GreyImage as Grey;

/// The stereo data folder: `GLANCE_STEREO_DATA`, else `../shared/data/stereo`
/// relative to the repository root.
pub fn stereo_dir() -> PathBuf {
    std::env::var_os("GLANCE_STEREO_DATA")
        .map(PathBuf::from)
        .unwrap_or_else(|| {
            sh::root()
                .join("..")
                .join("shared")
                .join("data")
                .join("stereo")
        })
}

/// Load the pair `scene` from the stereo folder, scaled to the board's
/// 320×240 grey: decoded by `glance_eval::image` (BT.601 luma for colour)
/// and area-averaged by [`Grey::resample`].
pub fn board_pair(scene: &str) -> Result<(Grey, Grey), String> {
    let dir = stereo_dir().join(scene);
    let load =
        |name: &str| glance_eval::image::read_grey_png(&dir.join(name)).map_err(|e| e.to_string());
    let (left, right) = (load("left.png")?, load("right.png")?);
    Ok((
        left.resample(BOARD_W, BOARD_H),
        right.resample(BOARD_W, BOARD_H),
    ))
}

/// Write a row file holding `frames` stereo frames of equal size.
pub fn write_rows_file(path: &Path, frames: &[(Grey, Grey)]) -> Result<(), String> {
    let (w, h) = match frames.first() {
        Some((l, _)) => (l.width, l.height),
        None => return Err("no frame to write".into()),
    };
    let pairs: Vec<rows::FramePair<'_>> = frames
        .iter()
        .map(|(l, r)| (l.data.as_slice(), r.data.as_slice()))
        .collect();
    rows::write(path, w, h, &pairs)
}

/// Sizes of an ELF's allocated sections, in bytes.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ElfSizes {
    /// What is programmed into flash: vector table, code, read-only data and
    /// the initial values of `.data`.
    pub flash: u64,
    /// `.data` (initialised statics).
    pub data: u64,
    /// `.bss` (zeroed statics).
    pub bss: u64,
    /// `.uninit` (statics left uninitialised).
    pub uninit: u64,
}

/// Read the section sizes of `elf`.
pub fn elf_sizes(elf: &Path) -> Result<ElfSizes, String> {
    use object::{Object, ObjectSection, SectionFlags};
    let bytes = std::fs::read(elf).map_err(|e| format!("{}: {e}", elf.display()))?;
    let file = object::File::parse(&*bytes).map_err(|e| format!("{}: {e}", elf.display()))?;
    let mut s = ElfSizes::default();
    for sec in file.sections() {
        let name = sec.name().unwrap_or("");
        let alloc = match sec.flags() {
            SectionFlags::Elf { sh_flags } => sh_flags & u64::from(object::elf::SHF_ALLOC) != 0,
            _ => false,
        };
        if !alloc {
            continue;
        }
        match name {
            ".data" => {
                s.data += sec.size();
                s.flash += sec.size();
            }
            ".bss" => s.bss += sec.size(),
            ".uninit" => s.uninit += sec.size(),
            _ if sec.kind() == object::SectionKind::UninitializedData => s.bss += sec.size(),
            _ => s.flash += sec.size(),
        }
    }
    Ok(s)
}

/// Build the boards workspace in release (as `cargo xtask test` does:
/// building one package alone would unify features differently and
/// rebuild) and return the mps2-an386 ELF.
/// With `quiet_stdout`, the build's output goes to stderr (so that
/// `bench firmware --json` prints nothing but JSON on stdout).
pub fn build_board(quiet_stdout: bool) -> Result<PathBuf, String> {
    let route = setup::route()?;
    // `boards_cargo` pins the target dir to boards/target, where ELF_REL is.
    let mut c = boards_cargo(route, &["build", "--release"]);
    if quiet_stdout {
        use std::os::fd::AsFd;
        eprintln!("xtask: $ {}", sh::show(&c));
        let err = std::io::stderr()
            .as_fd()
            .try_clone_to_owned()
            .map_err(|e| e.to_string())?;
        let status = c
            .stdout(Stdio::from(err))
            .status()
            .map_err(|e| format!("cannot start cargo: {e}"))?;
        if !status.success() {
            return Err(format!("building the boards failed with {status}"));
        }
    } else {
        sh::run(&mut c)?;
    }
    Ok(sh::root().join(ELF_REL))
}

/// Make the child get SIGTERM when this process dies (however it dies), so
/// no QEMU outlives `cargo xtask qemu`.
pub fn die_with_parent(cmd: &mut Command) {
    use std::os::unix::process::CommandExt;
    // SAFETY: `prctl` is async-signal-safe; nothing else runs between fork
    // and exec.
    unsafe {
        cmd.pre_exec(|| {
            libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM);
            Ok(())
        });
    }
}

/// The command line of `cargo xtask qemu`.
#[derive(Debug, clap::Args)]
pub struct QemuArgs {
    /// The board ELF (default: build the boards workspace first).
    elf: Option<PathBuf>,
    /// The row file the board's camera reads (default: one made from
    /// `--scene`).
    #[arg(long)]
    rows: Option<PathBuf>,
    /// The stereo pair the row file is made from, scaled to 320x240 grey.
    #[arg(long, default_value = DEFAULT_SCENE)]
    scene: String,
}

/// `cargo xtask qemu [ELF] [--rows FILE] [--scene NAME]`.
pub fn run(args: QemuArgs) -> Result<(), String> {
    let QemuArgs { elf, rows, scene } = args;
    let elf = match elf {
        Some(e) => e,
        None => {
            step("build: mps2-an386 board");
            build_board(false)?
        }
    };
    let work = sh::root().join("target").join("qemu");
    let rows = match rows {
        Some(r) => r,
        None => {
            let path = work.join(format!("{scene}.rows"));
            step(&format!("row file from the `{scene}` pair, 320x240 grey"));
            let pair = board_pair(&scene)?;
            write_rows_file(&path, &[pair])?;
            path
        }
    };
    let rows = std::fs::canonicalize(&rows).map_err(|e| format!("{}: {e}", rows.display()))?;
    std::fs::create_dir_all(&work).map_err(|e| format!("{}: {e}", work.display()))?;
    let log = work.join("defmt.bin");
    let _ = std::fs::remove_file(&log);
    let mut defmt = DefmtLog::from_elf(&elf)?;
    let q = QemuRun::mps2(
        elf.clone(),
        Some(log.clone()),
        vec![format!("rows={}", rows.display())],
    );
    let mut cmd = q.command()?;
    die_with_parent(&mut cmd);
    step("QEMU mps2-an386 (stop with Ctrl-C)");
    println!("xtask: $ {}", sh::show(&cmd));
    // Semihosting output is forwarded to stdout while the defmt log is
    // followed.
    let mut qemu = QemuProcess::spawn_command(cmd, Echo::Stdout, Duration::from_secs(10))?;
    println!("glance: link on {}", qemu.pty);
    let mut read = 0usize;
    loop {
        let done = qemu.try_wait();
        let stream = std::fs::read(&log).unwrap_or_default();
        if let Some(new) = stream.get(read..) {
            read = stream.len();
            let out = defmt.feed(new);
            for l in out.lines {
                println!("defmt: {l}");
            }
            if out.undecodable > 0 {
                println!("defmt: ({} malformed frames)", out.undecodable);
            }
        }
        if let Some(status) = done {
            return if status.success() {
                Ok(())
            } else {
                Err(format!("QEMU ended with {status}"))
            };
        }
        std::thread::sleep(Duration::from_millis(200));
    }
}
