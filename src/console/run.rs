//! The console's event loop: the terminal, the keys and the link, on tokio.
//!
//! Two halves that share the `Console` behind a mutex held only for
//! microseconds at a time:
//! - `drive`, a task on the runtime's worker threads, owns the link: the
//!   setpoint stream at its fixed rate (which also feeds the pack's watchdog),
//!   the telemetry coming back, the operator's commands, and link-loss detection;
//! - `interact`, on the calling thread, owns the terminal: keys, resizes and a
//!   redraw tick. Drawing writes to a terminal that may be slow (SSH), so it never
//!   runs on a thread the stream needs.

use super::action::Action;
use super::keymap::Keymap;
use super::state::{Console, Effect, PromptKey};
use super::view::{Theme, draw};
use crate::link::protocol::{Command, Message};
use crate::link::transport::{Address, Link};
use crate::path::{ListOptions, Planner, Sequence};
use crate::profile::Profile;
use crate::record::{ActionRecord, LinkRecord, LogRecord, PlanRecord, Record, Recorder, RunRecord, SessionRecord};
use anyhow::Context;
use crossterm::event::{Event, KeyCode, KeyEvent, KeyEventKind, KeyModifiers};
use futures_util::StreamExt;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::{Duration, Instant};
use tokio::sync::mpsc;

/// Everything the console needs to start.
#[derive(Debug, Clone)]
pub struct Options {
    pub address: Address,
    pub profile: Profile,
    pub keymap: Keymap,
    pub theme: Theme,
    pub log_path: Option<PathBuf>,
    /// Setpoints per second.
    pub rate_hz: f64,
    /// No telemetry for this long and the link counts as lost.
    pub link_timeout: Duration,
    /// A sequence to load at the start.
    pub sequence: Option<PathBuf>,
    /// Where to record the session (`None`: not recorded), and the profile's
    /// text for the recording.
    pub record: Option<PathBuf>,
    pub profile_text: String,
}

/// What the terminal loop, the link loop and the tests share: the state, the
/// way to the link, and the recording.
#[derive(Debug, Clone)]
pub struct Session {
    pub shared: Shared,
    pub commands: mpsc::UnboundedSender<Message>,
    pub recorder: Option<Arc<Recorder>>,
}

/// Redraws per second.
const FRAME_RATE: f64 = 20.0;
/// The longest interval one setpoint may cover: after a stall the stream
/// resumes at its rate limit, it does not catch up in one jump.
const MAX_DT: f64 = 0.01;

/// The console's state, shared by the two halves.
pub type Shared = Arc<Mutex<Console>>;

/// Lock the state; a panic elsewhere while it was held does not stop the stop key.
pub fn lock(shared: &Shared) -> MutexGuard<'_, Console> {
    shared.lock().unwrap_or_else(|poisoned| poisoned.into_inner())
}

/// Open the link (starting the in-process mock pack for `mock`), take over the
/// terminal, and run until the operator quits or the session hangs up.
pub fn run(options: Options) -> anyhow::Result<()> {
    let runtime = tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build()?;
    runtime.block_on(async move {
        let (link, mock) = crate::mock::serve::connect(&options.address, &options.profile).await?;
        let mut console = Console::new(options.profile.clone());
        console.use_keymap(&options.keymap);
        console.link.address = match options.address {
            Address::Mock => "mock (built-in simulated pack)".into(),
            ref a => a.to_string(),
        };
        console.log_path = options.log_path.as_ref().map(|p| p.display().to_string());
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
                    console.say(format!(
                        "not recording: cannot create {}: {e}; the robot runs unrecorded",
                        path.display()
                    ));
                    None
                }
            }
        });
        let shared: Shared = Arc::new(Mutex::new(console));
        let (commands, outgoing) = mpsc::unbounded_channel();
        let session = Session { shared: shared.clone(), commands, recorder: recorder.clone() };
        if let Some(path) = &options.sequence {
            session.load(path);
        }
        let period = Duration::from_secs_f64(1.0 / options.rate_hz);
        let stream =
            tokio::spawn(drive(link, shared.clone(), outgoing, recorder.clone(), period, options.link_timeout));
        tracing::info!(address = %options.address, rate_hz = options.rate_hz, "console started");

        let mut terminal = ratatui::try_init()?;
        let result = interact(&mut terminal, &session, &options.keymap, &options.theme).await;
        if let Err(e) = &result {
            // However the terminal ended, the robot stops before the console goes.
            session.stop(&format!("{e:#}"));
        }
        // Not `restore`, which prints its error: a terminal that hung up has no
        // stderr either, and printing there would panic on the way out.
        if let Err(e) = ratatui::try_restore() {
            tracing::warn!(error = %e, "cannot restore the terminal");
        }

        // The quick-stop that quitting queued goes out before the stream ends.
        drop(session);
        let _ = tokio::time::timeout(Duration::from_millis(500), stream).await;
        drop(mock);
        if let Some(r) = &recorder {
            r.finish();
        }
        tracing::info!("console stopped");
        result
    })
}

/// What a key asks for: its binding, or for ctrl-c when nothing binds it, quit
/// (which stops the robot first). Key releases are ignored (terminals over SSH
/// send none; those that do would jog twice).
pub fn key_action(keymap: &Keymap, key: &KeyEvent) -> Option<Action> {
    if key.kind == KeyEventKind::Release {
        return None;
    }
    keymap.action(key).or_else(|| {
        (key.code == KeyCode::Char('c') && key.modifiers.contains(KeyModifiers::CONTROL)).then_some(Action::Quit)
    })
}

impl Session {
    /// Apply one key to the state and queue what it sends; true when it quits.
    /// While the file prompt is open, keys are its text, but the stop key still
    /// stops (and closes the prompt) and ctrl-c still quits.
    pub fn press(&self, keymap: &Keymap, key: &KeyEvent) -> bool {
        if key.kind == KeyEventKind::Release {
            return false;
        }
        let action = key_action(keymap, key);
        let prompting = lock(&self.shared).prompt.is_some();
        let effects = if prompting && !matches!(action, Some(Action::Stop | Action::Quit)) {
            let edit = match key.code {
                KeyCode::Enter => Some(PromptKey::Enter),
                KeyCode::Backspace => Some(PromptKey::Backspace),
                KeyCode::Char(c) if !key.modifiers.contains(KeyModifiers::CONTROL) => Some(PromptKey::Char(c)),
                _ => None,
            };
            match edit {
                Some(edit) => lock(&self.shared).prompt_key(edit),
                None => return false,
            }
        } else {
            let Some(action) = action else { return false };
            tracing::debug!(action = action.name(), "key");
            if let Some(r) = &self.recorder {
                let key = crate::console::keymap::Key::from_event(key).map_or_else(String::new, |k| k.to_string());
                r.record(Record::Action(ActionRecord { action: action.name().into(), key }));
            }
            lock(&self.shared).act(action)
        };
        let mut quit = false;
        for effect in effects {
            match effect {
                Effect::Send(message) => {
                    let _ = self.commands.send(message);
                }
                Effect::Load(path) => self.load(&path),
                Effect::Quit => quit = true,
            }
        }
        quit
    }

    /// Read and plan a sequence file, outside the lock (planning a long path
    /// takes a while, and the stream must not wait for it), and hand it over.
    pub fn load(&self, path: &Path) {
        let (profile, start) = {
            let console = lock(&self.shared);
            (console.profile.clone(), console.start_shapes())
        };
        let result = Sequence::load(path, &ListOptions::default())
            .map(|sequence| {
                let plan = Planner::new(&profile).plan_from(&sequence, &start);
                (sequence, plan)
            })
            .map_err(|e| e.to_string().replace('\n', "; "));
        tracing::info!(path = %path.display(), ok = result.is_ok(), "sequence loaded");
        if let (Some(r), Ok((sequence, plan))) = (&self.recorder, &result) {
            r.record(Record::Plan(PlanRecord {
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
            }));
        }
        lock(&self.shared).loaded(path.display().to_string(), result, start);
    }

    /// Quick-stop every motor and disarm, for an exit the operator did not ask for.
    fn stop(&self, why: &str) {
        tracing::warn!(why, "stopping the robot");
        lock(&self.shared).act(Action::Stop);
        let _ = self.commands.send(Message::command(Command::QuickStop, 0));
    }
}

async fn interact(
    terminal: &mut ratatui::DefaultTerminal,
    session: &Session,
    keymap: &Keymap,
    theme: &Theme,
) -> anyhow::Result<()> {
    let mut logged = 0;
    let mut events = crossterm::event::EventStream::new();
    let mut redraw = tokio::time::interval(Duration::from_secs_f64(1.0 / FRAME_RATE));
    redraw.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let mut hangup = hangup_signals()?;
    loop {
        tokio::select! {
            event = events.next() => match event {
                Some(Ok(Event::Key(key))) => {
                    if session.press(keymap, &key) {
                        return Ok(());
                    }
                }
                Some(Ok(Event::Resize(..))) => paint(terminal, session, keymap, theme, &mut logged).context("cannot draw")?,
                Some(Ok(_)) => {}
                Some(Err(e)) => return Err(anyhow::anyhow!("cannot read the terminal: {e}")),
                None => {
                    session.stop("the terminal closed");
                    return Ok(());
                }
            },
            _ = redraw.tick() => paint(terminal, session, keymap, theme, &mut logged).context("cannot draw")?,
            _ = hangup.recv() => {
                // The SSH session dropped or the console was told to end: stop first.
                session.stop("hung up or terminated");
                return Ok(());
            }
        }
    }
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

/// Draw from a copy of the state, so that the lock is not held while the
/// terminal is written to.
/// Each frame also records what the operator was told since the last one, and
/// where a loaded sequence's run is.
fn paint(
    terminal: &mut ratatui::DefaultTerminal,
    session: &Session,
    keymap: &Keymap,
    theme: &Theme,
    logged: &mut u64,
) -> anyhow::Result<()> {
    let snapshot = {
        let mut console = lock(&session.shared);
        console.refresh_measured();
        if let Some(r) = &session.recorder {
            console.recording = Some(r.view());
        }
        console.clone()
    };
    if let Some(r) = &session.recorder {
        record_frame(r, &snapshot, logged);
    }
    terminal.draw(|frame| draw(frame, &snapshot, keymap, theme))?;
    Ok(())
}

/// New messages of the console's log, and the run's place.
pub fn record_frame(recorder: &Recorder, console: &Console, logged: &mut u64) {
    let new = console.said.saturating_sub(*logged).min(console.log.len() as u64) as usize;
    for (t, text) in console.log.iter().skip(console.log.len() - new) {
        recorder.record(Record::Log(LogRecord { console_time_s: *t, text: text.clone() }));
    }
    *logged = console.said;
    if let Some(run) = &console.sequence
        && let Some(place) = run.place(&console.profile, run.clock)
    {
        let p = place.target.position;
        recorder.record(Record::Run(RunRecord {
            state: run.state.name().into(),
            clock_s: run.clock,
            stage: place.stage,
            arm: place.arm,
            planned_mm: [p.x, p.y, p.z],
        }));
    }
}

fn link_record(event: &str, stats: &crate::link::stats::LinkStats) -> Record {
    Record::Link(LinkRecord {
        event: event.into(),
        sent: stats.sent,
        received: stats.received,
        lost: stats.lost,
        stale: stats.stale,
        resyncs: stats.resyncs,
        errors: stats.errors.clone(),
        round_trip_ms: stats.round_trip_mean.map(|s| s * 1e3),
    })
}

/// The link's half: setpoints at `period`, telemetry in, commands out, until
/// the command channel closes. Never waits on the terminal.
pub async fn drive(
    mut link: Link,
    shared: Shared,
    mut commands: mpsc::UnboundedReceiver<Message>,
    recorder: Option<Arc<Recorder>>,
    period: Duration,
    timeout: Duration,
) {
    let mut was_lost = false;
    let mut stats_at = Instant::now();
    let mut tick = tokio::time::interval(period);
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let opened = Instant::now();
    let mut last = Instant::now();
    let mut failures = 0u64;
    loop {
        tokio::select! {
            biased;
            command = commands.recv() => match command {
                Some(message) => {
                    if let Err(e) = link.send(message).await {
                        tracing::warn!(error = %e, "command not sent");
                        lock(&shared).say(format!("command not sent: {e}; check the link"));
                    }
                }
                None => break,
            },
            _ = tick.tick() => {
                let now = Instant::now();
                let dt = (now - last).as_secs_f64().min(MAX_DT);
                last = now;
                let lost = link.lost(timeout, opened);
                let setpoint = {
                    let mut console = lock(&shared);
                    if lost {
                        console.lost();
                    }
                    console.link.stats.clone_from(&link.stats);
                    console.link.since_last = link.since_last();
                    console.setpoint(dt)
                };
                match link.send(Message::Setpoint(setpoint)).await {
                    Ok(sequence) => {
                        if let Some(r) = &recorder {
                            r.record(Record::setpoint(sequence, &setpoint));
                        }
                    }
                    Err(e) => {
                        failures += 1;
                        // Once a second at most: a dead link fails at every tick.
                        if failures % 1000 == 1 {
                            tracing::warn!(error = %e, failures, "setpoint not sent");
                        }
                    }
                }
                if let Some(r) = &recorder {
                    let event = match (lost, was_lost) {
                        (true, false) => Some("lost"),
                        (false, true) => Some("back"),
                        _ if stats_at.elapsed() >= Duration::from_secs(1) => Some("stats"),
                        _ => None,
                    };
                    if let Some(event) = event {
                        stats_at = Instant::now();
                        r.record(link_record(event, &link.stats));
                    }
                }
                was_lost = lost;
            }
            frame = link.next_frame() => match frame {
                Ok(frame) => match frame.message {
                    Message::Telemetry(t) => {
                        let commanded = {
                            let mut console = lock(&shared);
                            console.telemetry(*t);
                            console.commanded
                        };
                        if let Some(r) = &recorder {
                            r.record(Record::telemetry(frame.sequence, &t, &commanded));
                        }
                    }
                    Message::Ack { command, reply, .. } => lock(&shared).acknowledged(command, reply),
                    _ => {}
                },
                Err(e) => {
                    // A UDP peer that is not there yet answers with "connection refused";
                    // the loss timeout tells the operator, so only pause and go on.
                    tracing::debug!(error = %e, "receive failed");
                    tokio::time::sleep(period).await;
                }
            },
        }
    }
    // The recording ends with the link's final count.
    if let Some(r) = &recorder {
        r.record(link_record("stats", &link.stats));
    }
}
