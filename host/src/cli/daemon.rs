//! `glance daemon` (arguments and handler): the planning daemon on a serial
//! port. JSON events on stdout, one per line (schema: `docs/daemon.md`);
//! logs on stderr; Ctrl-C stops it cleanly with a final `shutdown` event.

use std::time::Duration;

use clap::Args;

use crate::daemon::{self, DaemonConfig, EventWriter, FixedPose};
use crate::geometry::Pose;
use crate::link::LinkConfig;

/// Arguments of `glance daemon`.
#[derive(Debug, Args)]
pub struct DaemonArgs {
    /// Serial device of the board, e.g. /dev/ttyACM0.
    #[arg(long)]
    pub port: String,
    /// Baud rate (real UARTs; USB CDC and ptys ignore it).
    #[arg(long, default_value_t = 115_200)]
    pub baud: u32,
    /// Fixed robot pose `x,y,theta_deg` (metres, degrees) when no odometry
    /// is connected.
    #[arg(long, default_value = "0,0,90", value_parser = parse_pose)]
    pub pose: Pose,
    /// Seconds between captures.
    #[arg(long, default_value_t = 1.0)]
    pub interval: f64,
    /// Stop after this many observations (default: run until Ctrl-C).
    #[arg(long)]
    pub count: Option<u64>,
    /// Include every mixture (world frame) in the observation events.
    #[arg(long)]
    pub mixtures: bool,
    /// Scene file with the prior map (gaps, detour, viewpoints, obstacles;
    /// the format of host/scenes/demo.toml): fuse and plan every observation.
    #[arg(long)]
    pub scene: Option<std::path::PathBuf>,
    /// Seconds to wait for the board's Hello (QEMU needs about 1.5).
    #[arg(long, default_value_t = 1.5)]
    pub hello_timeout: f64,
    /// Board ELF whose defmt table decodes the board's Log frames.
    #[arg(long)]
    pub elf: Option<std::path::PathBuf>,
    /// Set the board's quantization model: the firmware's default
    /// thresholds and rig with this per-edge variance σ_e² (px²), set again
    /// after every board reset (default: the board's own configuration).
    #[arg(long)]
    pub sigma_e2: Option<f32>,
}

fn parse_pose(s: &str) -> Result<Pose, String> {
    let v: Vec<f64> = s
        .split(',')
        .map(|p| p.trim().parse::<f64>().map_err(|e| format!("{p:?}: {e}")))
        .collect::<Result<_, _>>()?;
    match v.as_slice() {
        [x, y, t] if v.iter().all(|c| c.is_finite()) => Ok(Pose::new(*x, *y, t.to_radians())),
        _ => Err("expected x,y,theta_deg".into()),
    }
}

fn seconds(name: &str, s: f64) -> Result<Duration, String> {
    Duration::try_from_secs_f64(s)
        .map_err(|_| format!("--{name}: {s} is not a duration in seconds"))
}

/// Run `glance daemon`.
pub fn run(args: DaemonArgs) -> Result<(), String> {
    let mut link = LinkConfig::new(&args.port);
    link.baud = args.baud;
    link.hello_timeout = seconds("hello-timeout", args.hello_timeout)?;
    if let Some(s) = args.sigma_e2 {
        if !(s.is_finite() && s > 0.0) {
            return Err(format!("--sigma-e2: {s} is not a positive number of px²"));
        }
        let mut c = glance_firmware::Config::DEFAULT;
        c.rig.sigma_e2 = s;
        link.configuration = Some(c.to_wire());
    }
    let config = DaemonConfig {
        link,
        interval: seconds("interval", args.interval)?,
        max_observations: args.count,
        detail: args.mixtures,
        prior: match &args.scene {
            Some(p) => Some(crate::demo::DemoScene::load(p)?.prior()),
            None => None,
        },
        elf: args.elf,
    };
    let stop = daemon::signal::install();
    let stdout = std::io::stdout();
    let mut events = EventWriter::new(stdout.lock());
    let mut pose = FixedPose(args.pose);
    daemon::run(&config, &mut pose, &mut events, stop).map(|_| ())
}
