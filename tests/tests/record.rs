//! Recordings, replay and the live view, end to end on the demo: a demo
//! recorded to MCAP replays bit for bit (clean and through 1 % byte
//! faults); the Python `mcap` package reads the same file independently; a
//! damaged file replays its readable part; a WebSocket client receives the
//! map and the plans live.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::Arc;
use std::time::{Duration, Instant};

use glance_link::record::Recorder;
use glance_record::replay::ReplayError;
use glance_record::{replay, topics, FoxgloveRecorder, ReplayOptions, ReplayReport};
use glance_sim::demo::{run_recorded, DemoOptions, DemoReport, DemoScene};
use glance_tests::qemu::{repo_root, skip};

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("glance-record-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d.join(name)
}

/// Run the demo (seed 5) with `recorder`.
fn demo(fault_rate: f64, recorder: Arc<dyn Recorder>) -> DemoReport {
    let mut opts = DemoOptions::new(DemoScene::builtin().expect("scene"));
    opts.fault_rate = fault_rate;
    opts.seed = 5;
    let mut log = Vec::new();
    let r = run_recorded(&opts, &mut log, Some(recorder));
    let text = String::from_utf8_lossy(&log).into_owned();
    r.unwrap_or_else(|e| panic!("demo failed: {e}\n{text}"))
        .report
}

/// Record a demo to `name`; the report and the file's bytes.
fn record_demo(name: &str, fault_rate: f64) -> (DemoReport, Vec<u8>, PathBuf) {
    let path = tmp(name);
    let rec = Arc::new(FoxgloveRecorder::start(Some(&path), None).unwrap());
    let report = demo(fault_rate, rec.clone());
    let (p, size) = rec.finish().unwrap().unwrap();
    assert_eq!(p, path);
    let bytes = std::fs::read(&path).unwrap();
    assert_eq!(bytes.len() as u64, size);
    (report, bytes, path)
}

fn assert_identical(r: &ReplayReport, demo: &DemoReport) {
    assert!(r.identical, "{}", r.to_text());
    assert_eq!(r.damage, None);
    assert_eq!(r.observations, demo.observations);
    assert_eq!(r.observations_equal, demo.observations);
    // Every observation is planned from (a relook's plan too).
    assert_eq!(r.plans, demo.observations);
    assert_eq!(r.plans_equal, r.plans);
    assert_eq!(r.frames_differ, 0);
    assert!(r.frames >= demo.frames_ok + demo.frames_bad, "{r:?}");
}

#[test]
fn record_demo_replays_bit_for_bit() {
    let (report, bytes, _) = record_demo("clean.mcap", 0.0);
    assert!(report.reached_goal);
    let r = replay(&bytes, &ReplayOptions::default()).unwrap();
    assert_identical(&r, &report);
    assert_eq!(r.protocol_version, Some(glance_protocol::PROTOCOL_VERSION));
    // --until: the first observation's plan only (the second comes after
    // the robot drove, later in the recording).
    let half = replay(&bytes, &ReplayOptions { until: Some(0.0) }).unwrap();
    assert!(half.stopped_at_until);
    assert!(half.plans < r.plans, "{half:?}");
}

#[test]
fn record_demo_through_byte_faults_replays_bit_for_bit() {
    let (report, bytes, _) = record_demo("faults.mcap", 0.01);
    assert!(report.reached_goal);
    assert!(report.frames_bad > 0, "no fault hit the link: {report:?}");
    let r = replay(&bytes, &ReplayOptions::default()).unwrap();
    assert_identical(&r, &report);
}

#[test]
fn record_damaged_files_replay_their_readable_part() {
    let (report, bytes, _) = record_demo("damaged.mcap", 0.0);
    let full = replay(&bytes, &ReplayOptions::default()).unwrap();
    assert_identical(&full, &report);
    // Truncated anywhere: an error naming the damage (or, before the
    // header, not an MCAP file), never a panic; what was read is equal.
    let mut damaged = 0;
    for cut in (0..bytes.len())
        .step_by(bytes.len() / 23)
        .chain([bytes.len() - 1])
    {
        match replay(&bytes[..cut], &ReplayOptions::default()) {
            Ok(r) => {
                assert!(r.damage.is_some(), "cut at {cut}: {r:?}");
                assert!(r.messages <= full.messages);
                assert_eq!(r.frames_differ, 0, "cut at {cut}: {}", r.to_text());
                assert_eq!(r.observations_equal, r.observations);
                assert_eq!(r.plans_equal, r.plans, "cut at {cut}: {}", r.to_text());
                damaged += 1;
            }
            Err(e) => {
                assert!(matches!(e, ReplayError::NotMcap(_)), "cut at {cut}: {e}");
                assert!(cut < 64, "cut at {cut}: {e}");
            }
        }
    }
    assert!(damaged > 20);
    // A flipped byte anywhere: a chunk CRC (or decompression) error, the
    // chunks before it replayed and equal; the damaged chunk never reaches
    // the replay.
    let mut flipped_damage = 0;
    // Where the messages end: the Data End record (13 bytes) just before
    // the summary, whose offset the footer (the 20 bytes before the closing
    // magic) gives. A flip after that point damages no message.
    let footer = bytes.len() - 8 - 20;
    let summary_start = u64::from_le_bytes(bytes[footer..footer + 8].try_into().unwrap());
    assert!(
        (13..footer as u64).contains(&summary_start),
        "a summary: {summary_start}"
    );
    let messages_end = summary_start as usize - 13;
    for pos in (8..bytes.len() - 8).step_by(bytes.len() / 40) {
        let mut bad = bytes.clone();
        bad[pos] ^= 0x5a;
        let r = replay(&bad, &ReplayOptions::default()).unwrap();
        assert_eq!(r.frames_differ, 0, "flip at {pos}: {}", r.to_text());
        assert_eq!(
            r.observations_equal,
            r.observations,
            "flip at {pos}: {}",
            r.to_text()
        );
        assert_eq!(r.plans_equal, r.plans, "flip at {pos}: {}", r.to_text());
        assert!(r.differences.is_empty(), "flip at {pos}: {}", r.to_text());
        if r.damage.is_some() {
            assert!(
                r.messages < full.messages || pos >= messages_end,
                "flip at {pos} (messages end at {messages_end}): {}",
                r.to_text()
            );
            flipped_damage += 1;
        }
    }
    assert!(flipped_damage > 20, "{flipped_damage}");
}

#[test]
fn record_another_protocol_version_is_refused_naming_both() {
    // A recording whose session says version v + 1, or 3 (before the
    // mixtures carried `p_none`), written with the same SDK the recorder
    // uses.
    let v = glance_protocol::PROTOCOL_VERSION;
    assert_eq!(v, 4);
    for recorded_version in [v + 1, 3] {
        let path = tmp(&format!("version-{recorded_version}.mcap"));
        let ctx = foxglove_context_file(&path, recorded_version);
        drop(ctx);
        let bytes = std::fs::read(&path).unwrap();
        let e = replay(&bytes, &ReplayOptions::default()).unwrap_err();
        match &e {
            ReplayError::Version { recorded, current } => {
                assert_eq!((*recorded, *current), (recorded_version, v));
            }
            e => panic!("{e}"),
        }
        let text = e.to_string();
        assert!(
            text.contains(&format!("version {recorded_version},")),
            "{text}"
        );
        assert!(text.contains(&format!("speaks version {v}:")), "{text}");
    }
}

/// An MCAP file with one session record of protocol version `version`
/// (the rest of a real session's fields).
fn foxglove_context_file(path: &Path, version: u16) -> FoxgloveRecorder {
    let rec = FoxgloveRecorder::start(Some(path), None).unwrap();
    let hello = glance_protocol::Hello {
        protocol_version: version,
        board: heapless::String::try_from("test").unwrap(),
        firmware: Default::default(),
        rig: Default::default(),
        capacities: Default::default(),
    };
    let rig = glance_model::rig::Rig::default();
    rec.session(&glance_link::record::Session {
        hello: &hello,
        rig: &rig,
        prior: None,
        options: &glance_planner::PlannerOptions::default(),
    });
    rec.finish().unwrap();
    rec
}

#[test]
fn record_demo_opens_in_python_mcap() {
    let py = repo_root().join(".xtask/py/bin/python3");
    let ok = py.is_file()
        && Command::new(&py)
            .args(["-c", "import mcap.reader, zstandard"])
            .status()
            .is_ok_and(|s| s.success());
    if !ok {
        skip(
            "record_demo_opens_in_python_mcap",
            "no Python venv with mcap at .xtask/py (run `cargo xtask setup`)",
        );
        return;
    }
    let (report, _, path) = record_demo("python.mcap", 0.0);
    let out = Command::new(&py)
        .arg(repo_root().join("scripts/mcap_summary.py"))
        .arg(&path)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["time_ordered"], true, "{v}");
    assert_eq!(v["messages"], v["summary_message_count"]);
    let channels = v["channels"].as_array().unwrap();
    let get = |topic: &str| {
        channels
            .iter()
            .find(|c| c["topic"] == topic)
            .unwrap_or_else(|| panic!("no messages on {topic}: {v}"))
    };
    let n = report.observations;
    for (topic, schema, encoding, count) in [
        (topics::SESSION, "glance.Session", "json", Some(1)),
        (topics::WIRE, "glance.WireFrame", "json", None),
        (topics::OBSERVATION, "glance.Observation", "json", Some(n)),
        (topics::PLAN, "glance.Plan", "json", Some(n)),
        (
            topics::OBSERVATION_ELLIPSES,
            "foxglove.SceneUpdate",
            "protobuf",
            Some(n),
        ),
        (topics::MAP, "foxglove.SceneUpdate", "protobuf", Some(n)),
        (
            topics::PLAN_PATH,
            "foxglove.SceneUpdate",
            "protobuf",
            Some(n),
        ),
        (topics::TF, "foxglove.FrameTransforms", "protobuf", None),
        (topics::EVENTS, "foxglove.Log", "protobuf", None),
        (
            topics::CAMERA_LEFT,
            "foxglove.RawImage",
            "protobuf",
            Some(n),
        ),
        (
            topics::CAMERA_RIGHT,
            "foxglove.RawImage",
            "protobuf",
            Some(n),
        ),
    ] {
        let c = get(topic);
        assert_eq!(c["schema_name"], schema, "{topic}");
        assert_eq!(c["message_encoding"], encoding, "{topic}");
        let got = c["count"].as_u64().unwrap();
        match count {
            Some(k) => assert_eq!(got, k, "{topic}"),
            None => assert!(got > 0, "{topic}"),
        }
    }
    // Every frame the link received is on the wire channel.
    assert!(get(topics::WIRE)["count"].as_u64().unwrap() >= report.frames_ok);
    // The summary declares exactly the channels that have messages.
    let declared: Vec<&str> = v["summary_channels"]
        .as_array()
        .unwrap()
        .iter()
        .filter_map(|t| t.as_str())
        .collect();
    let used: Vec<&str> = channels
        .iter()
        .filter_map(|c| c["topic"].as_str())
        .collect();
    assert_eq!(declared, used);
}

/// The id the server advertised `topic` under.
fn channel_id(advertised: &[serde_json::Value], topic: &str) -> Option<u64> {
    advertised
        .iter()
        .find(|c| c["topic"] == topic)
        .and_then(|c| c["id"].as_u64())
}

#[test]
fn record_live_view_serves_map_and_plan_during_a_demo() {
    use tungstenite::client::IntoClientRequest;
    use tungstenite::Message;

    let rec =
        Arc::new(FoxgloveRecorder::start(None, Some("127.0.0.1:0".parse().unwrap())).unwrap());
    let port = rec.live_port().expect("a port");
    let mut req = format!("ws://127.0.0.1:{port}")
        .into_client_request()
        .unwrap();
    req.headers_mut()
        .insert("Sec-WebSocket-Protocol", "foxglove.sdk.v1".parse().unwrap());
    let (mut ws, _) = tungstenite::connect(req).unwrap();
    if let tungstenite::stream::MaybeTlsStream::Plain(s) = ws.get_ref() {
        s.set_read_timeout(Some(Duration::from_millis(200)))
            .unwrap();
    }
    // Wait for the advertisements of the map and plan channels.
    let mut advertised: Vec<serde_json::Value> = Vec::new();
    let deadline = Instant::now() + Duration::from_secs(10);
    while channel_id(&advertised, topics::MAP).is_none()
        || channel_id(&advertised, topics::PLAN).is_none()
    {
        assert!(
            Instant::now() < deadline,
            "no advertisement: {advertised:?}"
        );
        if let Ok(Message::Text(t)) = ws.read() {
            let v: serde_json::Value = serde_json::from_str(&t).unwrap();
            if v["op"] == "advertise" {
                advertised.extend(v["channels"].as_array().unwrap().iter().cloned());
            }
        }
    }
    let map = channel_id(&advertised, topics::MAP).unwrap();
    let plan = channel_id(&advertised, topics::PLAN).unwrap();
    let sub = serde_json::json!({"op": "subscribe", "subscriptions": [
        {"id": 1, "channelId": map}, {"id": 2, "channelId": plan}]});
    ws.send(Message::Text(sub.to_string().into())).unwrap();
    // The subscription is taken in before the demo starts.
    let settle = Instant::now() + Duration::from_millis(500);
    while Instant::now() < settle {
        let _ = ws.read();
    }
    let client = std::thread::spawn(move || {
        let mut got = [0u32; 3];
        let mut plan_json = None;
        let deadline = Instant::now() + Duration::from_secs(60);
        while Instant::now() < deadline && (got[1] == 0 || got[2] == 0) {
            match ws.read() {
                // Message data: opcode 1, subscription id (u32 LE), log
                // time (u64 LE), payload.
                Ok(Message::Binary(b)) if b.len() > 13 && b[0] == 1 => {
                    let id = u32::from_le_bytes([b[1], b[2], b[3], b[4]]) as usize;
                    if id < got.len() {
                        got[id] += 1;
                    }
                    if id == 2 {
                        plan_json = serde_json::from_slice::<serde_json::Value>(&b[13..]).ok();
                    }
                }
                Ok(_) => {}
                Err(tungstenite::Error::Io(e))
                    if matches!(
                        e.kind(),
                        std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                    ) => {}
                Err(e) => panic!("live view: {e}"),
            }
        }
        (got, plan_json)
    });
    let report = demo(0.0, rec.clone());
    let (got, plan_json) = client.join().unwrap();
    rec.finish().unwrap();
    assert!(report.reached_goal);
    assert!(got[1] > 0, "no map message: {got:?}");
    assert!(got[2] > 0, "no plan message: {got:?}");
    let p = plan_json.expect("a plan record");
    assert!(p["plan"]["expected_cost"].as_f64().unwrap() > 0.0, "{p}");
}
