//! Replay: the console's screens driven by a recording instead of a pack.
//! Nothing is sent anywhere. Pure: `Replay::advance` moves a console through
//! the records by the replay's own clock; the terminal loop is `run`.

use super::action::Action;
use super::keymap::Keymap;
use super::state::Console;
use super::view::{Theme, draw};
use crate::cables::shape_from_lengths;
use crate::ik::Target;
use crate::kinematics::tool_pose;
use crate::link::protocol::{MOTORS, MotorReport, MotorState, PackState, Telemetry};
use crate::profile::Profile;
use crate::record::read::Recording;
use crate::record::{Record, TelemetryRecord};
use std::time::{Duration, Instant};

/// Replay speeds.
const SPEEDS: [f64; 7] = [0.125, 0.25, 0.5, 1.0, 2.0, 4.0, 8.0];

#[derive(Debug)]
pub struct Replay {
    pub file: String,
    records: Vec<(u64, Record)>,
    start: u64,
    pub duration: f64,
    /// Seconds into the recording.
    pub clock: f64,
    cursor: usize,
    speed: usize,
    pub paused: bool,
}

impl Replay {
    /// A replay of `recording`, and the console it drives (built on the
    /// profile the session ran with).
    pub fn new(file: String, recording: Recording) -> Result<(Replay, Console), crate::profile::ProfileError> {
        let records = recording.records;
        let start = records.first().map_or(0, |r| r.0);
        let end = records.last().map_or(0, |r| r.0);
        let recorded = records.iter().find_map(|(_, r)| match r {
            Record::Session(s) => Some(Profile::from_toml(&s.profile_toml, &s.profile_source)),
            _ => None,
        });
        // The profile the session ran with; if it no longer validates (a newer
        // tendon is stricter) the built-in one stands in, and the replay says so.
        let (profile, fallback) = match recorded {
            Some(Ok(p)) => (p, None),
            Some(Err(e)) => {
                let first = e.to_string().lines().next().unwrap_or_default().to_string();
                (
                    Profile::builtin()?,
                    Some(format!(
                        "the recorded profile no longer validates ({first}): replayed on the built-in profile, whose cables and limits may differ"
                    )),
                )
            }
            None => (
                Profile::builtin()?,
                Some("the recording holds no profile: replayed on the built-in profile".to_string()),
            ),
        };
        let mut console = Console::new(profile);
        // A replay from the first record: the console sends nothing, and knows it.
        console.banner = Some("REPLAY".into());
        if let Some(why) = fallback {
            console.say(why);
        }
        if recording.truncated {
            console.say("this recording ends mid-chunk (the console was killed): replayed to its last complete chunk");
        }
        let replay = Replay {
            file,
            records,
            start,
            duration: end.saturating_sub(start) as f64 * 1e-9,
            clock: 0.0,
            cursor: 0,
            speed: 3,
            paused: false,
        };
        Ok((replay, console))
    }

    pub fn speed(&self) -> f64 {
        SPEEDS[self.speed]
    }

    /// Move the replay clock on by `dt` of wall time (unless paused) and apply
    /// every record up to it.
    pub fn advance(&mut self, console: &mut Console, dt: f64) {
        if !self.paused {
            self.clock = (self.clock + dt * self.speed()).min(self.duration);
        }
        self.apply(console);
    }

    /// Jump `seconds` ahead (stepping while paused).
    pub fn step(&mut self, console: &mut Console, seconds: f64) {
        self.clock = (self.clock + seconds).min(self.duration);
        self.apply(console);
    }

    pub fn finished(&self) -> bool {
        self.cursor >= self.records.len()
    }

    fn apply(&mut self, console: &mut Console) {
        let until = self.start + (self.clock * 1e9) as u64;
        let mut moved = false;
        while let Some((time, record)) = self.records.get(self.cursor) {
            if *time > until {
                break;
            }
            self.cursor += 1;
            // Messages carry the recording's own time.
            console.now = time.saturating_sub(self.start) as f64 * 1e-9;
            match record {
                Record::Setpoint(s) => {
                    for (c, &p) in console.commanded.iter_mut().zip(&s.positions) {
                        *c = p;
                    }
                    console.armed = s.motion_enabled;
                    moved = true;
                }
                Record::Telemetry(t) => console.telemetry(telemetry(t)),
                Record::Log(l) => console.say(l.text.clone()),
                Record::Action(a) => console.say(format!("operator pressed {} ({})", a.key, a.action)),
                Record::Link(l) => {
                    let stats = &mut console.link.stats;
                    stats.sent = l.sent;
                    stats.received = l.received;
                    stats.lost = l.lost;
                    stats.stale = l.stale;
                    stats.sessions = l.sessions;
                    stats.errors = l.errors.clone();
                    stats.round_trip_mean = l.round_trip_ms.map(|m| m * 1e-3);
                    match l.event.as_str() {
                        "lost" => console.lost(),
                        "back" => console.link_lost = false,
                        _ => {}
                    }
                }
                Record::Session(s) => console.link.address = format!("replay of {} ({})", self.file, s.link),
                Record::Plan(p) => console.say(format!("sequence loaded: {} ({})", p.name, p.path)),
                Record::Run(_) => {}
            }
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
    }

    /// What the operator's keys mean in a replay.
    pub fn key(&mut self, console: &mut Console, action: Action) -> bool {
        match action {
            Action::Quit => return true,
            Action::Stop | Action::RunPause => self.paused = !self.paused,
            Action::StepForward => self.step(console, 1.0),
            Action::SpindleFaster | Action::SpeedOverride => self.speed = (self.speed + 1).min(SPEEDS.len() - 1),
            Action::SpindleSlower => self.speed = self.speed.saturating_sub(1),
            Action::Help | Action::NextPanel => {
                console.act(action);
            }
            _ => console.say("replay: nothing is sent; space pauses, . steps a second, +/- change the speed, q quits"),
        }
        false
    }

    /// The status for the link panel's address line.
    pub fn status(&self) -> String {
        format!(
            "REPLAY {:.1} / {:.1} s at {}x{}",
            self.clock,
            self.duration,
            self.speed(),
            if self.paused { ", PAUSED" } else { "" }
        )
    }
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
        spindle_rpm: t.spindle_rpm,
        refused: t.refused,
        motors,
    }
}

/// Replay `recording` in the terminal until the operator quits.
pub fn run(file: String, recording: Recording, keymap: &Keymap, theme: &Theme) -> anyhow::Result<()> {
    let (mut replay, mut console) = Replay::new(file, recording)?;
    console.use_keymap(keymap);
    let mut terminal = ratatui::try_init()?;
    let result = (|| -> anyhow::Result<()> {
        let mut last = Instant::now();
        loop {
            let now = Instant::now();
            replay.advance(&mut console, (now - last).as_secs_f64());
            last = now;
            console.refresh_measured();
            console.banner = Some(replay.status());
            terminal.draw(|frame| draw(frame, &console, keymap, theme))?;
            if crossterm::event::poll(Duration::from_millis(50))?
                && let crossterm::event::Event::Key(key) = crossterm::event::read()?
                && let Some(action) = super::run::key_action(keymap, &key)
                && replay.key(&mut console, action)
            {
                return Ok(());
            }
        }
    })();
    if let Err(e) = ratatui::try_restore() {
        tracing::warn!(error = %e, "cannot restore the terminal");
    }
    result
}
