//! `--record FILE.mcap` and `--live [ADDR]` (shared by `glance daemon` and
//! `glance demo`), and `glance replay FILE.mcap [--json] [--until T]`.

use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::Arc;

use clap::Args;

use glance_link::record::Recorder;
use glance_record::{replay, FoxgloveRecorder, ReplayOptions};

/// The live view's address when `--live` is given without one.
pub const LIVE_DEFAULT: &str = "127.0.0.1:8765";

/// Recording and live-view options.
#[derive(Debug, Args)]
pub struct RecordArgs {
    /// Record the run to this MCAP file (open it in Foxglove; replay it
    /// with `glance replay`).
    #[arg(long, value_name = "FILE.mcap")]
    pub record: Option<PathBuf>,
    /// Serve the run live over the Foxglove WebSocket protocol at this
    /// address (default 127.0.0.1:8765, loopback only).
    #[arg(long, value_name = "ADDR", num_args = 0..=1, default_missing_value = LIVE_DEFAULT)]
    pub live: Option<SocketAddr>,
}

impl RecordArgs {
    /// The recorder these options ask for (`None`: neither).
    pub fn start(&self) -> Result<Option<Arc<FoxgloveRecorder>>, String> {
        if self.record.is_none() && self.live.is_none() {
            return Ok(None);
        }
        let r = FoxgloveRecorder::start(self.record.as_deref(), self.live)
            .map_err(|e| e.to_string())?;
        if let Some(port) = r.live_port() {
            let host = self.live.map_or("127.0.0.1".into(), |a| a.ip().to_string());
            eprintln!("glance: live view on ws://{host}:{port} (Foxglove: open connection, Foxglove WebSocket)");
        }
        Ok(Some(Arc::new(r)))
    }
}

/// The trait object of an optional recorder.
pub fn as_recorder(r: &Option<Arc<FoxgloveRecorder>>) -> Option<Arc<dyn Recorder>> {
    r.as_ref().map(|r| r.clone() as Arc<dyn Recorder>)
}

/// Close the recording and say where it is.
pub fn finish(r: Option<Arc<FoxgloveRecorder>>) -> Result<(), String> {
    if let Some(r) = r {
        let finished = r.finish().map_err(|e| e.to_string())?;
        let dropped = r.stats().dropped;
        if dropped > 0 {
            eprintln!(
                "glance: the recorder dropped {dropped} messages (its writer's queue was full); the recording is incomplete"
            );
        }
        if let Some((path, size)) = finished {
            eprintln!("glance: recorded {} ({size} bytes)", path.display());
        }
    }
    Ok(())
}

/// Arguments of `glance replay`.
#[derive(Debug, Args)]
pub struct ReplayArgs {
    /// The recording (`--record` of `glance demo` or `glance daemon`).
    pub file: PathBuf,
    /// One JSON object instead of text.
    #[arg(long)]
    pub json: bool,
    /// Stop at this many seconds after the recording's first message.
    #[arg(long, value_name = "T")]
    pub until: Option<f64>,
}

/// Run `glance replay`: fails when a plan differs or the file is damaged
/// (after reporting what the readable part gave).
pub fn run_replay(args: ReplayArgs) -> Result<(), String> {
    if let Some(u) = args.until {
        if !(u.is_finite() && u >= 0.0) {
            return Err(format!("--until: {u} is not a time in seconds"));
        }
    }
    let name = args.file.display().to_string();
    let bytes = std::fs::read(&args.file).map_err(|e| format!("{name}: {e}"))?;
    let report =
        replay(&bytes, &ReplayOptions { until: args.until }).map_err(|e| format!("{name}: {e}"))?;
    if args.json {
        println!(
            "{}",
            serde_json::to_string(&report).map_err(|e| e.to_string())?
        );
    } else {
        println!("{}", report.to_text());
    }
    if let Some(d) = &report.damage {
        return Err(format!("{name}: damaged recording: {d}"));
    }
    if report.identical {
        Ok(())
    } else {
        Err(format!("{name}: the replay differs from the recording"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Parser)]
    struct Cli {
        #[command(flatten)]
        record: RecordArgs,
    }

    #[test]
    fn live_defaults_to_loopback_and_takes_an_address() {
        let a = Cli::try_parse_from(["glance"]).unwrap().record;
        assert_eq!((a.record, a.live), (None, None));
        let a = Cli::try_parse_from(["glance", "--live"]).unwrap().record;
        assert_eq!(a.live, Some(LIVE_DEFAULT.parse().unwrap()));
        assert!(a.live.unwrap().ip().is_loopback());
        let a = Cli::try_parse_from(["glance", "--live", "0.0.0.0:9000", "--record", "r.mcap"])
            .unwrap()
            .record;
        assert_eq!(a.live, Some("0.0.0.0:9000".parse().unwrap()));
        assert_eq!(a.record, Some(PathBuf::from("r.mcap")));
        assert!(Cli::try_parse_from(["glance", "--live", "localhost"]).is_err());
    }
}
