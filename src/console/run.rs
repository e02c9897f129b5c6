//! The console's event loop, in two halves that share no lock:
//! - the `Controller`, on a thread of its own with a current-thread tokio
//!   runtime, owns the real-time state: the `Console`, the link, the setpoint
//!   stream at its fixed rate (which also feeds the pack's watchdog), the
//!   telemetry taken at each tick, and link-loss detection. Inverse kinematics
//!   and planning run on the blocking pool and come back as inputs;
//! - the terminal, on the calling thread, sends it keys over a channel and
//!   draws the `Snapshot` it publishes (`tokio::sync::watch`), so that a slow
//!   terminal (SSH) never holds anything the stream needs.

use super::action::Action;
use super::input::Gate;
use super::keymap::{Key, Keymap};
use super::state::{Console, Effect, PromptKey};
use super::view::{Theme, draw};
use crate::link::protocol::Message;
use crate::link::transport::{Address, Link};
use crate::motion::job::Outcome;
use crate::path::{ListOptions, Plan, Planner, Sequence};
use crate::profile::Profile;
use crate::record::{ActionRecord, LinkRecord, PlanRecord, Record, Recorder, RunRecord, SessionRecord};
use crate::shape::ArmShape;
use crate::viewer::live::Viewer;
use crate::viewer::sample::ViewSample;
use anyhow::Context;
use crossterm::event::{Event, KeyCode, KeyEvent, KeyEventKind, KeyModifiers};
use futures_util::StreamExt;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::{Duration, Instant};
use tokio::sync::{mpsc, watch};

/// Everything the console needs to start.
#[derive(Debug, Clone)]
pub struct Options {
    pub address: Address,
    pub profile: Profile,
    pub keymap: Keymap,
    pub theme: Theme,
    pub log_path: Option<PathBuf>,
    /// Setpoints per second (on a serial line, within what it carries).
    pub rate_hz: f64,
    /// The rate asked for, when the serial line could not carry it.
    pub lowered: Option<crate::link::line::Lowered>,
    /// No telemetry for this long and the link counts as lost.
    pub link_timeout: Duration,
    /// A sequence to load at the start.
    pub sequence: Option<PathBuf>,
    /// Where to record the session (`None`: not recorded), and the profile's
    /// text for the recording.
    pub record: Option<PathBuf>,
    pub profile_text: String,
    /// The link's key (`--key`); the all-zero key without one.
    pub key: crate::link::auth::Key,
    /// Serve the live view to Foxglove here (`--foxglove`).
    pub foxglove: Option<std::net::SocketAddr>,
}

/// Snapshots published per second while anything moves or a key was pressed
/// in the last second, and while all is still (and one after every input).
pub const SNAPSHOT_RATE: f64 = 20.0;
pub const SNAPSHOT_RATE_STILL: f64 = 5.0;
/// The longest interval one setpoint may cover: after a stall the stream
/// resumes at its rate limit, it does not catch up in one jump.
const MAX_DT: f64 = 0.01;
/// Frames taken from the link at most per tick.
const FRAMES_PER_TICK: usize = 32;
/// Inputs taken at most between two ticks: a paste of a thousand keys is
/// taken over a few dozen periods, never in one.
pub const INPUTS_PER_TICK: usize = 32;
/// The stream's period while the console is idle (disarmed and still, with
/// nothing to answer: `Console::idle`), and the longest interval one of its
/// ticks covers (nothing moves then, and the console's clock keeps time).
pub const IDLE_PERIOD: Duration = Duration::from_millis(20);
const IDLE_MAX_DT: f64 = 0.05;
/// Diagnostics dropped are said at most this often.
const DROPPED_EVERY: Duration = Duration::from_secs(10);
/// A snapshot older than this means the stream has stalled.
pub const STALLED: Duration = Duration::from_millis(500);

/// What the terminal (or a test) asks of the controller.
#[derive(Debug)]
pub enum Input {
    /// A key as the terminal delivered it, and when the terminal's thread
    /// read it: the controller reads it as the file prompt's text or as the
    /// keymap's action, by its own state; keys closer together than
    /// `input::BURST_GAP` are a burst (`super::input`).
    Key(KeyEvent, Instant),
    /// Text the terminal pasted (bracketed paste): the file prompt's, whole,
    /// when it is open; never keys.
    Paste(String),
    /// The terminal's size: below the smallest usable one only stop and quit act.
    Resize(u16, u16),
    Load(PathBuf),
    /// Stop the robot for an exit the operator did not ask for.
    Stop(String),
    /// A job's outcome, and a sequence read and planned, from the blocking pool.
    Solved(Outcome),
    Loaded {
        path: PathBuf,
        result: Result<(Sequence, Plan), String>,
        start: Vec<ArmShape>,
        /// A failed preflight passes from the arms' home shapes.
        from_home_passes: bool,
    },
}

impl Input {
    /// A key read now.
    pub fn key(event: KeyEvent) -> Input {
        Input::Key(event, Instant::now())
    }
}

/// What the controller publishes: the console as it stands, and how far it got.
#[derive(Debug, Clone)]
pub struct Snapshot {
    pub console: Console,
    /// Inputs handled so far, not counting what the blocking pool sends back
    /// (a test waits for its own).
    pub inputs: u64,
    pub at: Instant,
    /// The console was asked to quit, and has stopped the robot.
    pub quit: bool,
    /// A key is held back until it is clear that no key follows it (`input::HOLD`).
    pub holding: bool,
}

impl std::ops::Deref for Snapshot {
    type Target = Console;

    fn deref(&self) -> &Console {
        &self.console
    }
}

/// The terminal's (or a test's) end of a running controller.
#[derive(Debug)]
pub struct Handle {
    pub inputs: mpsc::UnboundedSender<Input>,
    pub snapshots: watch::Receiver<Arc<Snapshot>>,
    pub thread: std::thread::JoinHandle<()>,
    sent: std::sync::atomic::AtomicU64,
}

impl Handle {
    /// Send an input; false when the controller has gone.
    pub fn send(&self, input: Input) -> bool {
        self.sent.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        self.inputs.send(input).is_ok()
    }

    /// The latest snapshot.
    pub fn latest(&self) -> Arc<Snapshot> {
        self.snapshots.borrow().clone()
    }

    /// Wait (up to `timeout`) until the controller has handled every input sent.
    pub fn settled(&self, timeout: Duration) -> Arc<Snapshot> {
        let sent = self.sent.load(std::sync::atomic::Ordering::Relaxed);
        let start = Instant::now();
        loop {
            let s = self.latest();
            if (s.inputs >= sent && !s.holding) || start.elapsed() > timeout || self.thread.is_finished() {
                return s;
            }
            std::thread::sleep(Duration::from_micros(200));
        }
    }
}

/// How the controller runs.
#[derive(Debug, Clone)]
pub struct Settings {
    pub period: Duration,
    pub timeout: Duration,
    pub keymap: Keymap,
}

/// Start the controller on a thread of its own; `open` makes its link (and,
/// for the built-in mock, starts the pack) on the controller's runtime.
pub fn start<F, Fut, Keep>(
    console: Console,
    settings: Settings,
    recorder: Option<Arc<Recorder>>,
    viewer: Option<Arc<Viewer>>,
    open: F,
) -> anyhow::Result<Handle>
where
    F: FnOnce() -> Fut + Send + 'static,
    Fut: std::future::Future<Output = anyhow::Result<(Link, Keep)>>,
    Keep: Send + 'static,
{
    let (inputs, rx) = mpsc::unbounded_channel();
    let first =
        Arc::new(Snapshot { console: console.clone(), inputs: 0, at: Instant::now(), quit: false, holding: false });
    let (publish, snapshots) = watch::channel(first);
    // Weak: the controller ends when the terminal's sender goes.
    let feedback = inputs.downgrade();
    let (ready_tx, ready_rx) = std::sync::mpsc::channel();
    let thread = std::thread::Builder::new().name("tendon-stream".into()).spawn(move || {
        // The blocking pool solves and plans: below the stream in priority, so
        // that on a busy machine the stream's thread is the one that runs.
        let runtime =
            match tokio::runtime::Builder::new_current_thread().enable_all().on_thread_start(lower_priority).build() {
                Ok(r) => r,
                Err(e) => {
                    let _ = ready_tx.send(Err(anyhow::anyhow!("cannot start the stream's runtime: {e}")));
                    return;
                }
            };
        runtime.block_on(async move {
            let (link, keep) = match open().await {
                Ok(x) => x,
                Err(e) => {
                    let _ = ready_tx.send(Err(e));
                    return;
                }
            };
            let _ = ready_tx.send(Ok(()));
            let mut controller = Controller::new(console, link, settings, recorder, publish, feedback);
            controller.view = viewer.map(|viewer| ViewFeed { viewer, since: 0, last: None });
            controller.run(rx).await;
            drop(keep);
        });
    })?;
    match ready_rx.recv() {
        Ok(Ok(())) => Ok(Handle { inputs, snapshots, thread, sent: 0.into() }),
        Ok(Err(e)) => Err(e),
        Err(_) => Err(anyhow::anyhow!("the stream's thread ended before it started")),
    }
}

/// Put the calling thread (the stream's) in the real-time FIFO class at a low
/// real-time priority (`realtime`), or back in the normal class, where the
/// system allows it (root, or an rtprio limit). Real-time, a busy solver or
/// terminal never keeps the tick waiting; it costs about twice the CPU at
/// every wake-up here, so the stream asks for it only while something moves.
/// It blocks at every tick, and the kernel keeps 5% of each core for the rest
/// regardless. Best effort: false when not allowed.
#[cfg(target_os = "linux")]
fn set_realtime(realtime: bool) -> bool {
    let (policy, priority) = if realtime { (libc::SCHED_FIFO, 10) } else { (libc::SCHED_OTHER, 0) };
    let param = libc::sched_param { sched_priority: priority };
    // SAFETY: a system call on the calling thread (0), with a parameter that
    // lives for the call.
    unsafe { libc::sched_setscheduler(0, policy, &param) == 0 }
}

#[cfg(not(target_os = "linux"))]
fn set_realtime(_realtime: bool) -> bool {
    false
}

/// Lower the calling thread's scheduling priority (nice +10). Best effort.
fn lower_priority() {
    #[cfg(target_os = "linux")]
    {
        // SAFETY: plain system calls on the calling thread, no memory handed over.
        let tid = unsafe { libc::gettid() };
        let Ok(tid) = libc::id_t::try_from(tid) else { return };
        // SAFETY: as above; a failure leaves the priority as it was.
        unsafe {
            libc::setpriority(libc::PRIO_PROCESS, tid, 10);
        }
    }
}

/// Open the link (starting the in-process mock pack for `mock`), take over the
/// terminal, and run until the operator quits or the session hangs up.
pub fn run(options: Options) -> anyhow::Result<()> {
    let mut console = Console::new(options.profile.clone());
    console.use_keymap(&options.keymap);
    console.link.address = match options.address {
        Address::Mock => "mock (built-in simulated pack)".into(),
        ref a => a.to_string(),
    };
    console.log_path = options.log_path.as_ref().map(|p| p.display().to_string());
    if options.key.is_unauthenticated() && !matches!(options.address, Address::Mock) {
        console.warn(
            "the link is unauthenticated (no --key): anyone on this machine or line could send frames; \
             make a key with `tendon keygen FILE` and give it to both ends",
        );
    }
    let recorder = options.record.as_ref().and_then(|path| {
        let session = SessionRecord {
            version: env!("CARGO_PKG_VERSION").into(),
            link: options.address.to_string(),
            profile_source: options.profile.source.clone(),
            profile_toml: options.profile_text.clone(),
        };
        match Recorder::start(path, session, crate::record::QUEUE) {
            Ok(r) => Some(Arc::new(r)),
            Err(e) => {
                console
                    .warn(format!("not recording: cannot create {}: {e}; the robot runs unrecorded", path.display()));
                None
            }
        }
    });
    console.recorder = recorder.clone();
    // The scene is built whenever it is recorded or served.
    let viewer = if recorder.is_some() || options.foxglove.is_some() {
        let viewer = Viewer::start(Arc::new(options.profile.clone()), options.foxglove, recorder.clone())?;
        if let Some(a) = viewer.address()
            && !a.ip().is_loopback()
        {
            console.warn(format!("the live view listens on {a}: anyone who reaches it can watch the robot"));
        }
        console.viewer = Some(viewer.view());
        Some(Arc::new(viewer))
    } else {
        None
    };
    if let Some(lowered) = &options.lowered {
        tracing::warn!(baud = lowered.baud, asked_hz = lowered.asked, rate_hz = lowered.rate, "{lowered}");
        console.warn(lowered.to_string());
    }
    let settings = Settings {
        period: Duration::from_secs_f64(1.0 / options.rate_hz),
        timeout: options.link_timeout,
        keymap: options.keymap.clone(),
    };
    let (address, profile, key) = (options.address.clone(), options.profile.clone(), options.key.clone());
    let handle = start(console, settings, recorder.clone(), viewer.clone(), move || async move {
        crate::pack::serve::connect(&address, &profile, &key).await.map_err(anyhow::Error::from)
    })?;
    if let Some(path) = &options.sequence {
        handle.send(Input::Load(path.clone()));
    }
    tracing::info!(address = %options.address, rate_hz = options.rate_hz, "console started");

    let runtime = tokio::runtime::Builder::new_current_thread().enable_all().build()?;
    let result = runtime.block_on(async {
        let mut terminal = ratatui::try_init()?;
        paste_mode(true);
        let result = interact(&mut terminal, &handle, &options.keymap, &options.theme).await;
        if let Err(e) = &result {
            // However the terminal ended, the robot stops before the console goes.
            handle.send(Input::Stop(format!("{e:#}")));
        }
        handle.settled(Duration::from_millis(500));
        paste_mode(false);
        // Not `restore`, which prints its error: a terminal that hung up has no
        // stderr either, and printing there would panic on the way out. For
        // the same reason the terminal is not dropped (its drop prints too).
        if let Err(e) = ratatui::try_restore() {
            tracing::warn!(error = %e, "cannot restore the terminal");
        }
        std::mem::forget(terminal);
        result
    });
    // Closing the input channel ends the controller, once its quick-stop is out.
    let Handle { inputs, thread, .. } = handle;
    drop(inputs);
    if thread.join().is_err() {
        tracing::error!("the stream's thread panicked");
    }
    // The scene's last messages go into the recording before it closes.
    if let Some(v) = &viewer {
        v.finish();
    }
    if let Some(r) = &recorder {
        r.finish();
    }
    tracing::info!("console stopped");
    result
}

/// Bracketed paste on (pasted text comes as one `Event::Paste`, not as keys)
/// or off again, on every way out: a panic's too, before ratatui's restore.
/// Best effort: a terminal without it ignores the request, and one that hung
/// up has nowhere to write.
fn paste_mode(on: bool) {
    use crossterm::event::{DisableBracketedPaste, EnableBracketedPaste};
    let result = if on {
        crossterm::execute!(std::io::stdout(), EnableBracketedPaste)
    } else {
        crossterm::execute!(std::io::stdout(), DisableBracketedPaste)
    };
    if let Err(e) = result {
        tracing::debug!(error = %e, on, "bracketed paste not set");
    }
    if on {
        static HOOKED: std::sync::Once = std::sync::Once::new();
        HOOKED.call_once(|| {
            let previous = std::panic::take_hook();
            std::panic::set_hook(Box::new(move |info| {
                let _ = crossterm::execute!(std::io::stdout(), DisableBracketedPaste);
                previous(info);
            }));
        });
    }
}

/// What a key asks for: its binding, or for ctrl-c when nothing binds it, quit
/// (which stops the robot first). Key releases are ignored (terminals over SSH
/// send none; those that do would jog twice).
pub fn key_action(keymap: &Keymap, key: &KeyEvent) -> Option<Action> {
    if key.kind == KeyEventKind::Release {
        return None;
    }
    keymap.action(key).or_else(|| ctrl_c(key).then_some(Action::Quit))
}

fn ctrl_c(key: &KeyEvent) -> bool {
    key.code == KeyCode::Char('c') && key.modifiers.contains(KeyModifiers::CONTROL)
}

async fn interact(
    terminal: &mut ratatui::DefaultTerminal,
    handle: &Handle,
    keymap: &Keymap,
    theme: &Theme,
) -> anyhow::Result<()> {
    let mut events = crossterm::event::EventStream::new();
    let mut snapshots = handle.snapshots.clone();
    // A stalled stream publishes nothing: this tick notices.
    let mut watch_tick = tokio::time::interval(STALLED / 2);
    watch_tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let mut hangup = hangup_signals()?;
    let size = terminal.size().context("cannot read the terminal's size")?;
    handle.send(Input::Resize(size.width, size.height));
    loop {
        tokio::select! {
            event = events.next() => match event {
                Some(Ok(Event::Key(key))) if key.kind != KeyEventKind::Release => {
                    if !handle.send(Input::Key(key, Instant::now())) {
                        anyhow::bail!("{}", stream_gone());
                    }
                }
                Some(Ok(Event::Paste(text))) => {
                    if !handle.send(Input::Paste(text)) {
                        anyhow::bail!("{}", stream_gone());
                    }
                }
                Some(Ok(Event::Resize(width, height))) => {
                    handle.send(Input::Resize(width, height));
                    paint(terminal, &handle.latest(), keymap, theme)?;
                }
                Some(Ok(_)) => {}
                Some(Err(e)) => return Err(anyhow::anyhow!("cannot read the terminal: {e}")),
                None => {
                    handle.send(Input::Stop("the terminal closed".into()));
                    return Ok(());
                }
            },
            changed = snapshots.changed() => {
                if changed.is_err() {
                    anyhow::bail!("{}", stream_gone());
                }
                let snapshot = snapshots.borrow_and_update().clone();
                if snapshot.quit {
                    return Ok(());
                }
                paint(terminal, &snapshot, keymap, theme)?;
            }
            _ = watch_tick.tick() => {
                let snapshot = handle.latest();
                if handle.thread.is_finished() {
                    anyhow::bail!("{}", stream_gone());
                }
                if let Some(banner) = stalled(&snapshot, Instant::now()) {
                    // Say so on the screen the operator is looking at.
                    let mut console = snapshot.console.clone();
                    console.banner = Some(banner);
                    terminal.draw(|frame| draw(frame, &console, keymap, theme)).context("cannot draw")?;
                }
            }
            _ = hangup.recv() => {
                // The SSH session dropped or the console was told to end: stop first.
                handle.send(Input::Stop("hung up or terminated".into()));
                return Ok(());
            }
        }
    }
}

/// What the screen says when the stream has published nothing for too long.
pub fn stalled(snapshot: &Snapshot, now: Instant) -> Option<String> {
    let age = now.saturating_duration_since(snapshot.at);
    (age > STALLED).then(|| {
        format!(
            "STREAM STALLED for {:.1} s: the pack's watchdog stops the motors; press the stop key, then restart \
             the console",
            age.as_secs_f64()
        )
    })
}

fn stream_gone() -> &'static str {
    "the setpoint stream has stopped unexpectedly; the pack's watchdog stops the motors; see the log file, \
     then restart the console"
}

fn paint(
    terminal: &mut ratatui::DefaultTerminal,
    snapshot: &Snapshot,
    keymap: &Keymap,
    theme: &Theme,
) -> anyhow::Result<()> {
    terminal.draw(|frame| draw(frame, &snapshot.console, keymap, theme)).context("cannot draw")?;
    Ok(())
}

/// SIGHUP and SIGTERM as one stream of wake-ups.
fn hangup_signals() -> std::io::Result<mpsc::UnboundedReceiver<()>> {
    use tokio::signal::unix::{SignalKind, signal};
    let (tx, rx) = mpsc::unbounded_channel();
    for kind in [SignalKind::hangup(), SignalKind::terminate()] {
        let mut s = signal(kind)?;
        let tx = tx.clone();
        tokio::spawn(async move {
            while s.recv().await.is_some() {
                let _ = tx.send(());
            }
        });
    }
    Ok(rx)
}

fn link_record(event: &str, stats: &crate::link::stats::LinkStats) -> Record {
    Record::Link(LinkRecord {
        event: event.into(),
        sent: stats.sent,
        received: stats.received,
        lost: stats.lost,
        stale: stats.stale,
        sessions: stats.sessions,
        errors: stats.errors.clone(),
        round_trip_ms: stats.round_trip_mean.map(|s| s * 1e3),
    })
}

/// The stream's end of the viewer: samples at its rate, and the messages it
/// has been handed so far.
struct ViewFeed {
    viewer: Arc<Viewer>,
    since: u64,
    last: Option<Instant>,
}

/// The one owner of the real-time state.
pub struct Controller {
    view: Option<ViewFeed>,
    console: Console,
    link: Link,
    settings: Settings,
    recorder: Option<Arc<Recorder>>,
    publish: watch::Sender<Arc<Snapshot>>,
    feedback: mpsc::WeakUnboundedSender<Input>,
    inputs: u64,
    quit: bool,
    opened: Instant,
    last_tick: Instant,
    last_publish: Instant,
    last_input: Instant,
    /// What the last snapshot showed of the messages, arming and the link.
    published: (u64, bool, bool),
    /// Whether the stream's thread has asked to run real-time (while busy).
    realtime: bool,
    stats_at: Instant,
    was_lost: bool,
    failures: u64,
    /// The digest of this console's profile's limits, to check the pack's welcome against.
    limits: [u8; 8],
    /// The mismatches already explained to the operator, one bit each.
    explained: u8,
    /// Bursts, held keys, Caps Lock, the question's time (`super::input`).
    gate: Gate,
    /// Whether the stream runs at its idle period.
    slow: bool,
    /// Keys whose actions are logged and recorded once their effects are
    /// sent: a slow log never holds a stop back.
    pending_record: Vec<(Action, String)>,
    /// Diagnostic lines dropped (the log cannot keep up) as last said, and when.
    dropped_said: usize,
    dropped_at: Option<Instant>,
    /// Inputs taken since the last tick.
    taken: usize,
    /// Changes (inputs taken) since the last snapshot: the tick publishes them.
    changes: u64,
    /// A snapshot went out for inputs since the last tick: the rest wait for it.
    published_for_inputs: bool,
}

impl Controller {
    fn new(
        console: Console,
        link: Link,
        settings: Settings,
        recorder: Option<Arc<Recorder>>,
        publish: watch::Sender<Arc<Snapshot>>,
        feedback: mpsc::WeakUnboundedSender<Input>,
    ) -> Self {
        let now = Instant::now();
        let mut link = link;
        // A pack silent for as long as the link counts as lost may have restarted.
        link.set_resync_after(settings.timeout);
        let limits = crate::link::limits::Limits::from_profile(&console.profile).digest();
        let mut console = console;
        console.link.unauthenticated = link.unauthenticated();
        Controller {
            view: None,
            limits,
            explained: 0,
            console,
            link,
            settings,
            recorder,
            publish,
            feedback,
            inputs: 0,
            quit: false,
            opened: now,
            last_tick: now,
            last_publish: now,
            last_input: now,
            published: (0, false, false),
            realtime: false,
            stats_at: now,
            was_lost: false,
            failures: 0,
            gate: Gate::default(),
            slow: false,
            pending_record: Vec::new(),
            dropped_said: 0,
            dropped_at: None,
            taken: 0,
            changes: 0,
            published_for_inputs: false,
        }
    }

    /// Until the inputs close (or the operator quits): inputs as they come,
    /// the stream at its period.
    async fn run(mut self, mut inputs: mpsc::UnboundedReceiver<Input>) {
        let mut tick = super::metronome::Metronome::new(self.settings.period);
        tracing::debug!(precise = tick.precise(), "stream clock");
        loop {
            tokio::select! {
                // The tick first, and inputs in batches between ticks: however
                // many keys come at once, a setpoint waits for one input at most.
                biased;
                _ = tick.tick() => {
                    // Keys still waiting may be part of a burst: the gate
                    // decides only once it has seen them.
                    if inputs.is_empty() {
                        self.gate_tick().await;
                    }
                    self.tick().await;
                    self.pace(&mut tick);
                    self.taken = 0;
                    self.published_for_inputs = false;
                }
                input = inputs.recv(), if self.taken < INPUTS_PER_TICK => match input {
                    Some(input) => {
                        // A test waits for the inputs it sent, not for those
                        // the blocking pool sends back.
                        let external = !matches!(input, Input::Solved(_) | Input::Loaded { .. });
                        if external {
                            self.last_input = Instant::now();
                        }
                        self.taken += 1;
                        self.pace(&mut tick);
                        self.input(input).await;
                        self.inputs += u64::from(external);
                        self.changes += 1;
                        // One snapshot for the first input after a tick (a key's
                        // answer is seen at once); the rest go with the tick's.
                        if !self.published_for_inputs {
                            self.published_for_inputs = true;
                            self.snapshot();
                        }
                        if self.quit {
                            // How the run ended (halted by the quit) is its last record.
                            self.record_run();
                            break;
                        }
                    }
                    None => {
                        // The terminal has gone without quitting: stop the robot.
                        self.stop("the console's terminal loop ended").await;
                        break;
                    }
                },
            }
        }
        if let Some(r) = &self.recorder {
            r.record(link_record("stats", &self.link.stats));
        }
        self.snapshot();
    }

    async fn input(&mut self, input: Input) {
        let effects = match input {
            Input::Key(key, at) => self.key(&key, at),
            Input::Paste(text) => {
                self.paste(&text);
                Vec::new()
            }
            Input::Resize(width, height) => {
                self.console.resize(width, height);
                Vec::new()
            }
            Input::Load(path) => vec![Effect::Load(path)],
            Input::Stop(why) => {
                self.stop(&why).await;
                Vec::new()
            }
            Input::Solved(outcome) => self.console.solved(outcome),
            Input::Loaded { path, result, start, from_home_passes } => {
                self.console.loaded_from(path.display().to_string(), result, start, from_home_passes);
                Vec::new()
            }
        };
        self.effects(effects).await;
        // Logged and recorded once what they asked for is on the wire.
        for (action, key) in std::mem::take(&mut self.pending_record) {
            self.record_action(action, key);
        }
    }

    /// A key that arrived at `at`, through the gate (`super::input`): part
    /// of a burst, outside the file prompt, only a stop acts; a key that
    /// arms, zeroes, homes or resets, or answers a question, is held until it
    /// is clear that no key follows it; Caps Lock is watched for.
    fn key(&mut self, key: &KeyEvent, at: Instant) -> Vec<Effect> {
        if key.kind == KeyEventKind::Release {
            return Vec::new();
        }
        let mut effects = Vec::new();
        // A held key that nothing followed in time acts first.
        if let Some((held, held_at)) = self.gate.due(at) {
            effects.extend(self.dispatch(&held, held_at));
        }
        self.expire_question(at);
        let arrival = self.gate.arrive(at);
        let keymap = &self.settings.keymap;
        let action = keymap.action(key);
        let name = Key::from_event(key).map_or_else(String::new, |k| k.to_string());
        if action.is_none() && ctrl_c(key) {
            self.pending_record.push((Action::Quit, name));
            effects.extend(self.console.quit());
            return effects;
        }
        if arrival.burst {
            if arrival.started
                && let Some(c) = self.console.confirm.take()
            {
                // A burst answers no question: the one before it goes too.
                self.gate.let_question_go(c.what);
            }
            if self.console.prompt.is_some() {
                // Pasted without bracketed paste: text, but an enter among
                // it does not load (the operator checks the path first).
                if key.code == KeyCode::Enter {
                    self.gate.drop_key(true);
                    return effects;
                }
                effects.extend(self.dispatch(key, at));
                return effects;
            }
            if action == Some(Action::Stop) {
                effects.extend(self.act(Action::Stop, name));
            } else {
                self.gate.drop_key(false);
            }
            return effects;
        }
        if self.console.prompt.is_none() {
            if let Some(said) = self.gate.caps_evidence(keymap, key) {
                self.console.warn(said);
                return effects;
            }
            let answers = self.console.confirm.as_ref().is_some_and(|c| Some(c.action) == action);
            if action.is_some_and(|a| a.is_dangerous()) || answers {
                self.gate.hold(*key, at);
                return effects;
            }
        }
        effects.extend(self.dispatch(key, at));
        effects
    }

    /// A key past the gate: the file prompt's text while it is open (there a
    /// stop key that is not a character, and ctrl-c, act), else its binding,
    /// asking first where Caps Lock may have made it.
    fn dispatch(&mut self, key: &KeyEvent, at: Instant) -> Vec<Effect> {
        let keymap = &self.settings.keymap;
        let action = keymap.action(key);
        let name = Key::from_event(key).map_or_else(String::new, |k| k.to_string());
        if self.console.prompt.is_some() {
            // A path may hold a space: a stop key that types a character is
            // text, as long as another stop key is not.
            let typed = Key::from_event(key).is_some_and(|k| k.is_printable());
            let other_stop = keymap.keys_for(Action::Stop).iter().any(|k| !k.is_printable());
            if action == Some(Action::Stop) && !(typed && other_stop) {
                return self.act(Action::Stop, name);
            }
            let edit = match key.code {
                KeyCode::Enter => Some(PromptKey::Enter),
                KeyCode::Backspace => Some(PromptKey::Backspace),
                KeyCode::Esc => Some(PromptKey::Cancel),
                KeyCode::Char(c) if !key.modifiers.contains(KeyModifiers::CONTROL) => Some(PromptKey::Char(c)),
                _ => None,
            };
            return edit.map_or_else(Vec::new, |e| self.console.prompt_key(e));
        }
        let Some(action) = action else { return Vec::new() };
        let effects = match super::input::ambiguous(keymap, key) {
            Some((letter, _, meant)) if self.console.confirm.is_none() => {
                self.pending_record.push((action, name.clone()));
                match self.gate.caps() {
                    Some((capital, lower)) => self.console.warn(format!(
                        "refused: Caps Lock seems to be on ({capital} came for {lower}), so {name} may have been meant as {letter} ({}): turn Caps Lock off, then press {name} again",
                        meant.help()
                    )),
                    None => {
                        let what = match action {
                            Action::Home => {
                                let arm = &self.console.profile.arms[self.console.selected].name;
                                format!("home the {arm} arm at half speed")
                            }
                            Action::ResetStop => "reset the latched E-STOP".to_string(),
                            other => other.help().to_string(),
                        };
                        self.console.ask(
                            action,
                            format!(
                                "{what} (if you meant {letter}, {}: Caps Lock is on, turn it off)",
                                meant.help()
                            ),
                        );
                    }
                }
                Vec::new()
            }
            _ => self.act(action, name),
        };
        self.gate.note_question(self.console.confirm.as_ref(), at);
        effects
    }

    /// The open question goes when its time is up, counted from the arrival
    /// of the key that asked, by `now` (a key's arrival, or the clock).
    fn expire_question(&mut self, now: Instant) {
        let within = Duration::from_secs_f64(super::state::CONFIRM_WITHIN);
        if self.gate.question_expired(self.console.confirm.as_ref(), now, within) {
            self.console.let_go();
        }
        self.gate.note_question(self.console.confirm.as_ref(), now);
    }

    /// Pasted text: the file prompt's, whole (control characters dropped, so
    /// that a newline does not load), when it is open; never keys.
    fn paste(&mut self, text: &str) {
        if self.console.prompt.is_some() {
            for c in text.chars().filter(|c| !c.is_control()) {
                self.console.prompt_key(PromptKey::Char(c));
            }
            return;
        }
        let n = text.chars().count();
        self.console.warn(format!(
            "ignored pasted text ({n} characters): paste only into the file prompt ({}); keys act only when typed",
            self.console.key(Action::LoadPath)
        ));
    }

    /// Once a tick: the held key whose time has come, the end of a burst.
    async fn gate_tick(&mut self) {
        let now = Instant::now();
        if let Some((held, at)) = self.gate.due(now) {
            let effects = self.dispatch(&held, at);
            self.effects(effects).await;
            for (action, key) in std::mem::take(&mut self.pending_record) {
                self.record_action(action, key);
            }
            self.changes += 1;
        }
        let prompt_key = self.console.key(Action::LoadPath).to_string();
        if let Some(said) = self.gate.burst_over(now, &prompt_key) {
            self.console.warn(said);
        }
        self.expire_question(now);
    }

    fn act(&mut self, action: Action, key: String) -> Vec<Effect> {
        // Logged and recorded once what it asked for is on the wire (a stop's
        // quick-stop is its first effect).
        self.pending_record.push((action, key));
        self.console.act(action)
    }

    /// The stream's period: the idle one while the console is idle (and its
    /// own is shorter), else its own, from the moment anything is sent to
    /// answer or to move (an enable included).
    fn pace(&mut self, tick: &mut super::metronome::Metronome) {
        let slow = self.console.idle() && IDLE_PERIOD > self.settings.period;
        if slow != self.slow {
            self.slow = slow;
            tick.set_period(if slow { IDLE_PERIOD } else { self.settings.period });
            tracing::debug!(idle = slow, "stream period");
        }
    }

    /// Diagnostics dropped since last said, at most every `DROPPED_EVERY`.
    fn say_dropped(&mut self) {
        let dropped = crate::diagnostics::dropped();
        if dropped > self.dropped_said && self.dropped_at.is_none_or(|t| t.elapsed() >= DROPPED_EVERY) {
            self.dropped_said = dropped;
            self.dropped_at = Some(Instant::now());
            self.console.warn(crate::diagnostics::dropped_words(dropped));
        }
    }

    fn record_action(&self, action: Action, key: String) {
        tracing::debug!(action = action.name(), "key");
        if let Some(r) = &self.recorder {
            r.record(Record::Action(ActionRecord { action: action.name().into(), key }));
        }
    }

    async fn effects(&mut self, effects: Vec<Effect>) {
        for effect in effects {
            match effect {
                Effect::Send(message) => self.send(message).await,
                Effect::Solve(job) => {
                    let Some(feedback) = self.feedback.upgrade() else { continue };
                    // Off the real-time path: the solver may take milliseconds.
                    tokio::task::spawn_blocking(move || {
                        let _ = feedback.send(Input::Solved(job.run()));
                    });
                }
                Effect::Load(path) => {
                    let profile = self.console.profile.clone();
                    let start = self.console.start_shapes();
                    let Some(feedback) = self.feedback.upgrade() else { continue };
                    let recorder = self.recorder.clone();
                    tokio::task::spawn_blocking(move || {
                        let result = load(&path, &profile, &start);
                        tracing::info!(path = %path.display(), ok = result.is_ok(), "sequence loaded");
                        // Built here, not on the stream's thread: a long plan's points.
                        if let (Some(r), Ok((sequence, plan))) = (&recorder, &result) {
                            r.record(plan_record(&path, sequence, plan));
                        }
                        let from_home_passes = result.as_ref().is_ok_and(|(sequence, plan)| {
                            super::sequence::SequenceRun::passes_from_home(&profile, sequence, plan, &start)
                        });
                        let _ = feedback.send(Input::Loaded { path, result, start, from_home_passes });
                    });
                }
                Effect::Quit => self.quit = true,
            }
        }
    }

    /// A new session: say so, and whether the pack's limits are this profile's.
    fn welcome(&mut self, limits: [u8; 8]) {
        let differ = limits != self.limits;
        self.console.link.limits_differ = differ;
        tracing::info!(session = ?self.link.session(), limits_differ = differ, "session started");
        if differ {
            self.console.warn(
                "the pack enforces other limits than this console's profile: arming is refused; \
                 give the pack and the console the same profile file",
            );
        }
    }

    /// Send a message now; a failure is said and recorded, never dropped.
    async fn send(&mut self, message: Message) {
        match self.link.send(message.clone()).await {
            // Its answer is matched by this number.
            Ok(Some(sequence)) => self.console.sent(&message, sequence),
            Ok(None) => {}
            Err(e) => {
                tracing::warn!(error = %e, "command not sent");
                self.console.warn(format!("command not sent: {e}; check the link"));
            }
        }
    }

    /// Quick-stop every motor and disarm, for an exit the operator did not ask for.
    async fn stop(&mut self, why: &str) {
        // The quick-stop first, then the word of it.
        let effects = self.console.act(Action::Stop);
        self.effects(effects).await;
        tracing::warn!(why, "stopping the robot: quick-stop sent");
    }

    /// Refusals that mean the two ends do not match, said once each: they
    /// explain a link that never comes up.
    fn explain_refusals(&mut self) {
        const MISMATCHES: [(&str, &str); 2] = [
            (
                "Version1",
                "the pack speaks protocol version 1, which this console refuses: update the pack's \
                 firmware to version 2 (docs/protocol.md)",
            ),
            (
                "BadSignature",
                "frames from the pack are signed with another key: give the pack and the console the same \
                 key file (--key)",
            ),
        ];
        for (i, (name, what)) in MISMATCHES.iter().enumerate() {
            if self.explained & (1 << i) == 0 && self.link.stats.errors.get(*name).is_some_and(|&n| n > 0) {
                self.explained |= 1 << i;
                tracing::warn!(refusal = name, "the link's two ends do not match");
                self.console.warn(*what);
            }
        }
    }

    fn snapshot(&mut self) {
        self.changes = 0;
        self.explain_refusals();
        self.last_publish = Instant::now();
        self.published = (self.console.said, self.console.armed(), self.console.link_lost);
        // Copied for the screen here, not at every tick: the error counts are
        // keyed by strings.
        self.console.link.stats.clone_from(&self.link.stats);
        self.console.link.since_last = self.link.since_last();
        self.console.link.unauthenticated = self.link.unauthenticated();
        self.console.link.session = self.link.session();
        if let Some(r) = &self.recorder {
            self.console.recording = Some(r.view());
        }
        if let Some(v) = &self.view {
            self.console.viewer = Some(v.viewer.view());
        }
        let snapshot = Snapshot {
            console: self.console.clone(),
            inputs: self.inputs,
            at: Instant::now(),
            quit: self.quit,
            holding: self.gate.holding(),
        };
        self.publish.send_replace(Arc::new(snapshot));
    }

    /// One period of the stream: the telemetry that came, loss, the setpoint,
    /// the commands due again, and now and then the statistics and a snapshot.
    async fn tick(&mut self) {
        let now = Instant::now();
        let dt = (now - self.last_tick).as_secs_f64().min(if self.slow { IDLE_MAX_DT } else { MAX_DT });
        self.last_tick = now;
        // Telemetry is taken here, not woken for: every frame that has come.
        // At most a few frames' worth a tick: a peer flooding the link cannot
        // hold the stream (the rest wait for the next tick, or are dropped by
        // the socket's buffer and counted as lost).
        let mut taken = 0;
        while taken < FRAMES_PER_TICK
            && let Some(frame) = self.link.try_frame()
        {
            taken += 1;
            match frame {
                Ok(frame) => match frame.message {
                    Message::Telemetry(t) => {
                        self.console.telemetry(*t);
                        if let Some(r) = &self.recorder {
                            r.record(Record::telemetry(frame.sequence, &t, &self.console.commanded));
                        }
                    }
                    Message::Ack { sequence, command, reply } => self.console.acknowledged(sequence, command, reply),
                    Message::Welcome { limits, .. } => self.welcome(limits),
                    _ => {}
                },
                Err(e) => {
                    // A UDP peer that is not there yet answers "connection
                    // refused"; the loss timeout tells the operator.
                    tracing::debug!(error = %e, "receive failed");
                    break;
                }
            }
        }
        let lost = self.link.lost(self.settings.timeout, self.opened);
        if lost {
            self.console.lost();
        }
        let setpoint = self.console.setpoint(dt);
        // A lost link gets no setpoints: were the pack still hearing the
        // console (only the way back lost), they would keep its watchdog fed
        // and it armed. Hellos go on, to find it again.
        let sent = if lost {
            self.link.hello_if_due().await.map(|()| None)
        } else {
            self.link.send(Message::Setpoint(setpoint)).await
        };
        match sent {
            Ok(sent) => {
                if let (Some(r), Some(sequence)) = (&self.recorder, sent) {
                    r.record(Record::setpoint(sequence, &setpoint));
                }
            }
            Err(e) => {
                self.failures += 1;
                // Once a second at most: a dead link fails at every tick.
                if self.failures % 1000 == 1 {
                    tracing::warn!(error = %e, failures = self.failures, "setpoint not sent");
                }
            }
        }
        for message in self.console.take_outgoing() {
            self.send(message).await;
        }
        if let Some(r) = &self.recorder {
            let event = match (lost, self.was_lost) {
                (true, false) => Some("lost"),
                (false, true) => Some("back"),
                _ if self.stats_at.elapsed() >= Duration::from_secs(1) => Some("stats"),
                _ => None,
            };
            if let Some(event) = event {
                self.stats_at = Instant::now();
                r.record(link_record(event, &self.link.stats));
            }
        }
        self.was_lost = lost;
        self.say_dropped();
        self.offer_view(now);
        let busy = self.console.busy();
        if busy != self.realtime {
            self.realtime = busy;
            let granted = set_realtime(busy);
            tracing::debug!(realtime = busy, granted, "stream thread scheduling");
        }
        let lively = busy || self.last_input.elapsed() < Duration::from_secs(1);
        let rate = if lively { SNAPSHOT_RATE } else { SNAPSHOT_RATE_STILL };
        // Something said, armed or disarmed, lost or back: shown at once.
        let news = (self.console.said, self.console.armed(), self.console.link_lost) != self.published;
        // Inputs since the last snapshot are shown now; with nothing new, at
        // the rate (the terminal counts a silent stream as stalled).
        if news || self.changes > 0 || self.last_publish.elapsed().as_secs_f64() >= 1.0 / rate {
            self.record_run();
            self.snapshot();
        }
    }

    /// A sample for the viewer, at its rate. One it could not take is offered
    /// again (with the messages said since) at the next.
    fn offer_view(&mut self, now: Instant) {
        let Some(feed) = &mut self.view else { return };
        if feed.last.is_some_and(|l| now.duration_since(l).as_secs_f64() < 1.0 / crate::viewer::live::RATE_HZ) {
            return;
        }
        feed.last = Some(now);
        let sample = ViewSample::of(&self.console, crate::record::now_ns(), feed.since);
        let said = sample.said;
        if feed.viewer.offer(sample) {
            feed.since = said;
        }
    }

    /// Where a loaded sequence's run is.
    fn record_run(&self) {
        let (Some(r), Some(run)) = (&self.recorder, &self.console.sequence) else { return };
        if let Some(place) = run.place(&self.console.profile, run.clock) {
            let p = place.target.position;
            r.record(Record::Run(RunRecord {
                state: run.state.name().into(),
                clock_s: run.clock,
                stage: place.stage,
                arm: place.arm,
                planned_mm: [p.x, p.y, p.z],
                halted: match &run.state {
                    super::sequence::RunState::Paused { halted } => halted.clone(),
                    _ => None,
                },
            }));
        }
    }
}

/// Read and plan a sequence file.
pub fn load(path: &std::path::Path, profile: &Profile, start: &[ArmShape]) -> Result<(Sequence, Plan), String> {
    Sequence::load(path, &ListOptions::default())
        .map(|sequence| {
            let plan = Planner::new(profile).plan_from(&sequence, start);
            (sequence, plan)
        })
        .map_err(|e| {
            let why = e.to_string().replace('\n', "; ");
            // A relative path starts where the console was started: say where.
            match std::env::current_dir() {
                Ok(dir) if path.is_relative() => format!("{why} (a relative path starts in {})", dir.display()),
                _ => why,
            }
        })
}

/// The record of a sequence loaded: its plan, point by point.
pub fn plan_record(path: &std::path::Path, sequence: &Sequence, plan: &Plan) -> Record {
    Record::Plan(PlanRecord {
        path: path.display().to_string(),
        name: sequence.name.clone(),
        passed: plan.passed(),
        failure: plan.failures.first().map(ToString::to_string),
        stages: sequence.stages.iter().map(|s| s.name()).collect(),
        points: plan
            .points
            .iter()
            .map(|p| [p.time, p.arm as f64, p.stage as f64, p.target.x, p.target.y, p.target.z])
            .collect(),
    })
}
