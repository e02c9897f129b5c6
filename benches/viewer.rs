//! The view's costs, printed:
//! - building the scene: time and bytes per sample with both arms moving
//!   (every group changes) and at rest (the frames and the plot only);
//! - the scene's share of a recording: a recording of the scene alone for
//!   `TENDON_BENCH_MINUTES` (default 10) of both arms moving, scaled to an
//!   hour, beside the 425 MB an hour of 1 kHz setpoints and telemetry take;
//! - the console's CPU (the real binary in a 200x60 tmux terminal, a mock
//!   pack in another process, the sample-removal cut running) without the
//!   live view, with it and no viewer, and with one viewer reading every
//!   channel (this bench again, in a process of its own). Needs tmux.

use std::net::SocketAddr;
use std::process::Command;
use std::sync::Arc;
use std::time::{Duration, Instant};
use tendon::link::protocol::MOTORS;
use tendon::motion::counts_of;
use tendon::motors::arm_motors;
use tendon::profile::Profile;
use tendon::shape::ArmShape;
use tendon::viewer::sample::{ArmSample, ViewSample};
use tendon::viewer::scene::Scene;

/// Both arms sweeping their bends at time `t`, s: every group of the scene changes.
fn moving(profile: &Profile, t: f64, said: u64) -> ViewSample {
    let mut commanded = [0i32; MOTORS];
    let mut arms = Vec::new();
    for (i, arm) in profile.arms.iter().enumerate() {
        let w = 0.3 + 0.1 * i as f64;
        let shape = ArmShape::from_theta_phi(std::array::from_fn(|s| {
            (0.3 + 0.2 * (w * t + s as f64).sin(), 0.5 * t + s as f64)
        }));
        if let Some(motors) = arm_motors(profile, arm) {
            let counts = counts_of(arm, &motors, &tendon::cables::straight_lengths(arm), &shape);
            for (c, m) in motors.iter().enumerate() {
                commanded[usize::from(m.id) - 1] = counts[c].round() as i32;
            }
        }
        let target = tendon::ik::Target::from_pose(&tendon::kinematics::tool_pose(arm, &shape));
        arms.push(ArmSample { goal: shape, measured: Some(shape), target });
    }
    ViewSample {
        time_ns: 1_800_000_000_000_000_000 + (t * 1e9) as u64,
        arms,
        commanded,
        measured: Some(commanded.map(|c| c + 2)),
        pack_state: Some("Armed".into()),
        armed: true,
        spindle_rpm: 9000.0,
        spindle_measured_rpm: Some(8990.0),
        round_trip_ms: Some(1.2),
        sent: (t * 1000.0) as u64,
        received: (t * 1000.0) as u64,
        lost: 0,
        plan: None,
        planned: None,
        said,
        messages: Vec::new(),
    }
}

/// The left tool point's mean speed over `n` samples of `pace`, mm/s.
fn tip_speed(profile: &Profile, pace: f64, n: u32) -> f64 {
    let tip = |k: u32| {
        let s = moving(profile, f64::from(k) / 30.0 * pace, 0);
        tendon::kinematics::tool_pose(&profile.arms[0], &s.arms[0].goal).translation.vector
    };
    (1..n).map(|k| (tip(k) - tip(k - 1)).norm()).sum::<f64>() / (f64::from(n - 1) / 30.0)
}

/// Both arms moving at `pace` (1: rapid sweeps; 1/15: about a cut's feed).
fn build_cost(profile: &Arc<Profile>, pace: f64, what: &str) {
    let mut scene = Scene::new(profile.clone());
    let n: u32 = 900;
    let (mut bytes, mut messages) = (0usize, 0usize);
    let start = Instant::now();
    for k in 0..n {
        let out = scene.update(&moving(profile, f64::from(k) / 30.0 * pace, 0));
        messages += out.len();
        bytes += out.iter().map(|m| m.data.len()).sum::<usize>();
    }
    let per = start.elapsed().as_secs_f64() / f64::from(n);
    println!(
        "scene, both arms moving {what} (left tool point {:.1} mm/s): {:.2} ms to build a sample, {:.1} messages, \
         {:.1} KB ({:.2} MB/s at 30 a second)",
        tip_speed(profile, pace, n),
        per * 1e3,
        messages as f64 / f64::from(n),
        bytes as f64 / f64::from(n) / 1e3,
        bytes as f64 / f64::from(n) * 30.0 / 1e6
    );
}

fn build_cost_at_rest(profile: &Arc<Profile>) {
    let mut scene = Scene::new(profile.clone());
    let n: u32 = 900;
    let still = moving(profile, 0.0, 0);
    let mut bytes = 0usize;
    let start = Instant::now();
    for k in 0..n {
        let mut s = still.clone();
        s.time_ns += u64::from(k) * 33_333_333;
        bytes += scene.update(&s).iter().map(|m| m.data.len()).sum::<usize>();
    }
    let per = start.elapsed().as_secs_f64() / f64::from(n);
    println!(
        "scene, at rest: {:.2} ms a sample, {:.2} KB a sample (every group again each 5 s)",
        per * 1e3,
        bytes as f64 / f64::from(n) / 1e3
    );
}

fn recording_size(profile: &Arc<Profile>, pace: f64, what: &str) {
    let minutes: u64 = std::env::var("TENDON_BENCH_MINUTES").ok().and_then(|m| m.parse().ok()).unwrap_or(10);
    let file = std::env::temp_dir().join("tendon-bench-scene.mcap");
    let _ = std::fs::remove_file(&file);
    let about = tendon::record::SessionRecord {
        version: "bench".into(),
        link: "bench".into(),
        profile_source: "built-in".into(),
        profile_toml: tendon::profile::BUILTIN_TEXT.into(),
    };
    let recorder = tendon::record::Recorder::start(&file, about, tendon::record::QUEUE).expect("a recording");
    let mut scene = Scene::new(profile.clone());
    let samples = minutes * 60 * 30;
    let start = Instant::now();
    let mut queued = 0u64;
    for k in 0..samples {
        for m in scene.update(&moving(profile, k as f64 / 30.0 * pace, 0)) {
            // As fast as the writer takes them, nothing dropped.
            while queued > recorder.view().written + (tendon::record::QUEUE as u64) / 2 {
                std::thread::sleep(Duration::from_micros(500));
            }
            let time = m.time_ns;
            recorder.record_at(time, tendon::record::Record::View(m));
            queued += 1;
        }
    }
    recorder.finish();
    let view = recorder.view();
    let size = std::fs::metadata(&file).map_or(0, |m| m.len()) as f64;
    println!(
        "recording the scene, both arms moving {what} all the time: {:.0} MB for {minutes} minutes, {:.0} MB an hour \
         ({} messages, {} dropped, written in {:.1} s)",
        size / 1e6,
        size / 1e6 * 60.0 / minutes as f64,
        view.written,
        view.dropped,
        start.elapsed().as_secs_f64()
    );
    let _ = std::fs::remove_file(&file);
}

/// What of a recording is the scene: its messages' bytes against the rest's.
fn scene_share(file: &std::path::Path) {
    let Ok(bytes) = std::fs::read(file) else { return };
    let Ok(messages) = mcap::MessageStream::new(&bytes) else { return };
    let (mut scene, mut rest, mut first, mut last) = (0usize, 0usize, u64::MAX, 0u64);
    for m in messages.flatten() {
        if tendon::viewer::topic::is_view(&m.channel.topic) {
            scene += m.data.len();
        } else {
            rest += m.data.len();
        }
        first = first.min(m.log_time);
        last = last.max(m.log_time);
    }
    let hours = last.saturating_sub(first) as f64 * 1e-9 / 3600.0;
    println!(
        "  a recording of the sample-removal cut ({:.0} s): {:.1} MB, {:.0} MB an hour; uncompressed, the scene's \
         messages {:.0} MB an hour, the rest {:.0} MB an hour",
        hours * 3600.0,
        bytes.len() as f64 / 1e6,
        bytes.len() as f64 / 1e6 / hours,
        scene as f64 / 1e6 / hours,
        rest as f64 / 1e6 / hours
    );
}

fn cpu_seconds(pid: &str) -> Option<f64> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    let rest = stat.rsplit_once(')')?.1;
    let fields: Vec<&str> = rest.split_whitespace().collect();
    let ticks: f64 = fields.get(11)?.parse::<f64>().ok()? + fields.get(12)?.parse::<f64>().ok()?;
    Some(ticks / 100.0)
}

/// The console's CPU over ten seconds of the sample-removal cut, started
/// with `args`; with `viewer`, a viewer (this bench, re-run) reads the live
/// view at `viewer` all along.
fn console_cpu(args: &str, viewer: Option<SocketAddr>) -> Option<f64> {
    static RUN: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
    let run = RUN.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let socket = format!("tendon-view-{}-{run}", std::process::id());
    let tmux = |args: &[&str]| Command::new("tmux").arg("-L").arg(&socket).args(args).output();
    let log = std::env::temp_dir().join("tendon-view-bench.log");
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/profiles/paths/sample-removal.toml");
    let command = format!("{} --log {} {args} --path {path}", env!("CARGO_BIN_EXE_tendon"), log.display());
    let started = tmux(&["new-session", "-d", "-s", "view", "-x", "200", "-y", "60", &command]);
    if !started.is_ok_and(|o| o.status.success()) {
        return None;
    }
    std::thread::sleep(Duration::from_secs(3));
    let _ = tmux(&["send-keys", "-t", "view", "A"]);
    std::thread::sleep(Duration::from_secs(1));
    let _ = tmux(&["send-keys", "-t", "view", "r"]);
    let mut client = viewer.and_then(|a| {
        Command::new(std::env::current_exe().ok()?).env("TENDON_BENCH_VIEWER", a.to_string()).spawn().ok()
    });
    std::thread::sleep(Duration::from_secs(2));
    let pid = tmux(&["display-message", "-p", "-t", "view", "#{pane_pid}"])
        .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string())
        .unwrap_or_default();
    let before = cpu_seconds(&pid);
    let started = Instant::now();
    std::thread::sleep(Duration::from_secs(10));
    let after = cpu_seconds(&pid);
    let wall = started.elapsed().as_secs_f64();
    let _ = tmux(&["send-keys", "-t", "view", "q"]);
    std::thread::sleep(Duration::from_millis(500));
    let _ = tmux(&["kill-server"]);
    if let Some(c) = &mut client {
        let _ = c.kill();
        let _ = c.wait();
    }
    Some(100.0 * (after? - before?) / wall)
}

/// The viewer: subscribe to every channel and read as Foxglove would.
fn be_a_viewer(address: &str) {
    use futures_util::{SinkExt, StreamExt};
    use tokio_tungstenite::tungstenite::Message;
    use tokio_tungstenite::tungstenite::client::IntoClientRequest;
    let Ok(runtime) = tokio::runtime::Builder::new_current_thread().enable_all().build() else { return };
    runtime.block_on(async {
        let Ok(mut request) = format!("ws://{address}").into_client_request() else { return };
        let Ok(protocol) = "foxglove.sdk.v1".parse() else { return };
        request.headers_mut().insert("Sec-WebSocket-Protocol", protocol);
        // The console may still be starting.
        let mut socket = None;
        for _ in 0..50 {
            if let Ok((s, _)) = tokio_tungstenite::connect_async(request.clone()).await {
                socket = Some(s);
                break;
            }
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
        let Some(mut socket) = socket else { return };
        let (mut messages, mut bytes, start, mut told) = (0u64, 0u64, Instant::now(), false);
        while let Some(Ok(message)) = socket.next().await {
            match message {
                Message::Text(text) => {
                    let Ok(value) = serde_json::from_str::<serde_json::Value>(&text) else { continue };
                    if value["op"] == "advertise" {
                        let subscriptions: Vec<serde_json::Value> = value["channels"]
                            .as_array()
                            .into_iter()
                            .flatten()
                            .enumerate()
                            .map(|(i, c)| serde_json::json!({ "id": i, "channelId": c["id"] }))
                            .collect();
                        let subscribe = serde_json::json!({ "op": "subscribe", "subscriptions": subscriptions });
                        let _ = socket.send(Message::Text(subscribe.to_string().into())).await;
                    }
                }
                Message::Binary(data) => {
                    messages += 1;
                    bytes += data.len() as u64;
                }
                _ => {}
            }
            if !told && start.elapsed() > Duration::from_secs(9) {
                told = true;
                println!(
                    "  the viewer took {:.0} messages/s, {:.2} MB/s",
                    messages as f64 / start.elapsed().as_secs_f64(),
                    bytes as f64 / 1e6 / start.elapsed().as_secs_f64()
                );
            }
        }
    });
}

fn main() {
    if let Ok(address) = std::env::var("TENDON_BENCH_VIEWER") {
        be_a_viewer(&address);
        return;
    }
    let profile = Arc::new(Profile::builtin().expect("the built-in profile"));
    build_cost(&profile, 1.0, "in rapid sweeps");
    build_cost(&profile, 1.0 / 15.0, "at about a cut's feed");
    build_cost_at_rest(&profile);
    recording_size(&profile, 1.0, "in rapid sweeps");
    recording_size(&profile, 1.0 / 15.0, "at about a cut's feed");
    let port = 47_000 + std::process::id() % 1000;
    let view_port = port + 1000;
    let pack = Command::new(env!("CARGO_BIN_EXE_tendon")).args(["mock", "--udp", &format!("127.0.0.1:{port}")]).spawn();
    let Ok(mut pack) = pack else { return };
    std::thread::sleep(Duration::from_millis(300));
    let file = std::env::temp_dir().join("tendon-view-bench.mcap");
    let live: SocketAddr = format!("127.0.0.1:{view_port}").parse().expect("an address");
    let runs = [
        ("not recording, no live view (no scene built)", "--no-record".to_string(), None),
        ("recording (the scene built and recorded), no live view", format!("--record {}", file.display()), None),
        ("recording, live view, no viewer", format!("--record {} --foxglove {live}", file.display()), None),
        (
            "recording, live view, one viewer reading every channel",
            format!("--record {} --foxglove {live}", file.display()),
            Some(live),
        ),
    ];
    // Three runs of each, interleaved, for the machine's noise: their median.
    let mut cpu: Vec<Vec<f64>> = vec![Vec::new(); runs.len()];
    for _ in 0..3 {
        for (k, (_, args, viewer)) in runs.iter().enumerate() {
            let _ = std::fs::remove_file(&file);
            if let Some(p) = console_cpu(&format!("--link udp://127.0.0.1:{port} {args}"), *viewer) {
                cpu[k].push(p);
            }
            if k == 1 {
                scene_share(&file);
            }
        }
    }
    for ((what, _, _), mut c) in runs.iter().zip(cpu) {
        c.sort_by(f64::total_cmp);
        match c.get(c.len() / 2) {
            Some(p) => println!("console running the sample-removal cut, {what}: {p:.1}% of one core (runs: {c:.1?})"),
            None => println!("console CPU, {what}: skipped (needs tmux and /proc)"),
        }
    }
    let _ = std::fs::remove_file(&file);
    let _ = pack.kill();
    let _ = pack.wait();
}
