//! `glance daemon` (arguments and handler): the planning daemon on a serial
//! port. JSON events on stdout, one per line (schema: `docs/daemon.md`);
//! logs on stderr; Ctrl-C stops it cleanly with a final `shutdown` event.

use std::time::Duration;

use clap::Args;

use glance_eval::preset::Preset;
use glance_link::daemon::{self, DaemonConfig, EventWriter, FixedPose};
use glance_link::{signal, LinkConfig};
use glance_model::geometry::Pose;
use glance_sim::demo::DemoScene;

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
    /// Seconds of silence in a capture after which it is given up and
    /// repeated (a lost ObservationEnd costs this long).
    #[arg(long, default_value_t = 5.0)]
    pub capture_timeout: f64,
    /// Board ELF whose defmt table decodes the board's Log frames.
    #[arg(long)]
    pub elf: Option<std::path::PathBuf>,
    /// The board's thresholds: `real-camera-board` (the firmware's preset
    /// for real cameras sized for a board's 256-entry segment tables,
    /// `glance_firmware::Thresholds::REAL_CAMERA_BOARD`), `real-camera`
    /// (`Thresholds::REAL_CAMERA`, what `glance eval stereo` measures at
    /// full size with large tables; its looser right acceptance overflows a
    /// QVGA board's right table) or `spec` (model.md §2–§3 as written,
    /// `Thresholds::DEFAULT`, for synthetic cameras). Sent in `Configure`
    /// with the default rig after every handshake, including after a board
    /// reset (a board boots with `spec`).
    #[arg(long, value_enum, default_value_t = Preset::RealCameraBoard)]
    pub preset: Preset,
    /// The board's quantization model: this per-edge variance σ_e² (px²)
    /// in place of the firmware default, with the preset's thresholds.
    #[arg(long)]
    pub sigma_e2: Option<f32>,
    #[command(flatten)]
    pub record: super::record::RecordArgs,
    #[arg(long = "calib", value_name = "FILE", help = super::calib::HELP)]
    pub calib: Vec<std::path::PathBuf>,
}

/// The `Configure` the daemon sends: the preset, with `sigma_e2` (px²) in
/// place of the rig's σ_e² when given.
pub fn configuration(
    preset: Preset,
    sigma_e2: Option<f32>,
) -> Result<glance_protocol::Configuration, String> {
    let mut c = preset.config();
    if let Some(s) = sigma_e2 {
        if !(s.is_finite() && s > 0.0) {
            return Err(format!("--sigma-e2: {s} is not a positive number of px²"));
        }
        c.rig.sigma_e2 = s;
    }
    Ok(c.to_wire())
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
    link.capture_timeout = seconds("capture-timeout", args.capture_timeout)?;
    let mut wire = configuration(args.preset, args.sigma_e2)?;
    let calibration = super::calib::read(&args.calib)?;
    if let Some(c) = &calibration {
        wire.rig.f = c.f as f32;
        wire.rig.cx = c.cx as f32;
        wire.rig.cy = c.cy as f32;
        wire.rig.baseline = c.baseline as f32;
    }
    link.configuration = Some(wire);
    let mut config = DaemonConfig::new(link);
    config.image_size = calibration.and_then(|c| c.size);
    config.interval = seconds("interval", args.interval)?;
    config.max_observations = args.count;
    config.detail = args.mixtures;
    config.prior = match &args.scene {
        Some(p) => Some(DemoScene::load(p)?.prior()),
        None => None,
    };
    config.elf = args.elf;
    let stop = signal::install();
    let stdout = std::io::stdout();
    let mut events = EventWriter::new(stdout.lock());
    let mut pose = FixedPose(args.pose);
    let recorder = args.record.start()?;
    let out = match super::record::as_recorder(&recorder) {
        Some(r) => daemon::run_recorded(&config, &mut pose, &mut events, stop, r),
        None => daemon::run(&config, &mut pose, &mut events, stop),
    };
    super::record::finish(recorder)?;
    out.map(|_| ())
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Parser)]
    struct Cli {
        #[command(flatten)]
        daemon: DaemonArgs,
    }

    fn parse(args: &[&str]) -> DaemonArgs {
        let mut v = vec!["glance", "--port", "/dev/null"];
        v.extend_from_slice(args);
        Cli::try_parse_from(v).unwrap().daemon
    }

    #[test]
    fn the_preset_is_real_camera_board_by_default_and_travels_whole() {
        let a = parse(&[]);
        assert_eq!(a.preset, Preset::RealCameraBoard);
        let c = configuration(a.preset, a.sigma_e2).unwrap();
        let mut board = glance_firmware::Config::DEFAULT;
        board.apply(&c).unwrap();
        assert_eq!(board, glance_firmware::Config::REAL_CAMERA_BOARD);
        assert_eq!(board.thresholds.support, 0.0);
        assert_eq!(board.thresholds.n_min_right, 6);
        assert!(board.thresholds.uniqueness > 0.0);
        // The "none of these" weights travel too (fields 35–41).
        assert_ne!(
            board.thresholds.none,
            glance_firmware::matching::NoneModel::OFF
        );

        let a = parse(&["--preset", "real-camera"]);
        let c = configuration(a.preset, a.sigma_e2).unwrap();
        board.apply(&c).unwrap();
        assert_eq!(board, glance_firmware::Config::REAL_CAMERA);
        assert!(board.thresholds.support > 0.0);

        let a = parse(&["--preset", "spec", "--sigma-e2", "0.5"]);
        assert_eq!(a.preset, Preset::Spec);
        let c = configuration(a.preset, a.sigma_e2).unwrap();
        let mut board = glance_firmware::Config::REAL_CAMERA;
        board.apply(&c).unwrap();
        assert_eq!(board.thresholds, glance_firmware::Thresholds::DEFAULT);
        assert_eq!(board.rig.sigma_e2, 0.5);

        assert!(configuration(Preset::Spec, Some(f32::NAN)).is_err());
        assert!(configuration(Preset::RealCamera, Some(-1.0)).is_err());
        let mut v = vec!["glance", "--port", "p", "--preset", "synthetic"];
        assert!(Cli::try_parse_from(v.drain(..)).is_err());
    }
}
