//! The `glance` command line. Each subcommand's arguments and handler live in
//! their own module.

use clap::{Parser, Subcommand};

pub mod bench;
pub mod calib;
pub mod daemon;
pub mod demo;
pub mod eval;
pub mod figure;
pub mod loo;
pub mod multiview;
pub mod plan;
pub mod record;

/// glance: stereo uncertainty and vision-motion planning for a mobile robot.
#[derive(Debug, Parser)]
#[command(name = "glance", version, about, long_about = None)]
pub struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// The whole loop on a simulated (or QEMU) board: observe, fuse, plan, move, until the goal.
    Demo(demo::DemoArgs),
    /// Plan from a scene file; print the plan (text or JSON) and optionally draw it.
    Plan(plan::PlanArgs),
    /// The planning daemon on a serial port.
    Daemon(daemon::DaemonArgs),
    /// Decode, fuse and plan again from a recording; check every plan equals the recorded one.
    Replay(record::ReplayArgs),
    /// Write one of the paper's figures as SVG.
    Figure(figure::FigureArgs),
    /// Evaluation on real data.
    #[command(subcommand)]
    Eval(eval::EvalCommand),
    /// Benchmarks: policies in closed loop on random worlds of a scene suite.
    #[command(subcommand)]
    Bench(bench::BenchCommand),
}

/// Parse the command line and run it; the error is printed by `main`.
pub fn run() -> Result<(), String> {
    let cli = Cli::parse();
    match cli.command {
        Command::Demo(a) => demo::run(a),
        Command::Plan(a) => plan::run(a),
        Command::Daemon(a) => daemon::run(a),
        Command::Replay(a) => record::run_replay(a),
        Command::Figure(a) => figure::run(a),
        Command::Eval(c) => eval::run(c),
        Command::Bench(c) => bench::run(c),
    }
}
