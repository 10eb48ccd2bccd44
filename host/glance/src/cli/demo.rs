//! `glance demo` (arguments and handler): the whole loop with no hardware.
//! Progress and plans on stdout, link logs on stderr, and as the last line
//! of stdout one JSON object with the result (`glance_sim::demo::DemoReport`).

use std::path::PathBuf;

use clap::{Args, ValueEnum};

use glance_sim::demo::{self, BoardKind, DemoOptions, DemoScene};

/// Which board runs the firmware.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum Board {
    /// The simulated board: the firmware core natively behind a pty.
    Sim,
    /// The ARM firmware in QEMU (mps2-an386).
    Qemu,
}

/// Arguments of `glance demo`.
#[derive(Debug, Args)]
pub struct DemoArgs {
    /// The board running the firmware.
    #[arg(long, value_enum, default_value_t = Board::Sim)]
    pub board: Board,
    /// Fraction of the board's bytes corrupted or dropped (half each).
    #[arg(long, default_value_t = 0.0)]
    pub fault_rate: f64,
    /// Folder for the figures.
    #[arg(long, default_value = "glance-demo")]
    pub out: PathBuf,
    /// Scene file (default: the built-in host/scenes/demo.toml).
    #[arg(long)]
    pub scene: Option<PathBuf>,
    /// Seed of camera noise and faults.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Board ELF whose defmt table decodes the board's log (default: with
    /// --board qemu, the ELF QEMU runs).
    #[arg(long)]
    pub elf: Option<PathBuf>,
    #[command(flatten)]
    pub record: super::record::RecordArgs,
    #[arg(long = "calib", value_name = "FILE", help = super::calib::HELP)]
    pub calib: Vec<PathBuf>,
}

/// Run `glance demo`.
pub fn run(args: DemoArgs) -> Result<(), String> {
    if !(0.0..=0.5).contains(&args.fault_rate) {
        return Err(format!(
            "--fault-rate: {} is not a fraction in [0, 0.5]",
            args.fault_rate
        ));
    }
    let scene = match &args.scene {
        Some(p) => DemoScene::load(p)?,
        None => DemoScene::builtin()?,
    };
    let mut opts = DemoOptions::new(scene);
    opts.board = match args.board {
        Board::Sim => BoardKind::Sim,
        Board::Qemu => BoardKind::Qemu,
    };
    opts.fault_rate = args.fault_rate;
    opts.seed = args.seed;
    opts.elf = args.elf;
    opts.calibration = super::calib::read(&args.calib)?;
    let stdout = std::io::stdout();
    let mut out = stdout.lock();
    let recorder = args.record.start()?;
    let run = demo::run_recorded(&opts, &mut out, super::record::as_recorder(&recorder));
    super::record::finish(recorder)?;
    let run = run?;
    glance_eval::figures::demo::write_all(&args.out, &opts.scene, &run.figures)?;
    use std::io::Write;
    writeln!(out, "figures written to {}", args.out.display()).map_err(|e| e.to_string())?;
    let mut report = run.report;
    report.figures = Some(args.out.display().to_string());
    let line = serde_json::to_string(&report).map_err(|e| e.to_string())?;
    writeln!(out, "{line}").map_err(|e| e.to_string())?;
    if report.reached_goal {
        Ok(())
    } else {
        Err("the robot did not reach the goal".into())
    }
}
