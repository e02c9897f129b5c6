//! The live view and the recorded scene, as a viewer sees them: a client of
//! our own speaks the Foxglove WebSocket protocol (`foxglove.sdk.v1`: JSON
//! `serverInfo` and `advertise`, a JSON `subscribe`, binary message data:
//! opcode 1, subscription id u32 LE, log time u64 LE, the message) to the
//! console's server; a recording is read back with the `mcap` crate. The
//! tool frame the view publishes must be where the forward kinematics puts
//! the tool for the shape the console commands; a viewer that never reads
//! must not change the stream's timing.

mod common;
use common::live::{CutFile, Live};
use foxglove::Decode;
use foxglove::messages::{FrameTransforms, SceneUpdate};
use futures_util::{SinkExt, StreamExt};
use std::collections::BTreeMap;
use std::net::SocketAddr;
use std::time::{Duration, Instant};
use tendon::console::sequence::RunState;
use tendon::kinematics::tool_pose;
use tendon::link::protocol::PackState;
use tendon::math::{Pose, Rotation, Vec3};
use tendon::pack::serve::{Impairments, in_process};
use tendon::pack::{Pack, PackConfig};
use tendon::profile::{BUILTIN_TEXT, Profile};
use tokio_tungstenite::tungstenite::Message as WsMessage;
use tokio_tungstenite::tungstenite::client::IntoClientRequest;

type Socket = tokio_tungstenite::WebSocketStream<tokio_tungstenite::MaybeTlsStream<tokio::net::TcpStream>>;

/// The tests of this file share the machine's two cores with their consoles'
/// real-time streams: one at a time.
static ONE_AT_A_TIME: tokio::sync::Mutex<()> = tokio::sync::Mutex::const_new(());

#[derive(Debug, Clone)]
struct Advertised {
    topic: String,
    encoding: String,
    schema_name: String,
    schema_encoding: String,
}

/// A Foxglove WebSocket client: what the server said of itself and its channels.
struct Client {
    socket: Socket,
    info: serde_json::Value,
    channels: BTreeMap<u64, Advertised>,
    subscriptions: BTreeMap<u32, String>,
}

impl Client {
    async fn connect(address: SocketAddr) -> Client {
        let mut request = format!("ws://{address}").into_client_request().expect("a request");
        request.headers_mut().insert("Sec-WebSocket-Protocol", "foxglove.sdk.v1".parse().expect("a header"));
        let (socket, response) = tokio_tungstenite::connect_async(request).await.expect("the live view answers");
        assert_eq!(
            response.headers().get("Sec-WebSocket-Protocol").and_then(|v| v.to_str().ok()),
            Some("foxglove.sdk.v1")
        );
        let mut client =
            Client { socket, info: serde_json::Value::Null, channels: BTreeMap::new(), subscriptions: BTreeMap::new() };
        // serverInfo, then the channels' advertisement.
        let deadline = Instant::now() + Duration::from_secs(5);
        while client.info.is_null() || client.channels.is_empty() {
            assert!(Instant::now() < deadline, "no serverInfo and advertise within 5 s");
            client.read_one().await;
        }
        client
    }

    /// Read one WebSocket message; text ones are taken in; a binary one is
    /// returned as (topic, log time, message).
    async fn read_one(&mut self) -> Option<(String, u64, Vec<u8>)> {
        let next = tokio::time::timeout(Duration::from_secs(5), self.socket.next()).await;
        let message = next.expect("the server sends within 5 s").expect("open").expect("a message");
        match message {
            WsMessage::Text(text) => {
                let value: serde_json::Value = serde_json::from_str(&text).expect("JSON");
                match value["op"].as_str() {
                    Some("serverInfo") => self.info = value,
                    Some("advertise") => {
                        for c in value["channels"].as_array().expect("channels") {
                            let text = |k: &str| c[k].as_str().unwrap_or_default().to_string();
                            self.channels.insert(
                                c["id"].as_u64().expect("an id"),
                                Advertised {
                                    topic: text("topic"),
                                    encoding: text("encoding"),
                                    schema_name: text("schemaName"),
                                    schema_encoding: text("schemaEncoding"),
                                },
                            );
                        }
                    }
                    _ => {}
                }
                None
            }
            WsMessage::Binary(data) => {
                assert_eq!(data.first(), Some(&1), "message data is opcode 1");
                assert!(data.len() >= 13, "opcode, subscription id and log time");
                let id = u32::from_le_bytes(data[1..5].try_into().expect("4 bytes"));
                let time = u64::from_le_bytes(data[5..13].try_into().expect("8 bytes"));
                let topic = self.subscriptions.get(&id).expect("a subscription of ours").clone();
                Some((topic, time, data[13..].to_vec()))
            }
            _ => None,
        }
    }

    fn channel(&self, topic: &str) -> (u64, &Advertised) {
        self.channels.iter().find(|(_, c)| c.topic == topic).map(|(id, c)| (*id, c)).expect(topic)
    }

    async fn subscribe(&mut self, topics: &[&str]) {
        let mut subscriptions = Vec::new();
        for topic in topics {
            let (channel, _) = self.channel(topic);
            let id = u32::try_from(self.subscriptions.len()).expect("few");
            self.subscriptions.insert(id, topic.to_string());
            subscriptions.push(serde_json::json!({ "id": id, "channelId": channel }));
        }
        let request = serde_json::json!({ "op": "subscribe", "subscriptions": subscriptions });
        self.socket.send(WsMessage::Text(request.to_string().into())).await.expect("sent");
    }

    /// The next message on `topic` logged at or after `after` (ns).
    async fn next_on(&mut self, topic: &str, after: u64) -> Vec<u8> {
        let deadline = Instant::now() + Duration::from_secs(10);
        loop {
            assert!(Instant::now() < deadline, "nothing on {topic} within 10 s");
            if let Some((t, time, data)) = self.read_one().await
                && t == topic
                && time >= after
            {
                return data;
            }
        }
    }
}

fn now_ns() -> u64 {
    tendon::record::now_ns()
}

/// The pose of `child` in the robot frame, composed from the transforms (the
/// tree's root is `robot`). Foxglove's units are metres: mm here.
fn compose(frames: &FrameTransforms, child: &str) -> Pose {
    let by_child: BTreeMap<&str, _> = frames.transforms.iter().map(|t| (t.child_frame_id.as_str(), t)).collect();
    let mut pose = Pose::identity();
    let mut at = child;
    for _ in 0..16 {
        if at == "robot" {
            return pose;
        }
        let t = by_child.get(at).unwrap_or_else(|| panic!("no transform to {at}"));
        let (v, q) = (t.translation.expect("translation"), t.rotation.expect("rotation"));
        let parent = Pose::from_parts(
            Vec3::new(v.x * 1e3, v.y * 1e3, v.z * 1e3).into(),
            Rotation::from_quaternion(nalgebra::Quaternion::new(q.w, q.x, q.y, q.z)),
        );
        pose = parent * pose;
        at = t.parent_frame_id.as_str();
    }
    panic!("the frames of {child} do not reach the robot frame");
}

/// The tool frame `frames` publishes for arm 0 against the forward
/// kinematics of the shape the console commands. The view fits its shape to
/// the commanded counts, which are rounded: half a count is 1.9 um of cable
/// (16384 counts per turn of a 10 mm drum), which bends a section by up to
/// 1.9 um / 15 mm = 1.3e-4 rad (its smallest pitch radius), which moves a
/// tool point 574 mm from the base by up to 0.07 mm; nine cables fitted
/// together stay within 0.1 mm, and a milliradian.
fn assert_tool_frame_is_fk(frames: &FrameTransforms, profile: &Profile, goal: &tendon::shape::ArmShape) {
    let arm = &profile.arms[0];
    let published = compose(frames, &format!("{}/tool", arm.name));
    let fk = tool_pose(arm, goal);
    let error = (published.translation.vector - fk.translation.vector).norm();
    assert!(error < 0.1, "tool frame {:?} vs FK {:?}: {error} mm", published.translation, fk.translation);
    assert!(published.rotation.angle_to(&fk.rotation) < 1e-3);
}

/// A console with the in-process pack, the live view on a free port of this
/// machine, the arm armed and the short cut run to its end: the arm is bent.
/// The pack runs while its handle is kept.
async fn bent(record: Option<&std::path::Path>) -> (Live, SocketAddr, Profile, impl Sized) {
    let profile = Profile::builtin().expect("valid");
    let (link, running) = in_process(Pack::new(PackConfig::from_profile(&profile)), Impairments::default());
    let any_port: SocketAddr = "127.0.0.1:0".parse().expect("an address");
    let mut live = Live::start_viewed(profile.clone(), BUILTIN_TEXT, link, 1000.0, record, Some(any_port));
    let address = live.viewer.as_ref().and_then(|v| v.address()).expect("the live view listens");
    assert_ne!(address.port(), 0);
    live.until("telemetry", 2.0, |c| c.pack.is_some()).await;
    live.char('A');
    live.until("arming", 2.0, |c| c.pack.is_some_and(|t| t.state == PackState::Armed)).await;
    let cut = CutFile::new("viewed");
    live.load(&cut.0).await;
    live.char('r');
    live.until("the cut", 20.0, |c| c.sequence.as_ref().is_some_and(|r| r.state == RunState::Finished)).await;
    // Settled: nothing left of the last move.
    live.until("the arm at rest", 5.0, |c| !c.arms[0].in_motion()).await;
    (live, address, profile, running)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_live_view_shows_the_robot_where_the_forward_kinematics_puts_it() {
    let _turn = ONE_AT_A_TIME.lock().await;
    let (live, address, profile, _pack) = bent(None).await;
    let mut client = Client::connect(address).await;

    // Read-only: nothing a viewer could publish, call or set.
    let capabilities: Vec<&str> =
        client.info["capabilities"].as_array().into_iter().flatten().filter_map(|c| c.as_str()).collect();
    for forbidden in ["clientPublish", "parameters", "parametersSubscribe", "services", "assets"] {
        assert!(!capabilities.contains(&forbidden), "the server offers {forbidden}: {capabilities:?}");
    }
    // The robot's channels, in the SDK's well-known schemas.
    let expect = [
        ("/tendon/view/frames", "foxglove.FrameTransforms"),
        ("/tendon/view/left/commanded", "foxglove.SceneUpdate"),
        ("/tendon/view/left/measured", "foxglove.SceneUpdate"),
        ("/tendon/view/left/clearance", "foxglove.SceneUpdate"),
        ("/tendon/view/right/commanded", "foxglove.SceneUpdate"),
        ("/tendon/view/plan", "foxglove.SceneUpdate"),
        ("/tendon/view/trail", "foxglove.SceneUpdate"),
        ("/tendon/view/target", "foxglove.SceneUpdate"),
        ("/tendon/view/log", "foxglove.Log"),
    ];
    for (topic, schema) in expect {
        let (_, c) = client.channel(topic);
        assert_eq!((c.encoding.as_str(), c.schema_name.as_str()), ("protobuf", schema), "{topic}");
        assert_eq!(c.schema_encoding, "protobuf", "{topic}");
    }
    let (_, plot) = client.channel("/tendon/view/plot");
    assert_eq!((plot.encoding.as_str(), plot.schema_encoding.as_str()), ("json", "jsonschema"));

    client.subscribe(&["/tendon/view/frames", "/tendon/view/left/commanded", "/tendon/view/plot"]).await;
    let after = now_ns();
    let frames = FrameTransforms::decode(&client.next_on("/tendon/view/frames", 0).await[..]).expect("FrameTransforms");
    let goal = live.console().arms[0].shape;
    assert_tool_frame_is_fk(&frames, &profile, &goal);

    // The arm as the profile builds it: a disk at the base and one at each
    // of 14 + 12 + 10 segments' ends, 46, 43 and 40 mm across, then the tool.
    let scene = SceneUpdate::decode(&client.next_on("/tendon/view/left/commanded", 0).await[..]).expect("SceneUpdate");
    let body = scene.entities.iter().find(|e| e.id == "left/commanded/body").expect("the arm's body");
    assert_eq!(body.frame_id, "robot");
    assert_eq!(body.cylinders.len(), 1 + 14 + 12 + 10 + 1);
    let diameter_mm = |k: usize| body.cylinders[k].size.expect("size").x * 1e3;
    for (k, d) in [(0, 46.0), (14, 46.0), (15, 43.0), (26, 43.0), (27, 40.0), (36, 40.0)] {
        assert!((diameter_mm(k) - d).abs() < 1e-9, "disk {k}: {} mm", diameter_mm(k));
    }
    let centre = |k: usize| {
        let p = body.cylinders[k].pose.expect("pose").position.expect("position");
        Vec3::new(p.x, p.y, p.z) * 1e3
    };
    // Disks at their pitch: neighbours one chord of the arc apart, just under
    // the pitch (210/14, 180/12, 150/10 = 15 mm) for the gentle bends of a cut.
    for k in 0..36 {
        let chord = (centre(k + 1) - centre(k)).norm();
        assert!((14.9..=15.0 + 1e-9).contains(&chord), "disks {k}-{}: {chord} mm apart", k + 1);
    }
    // The body and the frames are one shape: the tool point is the tool
    // frame's offset (40 mm along the last disk's axis) from the last disk.
    let last = body.cylinders[36].pose.expect("pose");
    let q = last.orientation.expect("orientation");
    let axis = Rotation::from_quaternion(nalgebra::Quaternion::new(q.w, q.x, q.y, q.z)) * Vec3::z();
    let tool = centre(36) + axis * 40.0;
    let framed = compose(&frames, "left/tool").translation.vector;
    assert!((tool - framed).norm() < 1e-3, "{tool:?} vs {framed:?}");
    // Nine cables, each through every disk up to its section's last.
    let cables = scene.entities.iter().find(|e| e.id == "left/commanded/cables").expect("cables");
    let points: Vec<usize> = cables.lines.iter().map(|l| l.points.len()).collect();
    assert_eq!(points, [15, 15, 15, 27, 27, 27, 37, 37, 37]);

    // The plot: the measured tip within a millimetre of the commanded at rest.
    let plot: serde_json::Value =
        serde_json::from_slice(&client.next_on("/tendon/view/plot", after).await).expect("JSON");
    let error = plot["arms"][0]["tip_error_mm"].as_f64().expect("a tip error");
    assert!(error < 1.0, "{plot}");
    assert_eq!(plot["following_counts"].as_array().map(Vec::len), Some(19));
    layout_matches_the_view(&client, &plot);

    // Whatever a viewer sends moves nothing, and the view goes on.
    let commanded = live.console().commanded;
    let junk = [
        WsMessage::Text("not JSON at all".into()),
        WsMessage::Text(
            r#"{"op":"advertise","channels":[{"id":1,"topic":"/cmd","encoding":"json","schemaName":"x"}]}"#.into(),
        ),
        WsMessage::Binary(vec![1, 1, 0, 0, 0, b'{', b'}'].into()),
        WsMessage::Text(r#"{"op":"setParameters","parameters":[{"name":"rate","value":5}]}"#.into()),
        WsMessage::Text(r#"{"op":"callService","serviceId":1,"callId":1,"encoding":"json"}"#.into()),
        WsMessage::Binary(vec![0xff; 64].into()),
    ];
    for message in junk {
        client.socket.send(message).await.expect("sent");
    }
    tokio::time::sleep(Duration::from_millis(300)).await;
    let after_junk = live.console();
    assert_eq!(after_junk.commanded, commanded, "a viewer's messages moved the arm: {:?}", after_junk.log);
    let mut other = Client::connect(address).await;
    other.subscribe(&["/tendon/view/frames"]).await;
    other.next_on("/tendon/view/frames", 0).await;
    live.quit().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_recording_holds_the_same_scene() {
    let _turn = ONE_AT_A_TIME.lock().await;
    let file = std::env::temp_dir().join(format!("tendon-viewer-{}.mcap", std::process::id()));
    let (live, _, profile, _pack) = bent(Some(&file)).await;
    // A moment at rest, for frames of the resting shape (quitting stops the
    // arm, and its goal becomes where it is measured).
    tokio::time::sleep(Duration::from_millis(300)).await;
    let goal = live.console().arms[0].shape;
    let at_rest = now_ns();
    live.quit().await;

    let bytes = std::fs::read(&file).expect("the recording");
    let _ = std::fs::remove_file(&file);
    let mut last_frames = None;
    let mut frame_times = Vec::new();
    let mut counts: BTreeMap<String, usize> = BTreeMap::new();
    for message in mcap::MessageStream::new(&bytes).expect("MCAP") {
        let message = message.expect("a message");
        let topic = message.channel.topic.clone();
        *counts.entry(topic.clone()).or_default() += 1;
        if topic == "/tendon/view/frames" {
            frame_times.push(message.log_time);
        }
        if topic == "/tendon/view/frames" && message.log_time <= at_rest {
            let schema = message.channel.schema.as_ref().expect("a schema");
            assert_eq!((schema.name.as_str(), schema.encoding.as_str()), ("foxglove.FrameTransforms", "protobuf"));
            assert_eq!(message.channel.message_encoding, "protobuf");
            last_frames = Some(FrameTransforms::decode(&message.data[..]).expect("FrameTransforms"));
        }
        if topic == "/tendon/view/left/commanded" {
            let scene = SceneUpdate::decode(&message.data[..]).expect("SceneUpdate");
            assert!(scene.entities.iter().any(|e| e.id == "left/commanded/body"));
        }
    }
    assert_tool_frame_is_fk(&last_frames.expect("frames recorded"), &profile, &goal);
    // The view's messages are in chunks of their own, which readers of the
    // rest pass over by the chunk index.
    let summary = mcap::Summary::read(&bytes).expect("readable").expect("a summary");
    let mut view_chunks = 0;
    for chunk in &summary.chunk_indexes {
        let views: Vec<bool> = chunk
            .message_index_offsets
            .keys()
            .map(|id| summary.channels[id].topic.starts_with("/tendon/view/"))
            .collect();
        assert!(views.iter().all(|v| *v) || views.iter().all(|v| !*v), "a chunk mixes the view and the rest");
        view_chunks += usize::from(views.first() == Some(&true));
    }
    assert!(view_chunks > 0 && view_chunks < summary.chunk_indexes.len());
    // Beside the project's own channels, which report and replay read.
    for topic in ["/tendon/telemetry", "/tendon/setpoint", "/tendon/view/left/measured", "/tendon/view/plot"] {
        assert!(counts.get(topic).is_some_and(|&n| n > 0), "{topic}: {counts:?}");
    }
    // The scene at 30 a second at most, whatever the stream's 1000: over the
    // frames' own span (the stream on a busy machine sends fewer setpoints,
    // so they are no clock for it).
    let span_s = frame_times.last().zip(frame_times.first()).map_or(0.0, |(l, f)| (l - f) as f64 * 1e-9);
    let intervals = frame_times.len().saturating_sub(1) as f64;
    assert!(intervals <= span_s * 30.0 + 1.0, "{intervals} frame intervals in {span_s} s");
    assert!(intervals >= 10.0, "{intervals} frame intervals");
}

/// A message path of Foxglove's (`.arms[0].tip_error_mm`) in a JSON message.
fn resolve<'a>(value: &'a serde_json::Value, path: &str) -> Option<&'a serde_json::Value> {
    let mut at = value;
    for part in path.split('.').filter(|p| !p.is_empty()) {
        let (name, index) = match part.split_once('[') {
            Some((name, rest)) => (name, Some(rest.trim_end_matches(']').parse::<usize>().ok()?)),
            None => (part, None),
        };
        at = at.get(name)?;
        if let Some(i) = index {
            at = at.get(i)?;
        }
    }
    Some(at)
}

/// docs/foxglove-layout.json shows what the view sends: its 3D panel's
/// topics and its log's are advertised, and every plotted path is a number
/// in the plot channel's messages.
fn layout_matches_the_view(client: &Client, plot: &serde_json::Value) {
    let text =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/docs/foxglove-layout.json")).expect("the layout");
    let layout: serde_json::Value = serde_json::from_str(&text).expect("the layout is JSON");
    let panels = layout["configById"].as_object().expect("panels");
    let mut plotted = 0;
    for (id, config) in panels {
        if id.starts_with("3D!") {
            for topic in config["topics"].as_object().expect("3D topics").keys() {
                client.channel(topic);
            }
            assert_eq!(config["followTf"], "robot");
        } else if id.starts_with("Plot!") {
            for series in config["paths"].as_array().expect("plot paths") {
                let path = series["value"].as_str().expect("a path");
                let field = path.strip_prefix("/tendon/view/plot").unwrap_or_else(|| panic!("{id}: {path}"));
                let value = resolve(plot, field).unwrap_or_else(|| panic!("{id}: {path} is not in {plot}"));
                assert!(value.is_number(), "{id}: {path} is {value}");
                plotted += 1;
            }
        } else if id.starts_with("RosOut!") {
            let (_, log) = client.channel(config["topicToRender"].as_str().expect("a topic"));
            assert_eq!(log.schema_name, "foxglove.Log");
        }
    }
    assert!(plotted >= 30, "{plotted} series");
    // Every panel placed in the mosaic is configured.
    fn leaves(node: &serde_json::Value, out: &mut Vec<String>) {
        match node {
            serde_json::Value::String(id) => out.push(id.clone()),
            n => {
                leaves(&n["first"], out);
                leaves(&n["second"], out);
            }
        }
    }
    let mut placed = Vec::new();
    leaves(&layout["layout"], &mut placed);
    for id in &placed {
        assert!(panels.contains_key(id), "{id} is placed but not configured");
    }
    assert_eq!(placed.len(), panels.len());
}

/// The stream's tick intervals, from the setpoints' log times in a recording
/// (each taken at its tick): the 99th percentile, ms.
fn tick_p99_ms(file: &std::path::Path) -> (f64, usize) {
    let bytes = std::fs::read(file).expect("the recording");
    let mut times: Vec<u64> = mcap::MessageStream::new(&bytes)
        .expect("MCAP")
        .filter_map(Result::ok)
        .filter(|m| m.channel.topic == "/tendon/setpoint")
        .map(|m| m.log_time)
        .collect();
    times.sort_unstable();
    let mut gaps: Vec<f64> = times.windows(2).map(|w| (w[1] - w[0]) as f64 * 1e-6).collect();
    gaps.sort_by(f64::total_cmp);
    let p99 = gaps.get(gaps.len() * 99 / 100).copied().unwrap_or(f64::NAN);
    (p99, gaps.len())
}

/// The short cut run with the live view on, recorded; `stalled` has a viewer
/// subscribe to every channel and then never read, while another reads.
async fn run_cut(stalled: bool) -> (f64, usize, u64) {
    let profile = Profile::builtin().expect("valid");
    let (link, _running) = in_process(Pack::new(PackConfig::from_profile(&profile)), Impairments::default());
    let file = std::env::temp_dir().join(format!("tendon-viewer-stall-{}-{stalled}.mcap", std::process::id()));
    let _ = std::fs::remove_file(&file);
    let any_port: SocketAddr = "127.0.0.1:0".parse().expect("an address");
    let mut live = Live::start_viewed(profile, BUILTIN_TEXT, link, 1000.0, Some(&file), Some(any_port));
    let address = live.viewer.as_ref().and_then(|v| v.address()).expect("the live view listens");
    live.until("telemetry", 2.0, |c| c.pack.is_some()).await;
    let mut clients = Vec::new();
    if stalled {
        // Subscribed to everything, then never read again: its socket's
        // buffers fill, then the server's queue for it.
        let mut staller = Client::connect(address).await;
        let topics: Vec<String> = staller.channels.values().map(|c| c.topic.clone()).collect();
        staller.subscribe(&topics.iter().map(String::as_str).collect::<Vec<_>>()).await;
        clients.push(staller);
    }
    live.char('A');
    live.until("arming", 2.0, |c| c.pack.is_some_and(|t| t.state == PackState::Armed)).await;
    let cut = CutFile::new("stall");
    live.load(&cut.0).await;
    live.char('r');
    let mut reader = Client::connect(address).await;
    reader.subscribe(&["/tendon/view/frames", "/tendon/view/left/commanded"]).await;
    let mut read = 0u64;
    let deadline = Instant::now() + Duration::from_secs(20);
    while !live.console().sequence.as_ref().is_some_and(|r| r.state == RunState::Finished) {
        assert!(Instant::now() < deadline, "the cut did not finish in 20 s");
        if reader.read_one().await.is_some() {
            read += 1;
        }
    }
    let skipped = live.viewer.as_ref().map_or(0, |v| v.view().skipped);
    assert_eq!(skipped, 0, "the viewer's thread fell behind the stream");
    live.quit().await;
    drop(clients);
    let (p99, ticks) = tick_p99_ms(&file);
    let _ = std::fs::remove_file(&file);
    (p99, ticks, read)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_viewer_that_never_reads_does_not_change_the_stream_timing() {
    let _turn = ONE_AT_A_TIME.lock().await;
    let (free, free_ticks, _) = run_cut(false).await;
    let (stalled, stalled_ticks, read) = run_cut(true).await;
    eprintln!(
        "tick p99 {free:.3} ms without a stalled viewer ({free_ticks} ticks), {stalled:.3} ms with one \
         ({stalled_ticks} ticks); the other viewer read {read} messages"
    );
    assert!(free_ticks > 3000 && stalled_ticks > 3000);
    // One-sided: the machine's own noise may make either run the slower; a
    // stalled viewer must not make the stream later by a millisecond.
    assert!(stalled - free < 1.0, "p99 {stalled} ms with a stalled viewer, {free} ms without");
    // The reading viewer was served all along: the cut takes seconds, at 30 frames a second.
    assert!(read > 60, "{read}");
}

#[test]
fn a_port_in_use_is_refused_in_words() {
    let taken = std::net::TcpListener::bind("127.0.0.1:0").expect("a port");
    let address = taken.local_addr().expect("its address");
    let profile = std::sync::Arc::new(Profile::builtin().expect("valid"));
    let refused = tendon::viewer::live::Viewer::start(profile, Some(address), None).expect_err("the port is taken");
    let text = refused.to_string();
    assert!(text.starts_with(&format!("cannot start the Foxglove live view on {address}:")), "{text}");
    assert!(text.contains("give --foxglove a free port"), "{text}");
}
