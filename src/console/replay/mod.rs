//! Replay: the console's screens driven by a recording instead of a pack.
//! Nothing is sent anywhere. The file is read chunk by chunk: the first
//! screen shows as soon as its first chunk is read, a thread of its own reads
//! on (`index`), and the screen says how far. Pure apart from that reading:
//! `Replay::advance` moves a console through the records by the replay's own
//! clock, `seek` rebuilds it at any time; the terminal loop is `run`.

pub mod index;
pub mod keys;

use super::arming::Arming;
use super::keymap::Keymap;
use super::state::Console;
use super::view::{Theme, draw};
use crate::cables::shape_from_lengths;
use crate::ik::Target;
use crate::kinematics::tool_pose;
use crate::link::protocol::{MOTORS, MotorReport, MotorState, PackState, Telemetry};
use crate::profile::Profile;
use crate::record::chunks::ChunkFile;
use crate::record::read::{ReadError, Recording, parse};
use crate::record::{PlanRecord, Record, RunRecord, TelemetryRecord};
use index::{EventKind, Index};
use keys::ReplayAction;
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// Replay speeds.
const SPEEDS: [f64; 10] = [0.125, 0.25, 0.5, 1.0, 2.0, 4.0, 8.0, 16.0, 32.0, 64.0];
/// The first chunk is waited for this long at most before the screen opens.
const FIRST_CHUNK: Duration = Duration::from_secs(5);

/// What the screens show of the replay itself: the plan recorded, the run
/// at the replay's clock, and replay's own keys.
#[derive(Debug, Clone)]
pub struct ReplayView {
    pub plan: Option<Arc<PlanRecord>>,
    pub run: Option<RunRecord>,
    /// Each replay action's keys and what it does, for the help screen.
    pub keys: Arc<Vec<(String, &'static str)>>,
}

/// Where the records come from: the file, a chunk at a time, or memory.
#[derive(Debug)]
enum Source {
    File(ChunkFile),
    Memory(Vec<(u64, Record)>),
}

/// The chunk being played, parsed.
#[derive(Debug)]
struct Loaded {
    chunk: usize,
    records: Vec<(u64, Record)>,
    cursor: usize,
}

#[derive(Debug)]
pub struct Replay {
    pub file: String,
    source: Source,
    index: Arc<Mutex<Index>>,
    /// The console before any record: a seek starts again from it.
    initial: Console,
    start: u64,
    /// Seconds into the recording.
    pub clock: f64,
    loaded: Option<Loaded>,
    speed: usize,
    pub paused: bool,
    view: ReplayView,
    /// Problems with the file said already (the index finds them as it reads).
    told: usize,
    stop: Arc<AtomicBool>,
    reader: Option<std::thread::JoinHandle<()>>,
}

impl Drop for Replay {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(reader) = self.reader.take() {
            let _ = reader.join();
        }
    }
}

impl Replay {
    /// A replay of the recording at `path`, read chunk by chunk: this returns
    /// once its first chunk is read, while a thread reads on.
    pub fn open(path: &Path) -> anyhow::Result<(Replay, Console)> {
        let file = ChunkFile::open(path)?;
        let reader_file = ChunkFile::open(path)?;
        let index = Arc::new(Mutex::new(Index::default()));
        let stop = Arc::new(AtomicBool::new(false));
        let reader = std::thread::Builder::new().name("replay-reader".into()).spawn({
            let (index, stop) = (index.clone(), stop.clone());
            move || index::read_into(reader_file, &index, &stop)
        });
        let reader = reader.map_err(|e| ReadError::Io { path: file.path.clone(), reason: e.to_string() })?;
        let waited = Instant::now();
        loop {
            {
                let index = index.lock().unwrap_or_else(|p| p.into_inner());
                if let Some(why) = &index.failed {
                    return Err(ReadError::Io { path: file.path.clone(), reason: why.clone() }.into());
                }
                if !index.chunks.is_empty() || index.done {
                    if index.chunks.is_empty() {
                        return Err(ReadError::NotMcap {
                            path: file.path.clone(),
                            reason: "it holds no complete chunk (the console was stopped within its first second?):                                      nothing to replay"
                                .into(),
                        }
                        .into());
                    }
                    break;
                }
            }
            if waited.elapsed() > FIRST_CHUNK {
                break;
            }
            std::thread::sleep(Duration::from_micros(200));
        }
        let name = file.path.clone();
        Ok(Replay::build(name, Source::File(file), index, stop, Some(reader))?)
    }

    /// A replay of `recording`, held in memory, and the console it drives
    /// (built on the profile the session ran with).
    pub fn new(file: String, recording: Recording) -> Result<(Replay, Console), crate::profile::ProfileError> {
        let mut index = Index::default();
        for (time, record) in &recording.records {
            index.add(*time, record.clone());
        }
        if let (Some(first), Some(last)) = (recording.records.first(), recording.records.last()) {
            index.chunks.push(crate::record::chunks::ChunkSpan { offset: 0, len: 0, start: first.0, end: last.0 });
        }
        index.cut = recording.truncated;
        index.done = true;
        let index = Arc::new(Mutex::new(index));
        Replay::build(file, Source::Memory(recording.records), index, Arc::new(AtomicBool::new(false)), None)
    }

    fn build(
        file: String,
        source: Source,
        index: Arc<Mutex<Index>>,
        stop: Arc<AtomicBool>,
        reader: Option<std::thread::JoinHandle<()>>,
    ) -> Result<(Replay, Console), crate::profile::ProfileError> {
        let (session, start) = {
            let index = index.lock().unwrap_or_else(|p| p.into_inner());
            (index.session.clone(), index.chunks.first().map_or(index.first.unwrap_or(0), |c| c.start))
        };
        let recorded = session.map(|s| Profile::from_toml(&s.profile_toml, &s.profile_source));
        // The profile the session ran with; if it no longer validates (a newer
        // tendon is stricter) the built-in one stands in, and the replay says so.
        let (profile, fallback) = match recorded {
            Some(Ok(p)) => (Some(p), None),
            Some(Err(e)) => {
                let first = e.to_string().lines().next().unwrap_or_default().to_string();
                (
                    None,
                    Some(format!(
                        "the recorded profile no longer validates ({first}): replayed on the built-in profile, whose cables and limits may differ"
                    )),
                )
            }
            None => (None, Some("the recording holds no profile: replayed on the built-in profile".to_string())),
        };
        let profile = match profile {
            Some(p) => p,
            None => Profile::builtin()?,
        };
        let mut console = Console::new(profile);
        // A replay from the first record: the console sends nothing, and knows it.
        console.banner = Some("REPLAY".into());
        let initial = console.clone();
        if let Some(why) = fallback {
            console.say(why);
        }
        let view = ReplayView { plan: None, run: None, keys: Arc::new(Vec::new()) };
        let replay = Replay {
            file,
            source,
            index,
            initial,
            start,
            clock: 0.0,
            loaded: None,
            speed: 3,
            paused: false,
            view,
            told: 0,
            stop,
            reader,
        };
        console.replay = Some(replay.view.clone());
        Ok((replay, console))
    }

    /// Name replay's keys from `keymap`, for the help screen.
    pub fn use_keymap(&mut self, console: &mut Console, keymap: &Keymap) {
        console.use_keymap(keymap);
        self.initial.use_keymap(keymap);
        self.view.keys = Arc::new(keys::help_entries(keymap));
        console.replay = Some(self.view.clone());
    }

    pub fn speed(&self) -> f64 {
        SPEEDS[self.speed]
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, Index> {
        self.index.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// The length of the recording, s: of what has been read, while reading.
    /// The replay's clock as the recording's own time, ns since the UNIX epoch.
    pub fn recorded_time_ns(&self) -> u64 {
        self.start.saturating_add((self.clock.max(0.0) * 1e9) as u64)
    }

    pub fn duration(&self) -> f64 {
        let index = self.lock();
        let end = index.chunks.last().map_or(index.last, |c| c.end.max(index.last));
        end.saturating_sub(self.start) as f64 * 1e-9
    }

    /// The fraction of the file read, while it is being read.
    pub fn reading(&self) -> Option<f64> {
        self.lock().reading()
    }

    /// The log time the clock stands at.
    fn now(&self) -> u64 {
        self.start + (self.clock * 1e9).round() as u64
    }

    /// Move the replay clock on by `dt` of wall time (unless paused) and apply
    /// every record up to it.
    pub fn advance(&mut self, console: &mut Console, dt: f64) {
        if !self.paused {
            self.clock = (self.clock + dt * self.speed()).min(self.duration());
        }
        self.apply(console);
    }

    /// Jump `seconds` ahead, or back when negative.
    pub fn step(&mut self, console: &mut Console, seconds: f64) {
        if seconds >= 0.0 {
            self.clock = (self.clock + seconds).min(self.duration());
            self.apply(console);
        } else {
            self.seek(console, self.clock + seconds);
        }
    }

    pub fn finished(&self) -> bool {
        let index = self.lock();
        index.done
            && self.loaded.as_ref().is_none_or(|l| l.chunk + 1 >= index.chunks.len() && l.cursor >= l.records.len())
            && (self.loaded.is_some() || index.chunks.is_empty())
    }

    /// The console as it stood `seconds` into the recording: rebuilt from the
    /// start with every light record before the chunk that time falls in,
    /// then that chunk up to it.
    pub fn seek(&mut self, console: &mut Console, seconds: f64) {
        self.clock = seconds.clamp(0.0, self.duration());
        let target = self.now();
        let keep = (console.help, console.panel);
        *console = self.initial.clone();
        (console.help, console.panel) = keep;
        self.view.plan = None;
        self.view.run = None;
        self.loaded = None;
        let chunk = self.lock().chunk_at(target);
        if let Some(chunk) = chunk {
            let light = {
                let index = self.lock();
                let from = index.chunks[chunk].start;
                let before = index.light.partition_point(|(t, _)| *t < from);
                index.light[..before].to_vec()
            };
            for (time, record) in &light {
                self.record(console, *time, record);
            }
            self.load(console, chunk);
        }
        self.apply(console);
    }

    /// Seek to the next (or previous) event of one of `kinds`; says where it
    /// went, or that there is none.
    pub fn seek_event(&mut self, console: &mut Console, forward: bool, kinds: &[EventKind], name: &str) {
        let now = self.now();
        // Back goes before the event the clock stands on, by more than rounding.
        let found = {
            let index = self.lock();
            let mut events = index.events.iter().filter(|e| kinds.contains(&e.kind));
            let found =
                if forward { events.find(|e| e.time > now) } else { events.rev().find(|e| e.time + 1_000_000 < now) };
            found.cloned()
        };
        match found {
            Some(event) => {
                self.seek(console, event.time.saturating_sub(self.start) as f64 * 1e-9);
                console.say(format!("replay: at {:.1} s, {name}: {}", self.clock, event.what));
            }
            None => {
                let read = match self.reading() {
                    Some(f) => format!(" in the {:.0}% of the file read so far", 100.0 * f),
                    None => String::new(),
                };
                let way = if forward { "later" } else { "earlier" };
                console.say(format!("replay: no {way} {name}{read}"));
            }
        }
        self.paused = true;
    }

    /// Read chunk `chunk` and play it from its start.
    fn load(&mut self, console: &mut Console, chunk: usize) {
        let records = match &mut self.source {
            Source::Memory(records) => records.clone(),
            Source::File(file) => {
                let (span, channels) = {
                    let index = self.index.lock().unwrap_or_else(|p| p.into_inner());
                    (index.chunks[chunk], index.channels.clone())
                };
                match file.chunk(&span) {
                    Ok(raw) => raw
                        .into_iter()
                        .filter_map(|(channel, time, data)| {
                            let topic = channels.get(&channel).or_else(|| file.channels.get(&channel))?;
                            parse(topic, &data).map(|r| (time, r))
                        })
                        .collect(),
                    Err(e) => {
                        console.say(format!("replay: {e}; skipped"));
                        Vec::new()
                    }
                }
            }
        };
        self.loaded = Some(Loaded { chunk, records, cursor: 0 });
    }

    fn apply(&mut self, console: &mut Console) {
        let until = self.now();
        let mut moved = false;
        loop {
            let loaded = match &mut self.loaded {
                Some(l) if l.cursor < l.records.len() => l,
                _ => {
                    let next = self.loaded.as_ref().map_or(0, |l| l.chunk + 1);
                    let due = self.lock().chunks.get(next).is_some_and(|c| c.start <= until);
                    if !due {
                        break;
                    }
                    self.load(console, next);
                    continue;
                }
            };
            let (time, record) = &loaded.records[loaded.cursor];
            if *time > until {
                break;
            }
            loaded.cursor += 1;
            let (time, record) = (*time, record.clone());
            moved |= matches!(record, Record::Setpoint(_));
            self.record(console, time, &record);
        }
        if moved {
            // The commanded shapes, from the commanded cables.
            for i in 0..console.arms.len() {
                let Some(lengths) = console.commanded_lengths(i) else { continue };
                let arm = &console.profile.arms[i];
                let (shape, _) = shape_from_lengths(arm, &lengths, &console.arms[i].shape);
                console.arms[i].accept(shape, Target::from_pose(&tool_pose(arm, &shape)));
            }
        }
        self.tell(console);
        console.replay = Some(self.view.clone());
    }

    /// Say, once each, what is wrong with the file, as the reader finds it.
    fn tell(&mut self, console: &mut Console) {
        let news: Vec<String> = {
            let index = self.lock();
            let mut all = index.damaged.clone();
            if index.cut {
                all.push(
                    "this recording ends mid-chunk (the console was killed): replayed to its last complete chunk"
                        .into(),
                );
            }
            all.into_iter().skip(self.told).collect()
        };
        self.told += news.len();
        for n in news {
            console.say(n);
        }
    }

    /// Apply one record to the console.
    fn record(&mut self, console: &mut Console, time: u64, record: &Record) {
        // Messages carry the recording's own time.
        console.now = time.saturating_sub(self.start) as f64 * 1e-9;
        match record {
            Record::Setpoint(s) => {
                for (c, &p) in console.commanded.iter_mut().zip(&s.positions) {
                    *c = p;
                }
                // What the console was doing, as its setpoints say.
                if s.motion_enabled {
                    console.arming = Arming::Armed;
                } else if console.arming.is_armed() {
                    console.arming = Arming::Disarmed;
                }
            }
            Record::Telemetry(t) => quietly(console, |c| c.telemetry(telemetry(t))),
            Record::Log(l) => {
                // The latch is the console's own: the messages tell when it was set and reset.
                if l.text.starts_with("E-STOP reset") {
                    console.arming = Arming::Disarmed;
                } else if l.text.starts_with("E-STOP:") {
                    console.arming = Arming::Stopped;
                }
                console.say(l.text.clone())
            }
            Record::Action(a) => console.say(format!("operator pressed {} ({})", a.key, a.action)),
            Record::Link(l) => {
                let stats = &mut console.link.stats;
                stats.sent = l.sent;
                stats.received = l.received;
                stats.lost = l.lost;
                stats.stale = l.stale;
                stats.sessions = l.sessions;
                stats.errors.clone_from(&l.errors);
                stats.round_trip_mean = l.round_trip_ms.map(|m| m * 1e-3);
                match l.event.as_str() {
                    "lost" => quietly(console, Console::lost),
                    "back" => console.link_lost = false,
                    _ => {}
                }
            }
            Record::Session(s) => console.link.address = format!("replay of {} ({})", self.file, s.link),
            Record::Plan(p) => {
                console.say(format!("sequence loaded: {} ({})", p.name, p.path));
                self.view.plan = Some(Arc::new(p.clone()));
                self.view.run = None;
            }
            Record::Run(r) => self.view.run = Some(r.clone()),
            // The scene as it was drawn: the replay draws its own from the console.
            Record::View(_) => {}
        }
    }

    /// What the operator's keys mean in a replay; true to quit.
    pub fn key(&mut self, console: &mut Console, action: ReplayAction) -> bool {
        use ReplayAction::*;
        let faults = [EventKind::Fault];
        let stages = [EventKind::Stage];
        let all = [EventKind::Message, EventKind::Fault, EventKind::Stage];
        match action {
            Quit => return true,
            Pause => self.paused = !self.paused,
            StepForward => self.step(console, 1.0),
            StepBack => self.step(console, -1.0),
            NextEvent => self.seek_event(console, true, &all, "event"),
            PreviousEvent => self.seek_event(console, false, &all, "event"),
            NextFault => self.seek_event(console, true, &faults, "fault or stop"),
            PreviousFault => self.seek_event(console, false, &faults, "fault or stop"),
            NextStage => self.seek_event(console, true, &stages, "stage start"),
            PreviousStage => self.seek_event(console, false, &stages, "stage start"),
            Faster => self.speed = (self.speed + 1).min(SPEEDS.len() - 1),
            Slower => self.speed = self.speed.saturating_sub(1),
            Help => console.help = !console.help,
            NextPanel => console.panel = console.panel.next(),
            // The newest lines at the replay's time: the arrows seek, not scroll, here.
            Messages => console.log_view = if console.log_view.is_some() { None } else { Some(0) },
        }
        false
    }

    /// A key that is no replay action: what the replay's keys are.
    pub fn unbound(&self, console: &mut Console) {
        let help = console.key(crate::console::action::Action::Help).to_string();
        console.say(format!("replay: nothing is sent; {help} lists replay's keys"));
    }

    /// The status for the banner: where the replay is, how fast, how much is read.
    pub fn status(&self) -> String {
        let speed = self.speed();
        let speed = if speed < 1.0 { format!("1/{:.0}x", 1.0 / speed) } else { format!("{speed:.0}x") };
        let reading = self.reading().map_or(String::new(), |f| format!(" (reading {:.0}%)", 100.0 * f));
        format!(
            "REPLAY {:.1}/{:.1} s{reading} {speed}{}",
            self.clock,
            self.duration(),
            if self.paused { " PAUSED" } else { "" }
        )
    }
}

/// Let the console take a frame without saying anything of its own: what the
/// recorded console said is in the recording's log, once, and a seek (which
/// skips most frames) shows the same log as playing through.
fn quietly(console: &mut Console, take: impl FnOnce(&mut Console)) {
    let said = console.said;
    take(console);
    let extra = usize::try_from(console.said - said).unwrap_or(usize::MAX);
    let keep = console.log.len().saturating_sub(extra);
    console.log.truncate(keep);
    console.said = said;
}

/// Telemetry as the console takes it, from its record.
fn telemetry(t: &TelemetryRecord) -> Telemetry {
    let state = match t.state.as_str() {
        "Armed" => PackState::Armed,
        "Stopping" => PackState::Stopping,
        "Fault" => PackState::Fault,
        _ => PackState::Idle,
    };
    let mut motors = [MotorReport::default(); MOTORS];
    for (i, m) in motors.iter_mut().enumerate() {
        m.position = t.position.get(i).copied().unwrap_or(0);
        m.velocity = t.velocity.get(i).copied().unwrap_or(0);
        m.current_ma = t.current_ma.get(i).copied().unwrap_or(0);
        m.temperature_decidegrees = t.temperature_c.get(i).map_or(0, |c| (c * 10.0).round() as i16);
        m.errors = t.errors.get(i).copied().unwrap_or(0);
        m.state = match t.motor_state.get(i) {
            Some(1) => MotorState::Ready,
            Some(2) => MotorState::Enabled,
            Some(3) => MotorState::QuickStop,
            Some(4) => MotorState::Fault,
            _ => MotorState::Disabled,
        };
    }
    Telemetry {
        time_us: t.time_us,
        last_setpoint: t.last_setpoint,
        state,
        // (Not recorded: the replay's latch follows the console's messages.)
        flags: 0,
        spindle_rpm: t.spindle_rpm,
        refused: t.refused,
        motors,
    }
}

/// Replay an opened recording in the terminal until the operator quits,
/// serving what it shows to `viewer` (`--foxglove`) as it goes.
pub fn run(
    mut replay: Replay,
    mut console: Console,
    keymap: &Keymap,
    theme: &Theme,
    viewer: Option<&crate::viewer::live::Viewer>,
) -> anyhow::Result<()> {
    replay.use_keymap(&mut console, keymap);
    let mut terminal = ratatui::try_init()?;
    // A frame each 50 ms; with a viewer, at the view's rate.
    let frame = match viewer {
        Some(_) => Duration::from_secs_f64(1.0 / crate::viewer::live::RATE_HZ),
        None => Duration::from_millis(50),
    };
    let mut since = 0;
    let result = (|| -> anyhow::Result<()> {
        let mut last = Instant::now();
        loop {
            let now = Instant::now();
            replay.advance(&mut console, (now - last).as_secs_f64());
            last = now;
            console.refresh_measured();
            console.banner = Some(replay.status());
            if let Some(v) = viewer {
                console.viewer = Some(v.view());
                let sample = crate::viewer::sample::ViewSample::of(&console, replay.recorded_time_ns(), since);
                let said = sample.said;
                if v.offer(sample) {
                    since = said;
                }
            }
            terminal.draw(|frame| draw(frame, &console, keymap, theme))?;
            if crossterm::event::poll(frame)?
                && let crossterm::event::Event::Key(key) = crossterm::event::read()?
                && let Some(action) = super::run::key_action(keymap, &key)
            {
                match ReplayAction::from_console(action) {
                    Some(action) => {
                        if replay.key(&mut console, action) {
                            return Ok(());
                        }
                    }
                    None => replay.unbound(&mut console),
                }
            }
        }
    })();
    if let Err(e) = ratatui::try_restore() {
        tracing::warn!(error = %e, "cannot restore the terminal");
    }
    result
}
