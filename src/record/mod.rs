//! Session recording: everything the console sends, receives and is told, in an
//! MCAP file of JSON messages with JSON schemas, so that standard robotics log
//! viewers (Foxglove, PlotJuggler) open it without any tool of ours.
//!
//! Writing never blocks the robot: the console hands records to a bounded queue
//! and a thread of its own writes them. A full queue (a stalled disk) drops the
//! record and counts it, and the console shows the count. Every second the
//! thread closes its chunk and flushes, so a console killed outright leaves a
//! file readable up to the last second.

pub mod chunks;
pub mod read;
pub mod report;
mod schema;

use crate::link::protocol::{MOTORS, Setpoint, Telemetry};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, SyncSender, TryRecvError, TrySendError, sync_channel};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

/// Records queued at most: four seconds at 1 kHz each way.
pub const QUEUE: usize = 8192;
/// How often the writer closes its chunk and flushes.
const FLUSH_EVERY: Duration = Duration::from_secs(1);
/// How often the writer takes what has queued (a fifth of the queue at 2 kHz).
const POLL_EVERY: Duration = Duration::from_millis(10);

/// The channels, by topic. Each message is one JSON object of its schema.
pub mod topic {
    pub const SESSION: &str = "/tendon/session";
    pub const SETPOINT: &str = "/tendon/setpoint";
    pub const TELEMETRY: &str = "/tendon/telemetry";
    pub const ACTION: &str = "/tendon/action";
    pub const LOG: &str = "/tendon/log";
    pub const LINK: &str = "/tendon/link";
    pub const PLAN: &str = "/tendon/plan";
    pub const RUN: &str = "/tendon/run";
    pub const ALL: [&str; 8] = [SESSION, SETPOINT, TELEMETRY, ACTION, LOG, LINK, PLAN, RUN];
}

/// Once, first: what the session ran with.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq, schemars::JsonSchema)]
pub struct SessionRecord {
    pub version: String,
    pub link: String,
    pub profile_source: String,
    /// The profile's TOML, whole, so that the recording explains itself.
    pub profile_toml: String,
}

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq, schemars::JsonSchema)]
pub struct SetpointRecord {
    /// The frame's sequence in its session (48 bits).
    pub sequence: u64,
    pub time_us: u64,
    pub positions: Vec<i32>,
    pub spindle_rpm: u16,
    pub motion_enabled: bool,
}

/// One telemetry frame. Per-motor values are arrays indexed by motor id - 1
/// (motors 1 to 19), compact enough for an hour at 1 kHz, and plotted as
/// `position[4]` and the like by the viewers.
#[derive(Debug, Clone, Default, Serialize, Deserialize, PartialEq, schemars::JsonSchema)]
pub struct TelemetryRecord {
    pub sequence: u64,
    pub time_us: u64,
    pub last_setpoint: u64,
    /// Frames the pack has refused since it started. Absent from recordings
    /// of protocol version 1.
    #[serde(default)]
    pub refused: u32,
    /// The pack: Idle, Armed, Stopping or Fault.
    pub state: String,
    pub spindle_rpm: u16,
    /// Encoder counts.
    pub position: Vec<i32>,
    /// What the console was commanding when the frame arrived, counts.
    pub commanded: Vec<i32>,
    pub velocity: Vec<i32>,
    pub current_ma: Vec<i16>,
    pub temperature_c: Vec<f64>,
    /// 0 disabled, 1 ready, 2 enabled, 3 quick-stop, 4 fault.
    pub motor_state: Vec<u8>,
    /// Error bits (docs/protocol.md).
    pub errors: Vec<u16>,
}

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq, schemars::JsonSchema)]
pub struct ActionRecord {
    pub action: String,
    pub key: String,
}

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq, schemars::JsonSchema)]
pub struct LogRecord {
    /// Seconds since the console started, as its message log shows.
    pub console_time_s: f64,
    pub text: String,
    /// As the console said it: `info`, `warning` or `fault`. Absent in
    /// recordings made before it was recorded.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schemars(with = "crate::console::said::Severity")]
    pub severity: Option<crate::console::said::Severity>,
}

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq, schemars::JsonSchema)]
pub struct LinkRecord {
    /// `lost`, `back`, or `stats` (once a second).
    pub event: String,
    pub sent: u64,
    pub received: u64,
    pub lost: u64,
    pub stale: u64,
    /// Sessions started with the pack (each a hello and its welcome). Older
    /// recordings counted resyncs of the sequence here.
    #[serde(default, alias = "resyncs")]
    pub sessions: u64,
    pub errors: BTreeMap<String, u64>,
    pub round_trip_ms: Option<f64>,
}

/// A sequence loaded: its plan, point by point.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq, schemars::JsonSchema)]
pub struct PlanRecord {
    pub path: String,
    pub name: String,
    pub passed: bool,
    pub failure: Option<String>,
    pub stages: Vec<String>,
    /// [time_s, arm, stage, x, y, z] per planned point.
    pub points: Vec<[f64; 6]>,
}

/// The run, 20 times a second while a sequence is loaded.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq, schemars::JsonSchema)]
pub struct RunRecord {
    pub state: String,
    pub clock_s: f64,
    pub stage: usize,
    pub arm: usize,
    pub planned_mm: [f64; 3],
    /// Why the run halted, while it is halted (absent from older recordings,
    /// and while it is not).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub halted: Option<String>,
}

/// One record for the file.
#[derive(Debug, Clone, PartialEq)]
pub enum Record {
    Session(SessionRecord),
    Setpoint(SetpointRecord),
    Telemetry(TelemetryRecord),
    Action(ActionRecord),
    Log(LogRecord),
    Link(LinkRecord),
    Plan(PlanRecord),
    Run(RunRecord),
    /// A message of the Foxglove scene, encoded (`crate::viewer`).
    View(crate::viewer::ViewMessage),
}

impl Record {
    fn topic(&self) -> &str {
        match self {
            Record::Session(_) => topic::SESSION,
            Record::Setpoint(_) => topic::SETPOINT,
            Record::Telemetry(_) => topic::TELEMETRY,
            Record::Action(_) => topic::ACTION,
            Record::Log(_) => topic::LOG,
            Record::Link(_) => topic::LINK,
            Record::Plan(_) => topic::PLAN,
            Record::Run(_) => topic::RUN,
            Record::View(m) => &m.topic,
        }
    }

    /// The message's bytes: ours as JSON, the view's as encoded already.
    fn data(self) -> serde_json::Result<Vec<u8>> {
        match self {
            Record::Session(r) => serde_json::to_vec(&r),
            Record::Setpoint(r) => serde_json::to_vec(&r),
            Record::Telemetry(r) => serde_json::to_vec(&r),
            Record::Action(r) => serde_json::to_vec(&r),
            Record::Log(r) => serde_json::to_vec(&r),
            Record::Link(r) => serde_json::to_vec(&r),
            Record::Plan(r) => serde_json::to_vec(&r),
            Record::Run(r) => serde_json::to_vec(&r),
            Record::View(m) => Ok(m.data),
        }
    }

    pub fn setpoint(sequence: u64, s: &Setpoint) -> Record {
        Record::Setpoint(SetpointRecord {
            sequence,
            time_us: s.time_us,
            positions: s.positions.to_vec(),
            spindle_rpm: s.spindle_rpm,
            motion_enabled: s.flags & crate::link::protocol::MOTION_ENABLED != 0,
        })
    }

    pub fn telemetry(sequence: u64, t: &Telemetry, commanded: &[i32; MOTORS]) -> Record {
        Record::Telemetry(TelemetryRecord {
            sequence,
            time_us: t.time_us,
            last_setpoint: t.last_setpoint,
            refused: t.refused,
            state: format!("{:?}", t.state),
            spindle_rpm: t.spindle_rpm,
            position: t.motors.iter().map(|m| m.position).collect(),
            commanded: commanded.to_vec(),
            velocity: t.motors.iter().map(|m| m.velocity).collect(),
            current_ma: t.motors.iter().map(|m| m.current_ma).collect(),
            temperature_c: t.motors.iter().map(|m| f64::from(m.temperature_decidegrees) / 10.0).collect(),
            motor_state: t.motors.iter().map(|m| m.state as u8).collect(),
            errors: t.motors.iter().map(|m| m.errors).collect(),
        })
    }
}

/// What the screen shows of the recording.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RecordingView {
    pub path: String,
    pub written: u64,
    pub dropped: u64,
    /// Why it stopped, if it did.
    pub failed: Option<String>,
}

#[derive(Debug, Default)]
struct Counters {
    written: AtomicU64,
    dropped: AtomicU64,
    stopped: AtomicBool,
    failed: Mutex<Option<String>>,
}

/// The console's end of the recording.
#[derive(Debug)]
pub struct Recorder {
    path: PathBuf,
    tx: Mutex<Option<SyncSender<(u64, Record)>>>,
    counters: Arc<Counters>,
    thread: Mutex<Option<std::thread::JoinHandle<()>>>,
}

/// Nanoseconds since the UNIX epoch: MCAP's log time.
pub fn now_ns() -> u64 {
    SystemTime::now().duration_since(UNIX_EPOCH).map_or(0, |d| d.as_nanos() as u64)
}

/// Where recordings go by default: `recordings/` in the user's data directory,
/// one file per session named by its start (UTC): see `new_session_path`.
pub fn default_path() -> Option<PathBuf> {
    let dir = dirs::data_dir()?.join("tendon").join("recordings");
    std::fs::create_dir_all(&dir).ok()?;
    Some(new_session_path(&dir))
}

/// A file name in `dir` that no recording has yet: the start to the millisecond
/// (UTC), `session-20261216-142039.123.mcap`, and `-2`, `-3`, ... after it when
/// a console started in the same millisecond took that name. A console restarted
/// after a crash must not reuse its predecessor's name: the crash is in that file.
pub fn new_session_path(dir: &Path) -> PathBuf {
    let stamp = chrono::Utc::now().format("%Y%m%d-%H%M%S%.3f");
    let free = |name: String| Some(dir.join(name)).filter(|p| std::fs::symlink_metadata(p).is_err());
    free(format!("session-{stamp}.mcap"))
        .or_else(|| (2..).find_map(|n| free(format!("session-{stamp}-{n}.mcap"))))
        .expect("a free name among unboundedly many")
}

/// Open a new recording file; one that exists already is never truncated (the
/// error is `AlreadyExists`).
fn create_new(path: &Path) -> std::io::Result<std::fs::File> {
    std::fs::OpenOptions::new().write(true).create_new(true).open(path)
}

impl Recorder {
    /// Create the file, which must not exist yet, and start the writer thread.
    /// `queue` bounds what may wait.
    pub fn start(path: &Path, session: SessionRecord, queue: usize) -> std::io::Result<Recorder> {
        let file = create_new(path)?;
        let options = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            .profile("")
            .library(format!("tendon {}", env!("CARGO_PKG_VERSION")));
        let writer = options.create(std::io::BufWriter::new(file)).map_err(std::io::Error::other)?;
        let (tx, rx) = sync_channel(queue);
        let counters = Arc::new(Counters::default());
        let thread_counters = counters.clone();
        let thread = std::thread::Builder::new()
            .name("recorder".into())
            .spawn(move || write_loop(writer, rx, &thread_counters))?;
        let recorder =
            Recorder { path: path.to_path_buf(), tx: Mutex::new(Some(tx)), counters, thread: Mutex::new(Some(thread)) };
        recorder.record(Record::Session(session));
        Ok(recorder)
    }

    /// Queue a record; never waits. Counted as dropped when the queue is full
    /// or the writer has stopped.
    pub fn record(&self, record: Record) {
        self.record_at(now_ns(), record);
    }

    /// Queue a record made at `log_time` (ns since the UNIX epoch) rather
    /// than now: recordings made for tests and benchmarks span the time they
    /// stand for, not the time it took to write them.
    pub fn record_at(&self, log_time: u64, record: Record) {
        let guard = self.tx.lock().unwrap_or_else(|p| p.into_inner());
        let Some(tx) = guard.as_ref() else { return };
        match tx.try_send((log_time, record)) {
            Ok(()) => {}
            Err(TrySendError::Full(_) | TrySendError::Disconnected(_)) => {
                self.counters.dropped.fetch_add(1, Ordering::Relaxed);
            }
        }
    }

    pub fn view(&self) -> RecordingView {
        RecordingView {
            path: self.path.display().to_string(),
            written: self.counters.written.load(Ordering::Relaxed),
            dropped: self.counters.dropped.load(Ordering::Relaxed),
            failed: self.counters.failed.lock().unwrap_or_else(|p| p.into_inner()).clone(),
        }
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Write what is queued, close the file (with its summary), and wait for it.
    pub fn finish(&self) {
        self.tx.lock().unwrap_or_else(|p| p.into_inner()).take();
        if let Some(thread) = self.thread.lock().unwrap_or_else(|p| p.into_inner()).take() {
            let _ = thread.join();
        }
    }
}

impl Drop for Recorder {
    fn drop(&mut self) {
        self.finish();
    }
}

/// The file's end of the writer thread: its channels and sequence.
struct Out<'a> {
    writer: mcap::Writer<std::io::BufWriter<std::fs::File>>,
    channels: BTreeMap<String, u16>,
    sequence: u32,
    counters: &'a Counters,
}

impl Out<'_> {
    fn stopped(&self) -> bool {
        self.counters.stopped.load(Ordering::Relaxed)
    }

    fn fail(&self, why: String) {
        tracing::warn!(why, "recording stopped");
        self.counters.stopped.store(true, Ordering::Relaxed);
        *self.counters.failed.lock().unwrap_or_else(|p| p.into_inner()) = Some(why);
    }

    /// One record, on its channel (added on first use).
    fn write(&mut self, log_time: u64, record: Record) {
        if self.stopped() {
            self.counters.dropped.fetch_add(1, Ordering::Relaxed);
            return;
        }
        let topic = record.topic();
        let channel = match self.channels.get(topic) {
            Some(&c) => c,
            None => match schema::add_channel(&mut self.writer, &record) {
                Ok(c) => {
                    self.channels.insert(topic.to_string(), c);
                    c
                }
                Err(e) => {
                    self.fail(format!("cannot add channel {topic}: {e}"));
                    return;
                }
            },
        };
        let Ok(data) = record.data() else { return };
        self.sequence = self.sequence.wrapping_add(1);
        let header = mcap::records::MessageHeader {
            channel_id: channel,
            sequence: self.sequence,
            log_time,
            publish_time: log_time,
        };
        if let Err(e) = self.writer.write_to_known_channel(&header, &data) {
            self.fail(format!("cannot write: {e}"));
            return;
        }
        self.counters.written.fetch_add(1, Ordering::Relaxed);
    }

    /// Close the chunk of the rest, then write the view's messages as one of their own.
    fn flush(&mut self, view: &mut Vec<(u64, Record)>) {
        if self.stopped() {
            return;
        }
        let mut result = self.writer.flush();
        if result.is_ok() && !view.is_empty() {
            for (log_time, record) in view.drain(..) {
                self.write(log_time, record);
            }
            result = self.writer.flush();
        }
        if let Err(e) = result {
            self.fail(format!("cannot flush: {e}"));
        }
    }
}

/// The writer thread: channels on first use, a chunk closed every second.
/// The view's messages wait for the second's end and go into a chunk of
/// their own after it: readers of the rest (`report`, `replay`) pass over
/// those chunks by the chunk index without decompressing them.
fn write_loop(
    writer: mcap::Writer<std::io::BufWriter<std::fs::File>>,
    rx: Receiver<(u64, Record)>,
    counters: &Counters,
) {
    let mut out = Out { writer, channels: BTreeMap::new(), sequence: 0, counters };
    let mut last_flush = Instant::now();
    let mut view: Vec<(u64, Record)> = Vec::new();
    // The writer wakes on its own every few milliseconds and takes what has
    // queued: a blocking receive would have every record the console queues
    // wake this thread, two thousand times a second.
    let mut open = true;
    while open {
        std::thread::sleep(POLL_EVERY);
        loop {
            let (log_time, record) = match rx.try_recv() {
                Ok(next) => next,
                Err(TryRecvError::Empty) => break,
                Err(TryRecvError::Disconnected) => {
                    open = false;
                    break;
                }
            };
            if matches!(record, Record::View(_)) {
                view.push((log_time, record));
            } else {
                out.write(log_time, record);
            }
        }
        if last_flush.elapsed() >= FLUSH_EVERY || !open {
            last_flush = Instant::now();
            out.flush(&mut view);
        }
    }
    if !out.stopped()
        && let Err(e) = out.writer.finish()
    {
        out.fail(format!("cannot close: {e}"));
    }
}
