//! The console's state, changed only by operator actions (`act`), the pack's
//! frames (`telemetry`, `acknowledged`, `lost`), finished jobs (`solved`) and
//! the stream's tick (`setpoint`), so that every behaviour can be tested
//! without a terminal.
//!
//! Motion: every arm movement is a `Move` of the motion layer, planned and
//! checked off the real-time path (`Effect::Solve`) and followed by the tick;
//! a sequence follows its checked plan. The console is armed only while the
//! pack reports ARMED, and whenever it is not armed the goal of every arm is
//! where the arm is measured to be.

pub mod freshness;
mod pace;

use super::action::Action;
pub use super::arming::ARM_GRACE;
use super::arming::{Arming, Ended, Event, Refusal};
use super::commands::Commands;
pub use super::commands::{COMMAND_TIMEOUT, RESEND};
use super::keymap::Keymap;
use super::said::{Said, Severity};
use super::sequence::{OVERRIDES, RESUME_ANGLE, RESUME_CABLE, RESUME_TOLERANCE, RunState, SequenceRun};
use crate::cables::{CableLengths, shape_from_lengths, straight_lengths};
use crate::ik::{Mode, Settings, Target};
use crate::kinematics::tool_pose;
use crate::link::protocol::{
    Command, ESTOP_LATCHED, MOTION_ENABLED, MOTORS, Message, PACK_ESTOP, PackState, Reply, Setpoint, Telemetry,
};
use crate::link::stats::LinkStats;
use crate::math::{Rotation, Vec3, rad};
use crate::motion::guard::{Violation, WireGuard};
use crate::motion::job::{Goal, Job, Outcome};
use crate::motion::ramp::Glide;
use crate::motion::{Counts, MARGIN, Move, counts_of};
use crate::motors::arm_motors;
use crate::path::{Act, Plan, Sequence};
use crate::profile::{Motor, Profile, Tool};
use crate::record::{LogRecord, Record, Recorder};
use crate::shape::{ArmShape, CABLES, SECTIONS, unwrap_angle};
use std::collections::{BTreeMap, VecDeque};
use std::sync::Arc;
use std::time::Duration;

/// Jog steps: mm and degrees, smallest first.
pub const STEPS: [(f64, f64); 3] = [(0.1, 0.5), (1.0, 2.0), (5.0, 5.0)];
/// Log lines kept.
const LOG: usize = 200;
/// A pack armed while the console is not is quick-stopped at most this often, s.
const UNWANTED_STOP_EVERY: f64 = 1.0;
/// The measured shapes are fitted to the cables this often while anything
/// moves, and this often while all is still, s.
const FIT_PERIOD: f64 = 0.02;
const FIT_PERIOD_STILL: f64 = 0.1;
/// Telemetry this long after the pack acknowledged the reset of its E-STOP
/// latch may still have been sent before it, s.
const RESET_SEEN: f64 = 0.2;
/// Jogs waiting for the one being solved; more are refused.
const INTENTS: usize = 16;
/// Home goes at this share of the speed limits.
pub const HOME_SPEED: f64 = 0.5;
/// While it may not move, an arm's goal stays put unless a cable is measured
/// further than this from it, counts: a fit of noisy encoders is no better goal.
const SETTLE_COUNTS: f64 = 3.0;
/// Spindle speed until the operator sets one, rpm (within the spindle's top speed).
const SPINDLE_RPM: f64 = 3000.0;
/// An action that asks for a second press waits this long for it, s.
pub const CONFIRM_WITHIN: f64 = 3.0;
/// The smallest terminal that shows what keys do: below it only stop and quit act.
pub const MIN_SIZE: (u16, u16) = (60, 16);

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum JogFrame {
    Robot,
    Tool,
}

/// What a terminal too small for every panel shows, one at a time.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Panel {
    Overview,
    Sequence,
    Cables,
    Motors,
    Link,
}

impl Panel {
    pub const ALL: [Panel; 5] = [Panel::Overview, Panel::Sequence, Panel::Cables, Panel::Motors, Panel::Link];

    pub fn name(self) -> &'static str {
        match self {
            Panel::Overview => "overview",
            Panel::Sequence => "sequence",
            Panel::Cables => "cables",
            Panel::Motors => "motors",
            Panel::Link => "link and log",
        }
    }

    pub fn next(self) -> Panel {
        let i = Panel::ALL.iter().position(|&p| p == self).unwrap_or(0);
        Panel::ALL[(i + 1) % Panel::ALL.len()]
    }
}

#[derive(Debug, Clone)]
pub struct ArmState {
    /// Where the arm is being sent (the end of its moves), or where it is
    /// measured to be while it may not move.
    pub shape: ArmShape,
    pub target: Target,
    pub mode: Mode,
    /// Each section's phi, unwrapped along the arm's motion, rad.
    pub phi: [f64; SECTIONS],
    /// The shape the measured cables say the arm has, and how well they fit it
    /// (RMS cable residual, mm); `None` before telemetry.
    pub measured: Option<(ArmShape, f64)>,
    /// The move under way, and the one that follows it.
    pub moving: Option<Move>,
    pub next: Option<Move>,
    /// The measured tool point's speed.
    pub tip_speed: super::tools::TipSpeed,
}

impl ArmState {
    pub(crate) fn accept(&mut self, shape: ArmShape, target: Target) {
        for i in 0..SECTIONS {
            // A straight section has no phi to follow (nor has one bent by
            // less than a fit's noise): keep the last one.
            if shape.theta(i) > 1e-5 {
                self.phi[i] = unwrap_angle(shape.phi(i), self.phi[i]);
            }
        }
        self.shape = shape;
        self.target = target;
    }

    /// Whether the arm has a move under way or waiting.
    pub fn in_motion(&self) -> bool {
        self.moving.is_some() || self.next.is_some()
    }

    /// The shapes the arm will pass through from now: its moves' shapes, or
    /// where it rests.
    fn path(&self, arm: &crate::profile::Arm, motors: &[Motor; CABLES]) -> Vec<ArmShape> {
        let refs: [&Motor; CABLES] = std::array::from_fn(|c| &motors[c]);
        let mut shapes: Vec<ArmShape> = Vec::new();
        for m in self.moving.iter().chain(&self.next) {
            shapes.extend(m.shapes(arm, &refs, crate::motion::check::SPACING_MM));
        }
        if shapes.is_empty() {
            shapes.push(self.shape);
        }
        shapes
    }
}

pub use crate::motion::job::SolveReport;

/// What the console knows of its link, copied in by the loop that owns it.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct LinkView {
    pub address: String,
    pub stats: LinkStats,
    pub since_last: Option<Duration>,
    /// Frames signed with the all-zero key (no `--key`): anyone could make them.
    pub unauthenticated: bool,
    /// The session the pack named, once it has.
    pub session: Option<u64>,
    /// The pack's welcome named limits other than this console's profile's.
    pub limits_differ: bool,
}

/// What the console does to the world in answer to an event.
#[derive(Debug, Clone)]
pub enum Effect {
    Send(Message),
    /// Read this sequence file and plan it (`Console::loaded` takes the answer).
    Load(std::path::PathBuf),
    /// Run this job off the real-time path and hand its outcome to `Console::solved`.
    Solve(Box<Job>),
    Quit,
}

/// What a key does while the file prompt is open.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PromptKey {
    Char(char),
    Backspace,
    Enter,
    Cancel,
}

/// Something asked for that waits for the job before it.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Intent {
    /// A jog of `arm`, with the step and frame it was typed with.
    Jog {
        arm: usize,
        action: Action,
        step: usize,
        frame: JogFrame,
    },
    Home {
        arm: usize,
    },
    /// Take arm `arm` to `shape` (the return to a plan).
    Transit {
        arm: usize,
        shape: ArmShape,
    },
}

/// An irreversible action asked for once, waiting for its second press.
#[derive(Debug, Clone, PartialEq)]
pub struct Confirm {
    pub action: Action,
    /// Stream time by which the second press must come, s.
    pub until: f64,
    /// What it will do, as the operator was told.
    pub what: String,
}

/// The gripper's cable moving between open and closed.
#[derive(Debug, Clone, Copy, PartialEq)]
struct GripperMove {
    /// From `from`, and from the velocity it had there.
    glide: Glide,
    start: f64,
    from: f64,
    to: f64,
}

#[derive(Debug, Clone)]
pub struct Console {
    pub profile: Arc<Profile>,
    pub arms: Vec<ArmState>,
    pub selected: usize,
    pub frame: JogFrame,
    pub step: usize,
    /// Where the console is in arming the pack (`arming.rs`): it moves the
    /// robot only while `Armed`, which it is only while the pack reports ARMED.
    pub arming: Arming,
    pub link_lost: bool,
    pub pack: Option<Telemetry>,
    /// Each motor's current over about a second, for its warning.
    pub current_rms: super::watch::CurrentRms,
    pub gripper_closed: bool,
    pub spindle_on: bool,
    pub spindle_rpm: f64,
    pub help: bool,
    pub panel: Panel,
    pub solve: Option<SolveReport>,
    pub link: LinkView,
    /// Where diagnostics go, for the help screen.
    pub log_path: Option<String>,
    /// (seconds since start, message). Shared in chunks: every snapshot copies it.
    pub log: super::shared::SharedDeque<(f64, Said)>,
    /// Stream time, s.
    pub now: f64,
    /// Motor positions being commanded, counts (motors 1-19), as on the wire.
    pub commanded: [i32; MOTORS],
    /// The same, unrounded: what the motion layer carries from tick to tick.
    pub position: [f64; MOTORS],
    /// The first key bound to each action, for messages.
    keys: BTreeMap<Action, String>,
    /// The loaded sequence and its run.
    pub sequence: Option<SequenceRun>,
    /// The file prompt's text, while it is open.
    pub prompt: Option<String>,
    /// The path last given to the prompt: it opens with it, to be corrected.
    pub last_path: String,
    /// Messages said so far (the log keeps the latest).
    pub said: u64,
    /// The session's recording, as the screen shows it.
    pub recording: Option<crate::record::RecordingView>,
    /// Where every message is recorded the moment it is said.
    pub recorder: Option<Arc<Recorder>>,
    /// The scene for viewers, as the screen shows it (`None`: none is built).
    pub viewer: Option<crate::viewer::live::ViewerView>,
    /// A line that heads the screen (a replay says so).
    pub banner: Option<String>,
    /// An irreversible action waiting for its second press.
    pub confirm: Option<Confirm>,
    /// The terminal is below `MIN_SIZE`: the screen shows nothing a key
    /// would change, so only stop and quit act.
    pub too_small: bool,
    /// The answer to the latest key that the log need not keep (a step size,
    /// a jog under way), with its stream time.
    pub answer: Option<(f64, Said)>,
    /// The message log, full screen, while open: how many lines up from the newest.
    pub log_view: Option<usize>,
    /// What a replay shows of itself: its recorded plan and run, its keys.
    pub replay: Option<super::replay::ReplayView>,
    settings: Settings,
    /// Each arm's cable motors, and the positions' indices of them.
    cable_motors: Vec<[Motor; CABLES]>,
    straight: Vec<CableLengths>,
    /// The job being worked out, and what waits for it.
    in_flight: Option<(u64, Intent)>,
    jobs: u64,
    intents: VecDeque<Intent>,
    /// Commands sent and not yet acknowledged, each sent again until it is.
    commands: Commands,
    /// When the pack acknowledged the reset of its E-STOP latch (stream time).
    reset_at: f64,
    /// The pack restarted and its motors then read this far from where they
    /// were (mm, and the motor): arming waits for a set zero.
    pub restarted: Option<(f64, u8)>,
    /// When the console last quick-stopped a pack armed without it.
    unwanted_stop_at: f64,
    /// Commands due to be sent again (the stream sends them after the setpoint).
    outgoing: Vec<Message>,
    gripper_move: Option<GripperMove>,
    last_fit: f64,
    /// How fast a run's clock may change its rate, plan seconds per second
    /// per second: half of what the most demanding cable allows at its top speed.
    clock_accel: f64,
    /// Stream time of the latest telemetry, and whether motion holds because
    /// it is too old (`freshness`).
    heard_at: f64,
    stale_hold: bool,
    /// The last check of every motion-enabled setpoint.
    guard: WireGuard,
    /// The measured cable lengths each arm's `measured` shape was fitted to.
    fitted_from: Vec<Option<CableLengths>>,
    /// What the wire guard stopped, latched with the stop until it is reset.
    pub wire_fault: Option<Violation>,
}

/// What a jog key does: along (or about, `turn`) axis 0, 1 or 2 (x, y, z), in
/// the direction of `sign`. The one table the target and the words read.
fn jog_axis(action: Action) -> Option<(usize, f64, bool)> {
    Some(match action {
        Action::JogXPlus => (0, 1.0, false),
        Action::JogXMinus => (0, -1.0, false),
        Action::JogYPlus => (1, 1.0, false),
        Action::JogYMinus => (1, -1.0, false),
        Action::JogZPlus => (2, 1.0, false),
        Action::JogZMinus => (2, -1.0, false),
        Action::RotXPlus => (0, 1.0, true),
        Action::RotXMinus => (0, -1.0, true),
        Action::RotYPlus => (1, 1.0, true),
        Action::RotYMinus => (1, -1.0, true),
        Action::RotZPlus => (2, 1.0, true),
        Action::RotZMinus => (2, -1.0, true),
        _ => return None,
    })
}

/// A jog in words: "x +1 mm", "turn about y -2 deg".
fn jog_words(action: Action, step: usize) -> String {
    let (mm, degrees) = STEPS[step.min(STEPS.len() - 1)];
    let Some((axis, sign, turn)) = jog_axis(action) else { return action.help().to_string() };
    let (axis, sign) = (["x", "y", "z"][axis], if sign > 0.0 { '+' } else { '-' });
    if turn { format!("turn about {axis} {sign}{degrees} deg") } else { format!("{axis} {sign}{mm} mm") }
}

/// The console's name for a command, in messages.
fn command_name(command: Command) -> &'static str {
    match command {
        Command::Enable => "arm",
        Command::Disable => "disarm",
        Command::QuickStop => "stop",
        Command::ClearFault => "clear fault",
        Command::SetZero => "set zero",
        Command::SetWatchdog => "set watchdog",
        Command::ResetStop => "reset stop",
    }
}

fn state_name(state: PackState) -> &'static str {
    match state {
        PackState::Idle => "IDLE",
        PackState::Armed => "ARMED",
        PackState::Stopping => "STOPPING",
        PackState::Fault => "FAULT",
    }
}

impl Console {
    pub fn new(profile: Profile) -> Self {
        let profile = Arc::new(profile);
        let arms = profile
            .arms
            .iter()
            .map(|arm| ArmState {
                shape: arm.home,
                target: Target::from_pose(&tool_pose(arm, &arm.home)),
                mode: if arm.tool == Tool::Grinder { Mode::Axis } else { Mode::Pose },
                phi: std::array::from_fn(|i| arm.home.phi(i)),
                measured: None,
                moving: None,
                next: None,
                tip_speed: Default::default(),
            })
            .collect();
        let settings = Settings::new(&profile);
        let cable_motors: Vec<[Motor; CABLES]> = profile
            .arms
            .iter()
            .map(|arm| arm_motors(&profile, arm).map(|m| std::array::from_fn(|c| *m[c])))
            .collect::<Option<Vec<_>>>()
            .unwrap_or_default();
        let straight = profile.arms.iter().map(straight_lengths).collect();
        let spindle_rpm = profile.spindle.as_ref().map_or(0.0, |s| SPINDLE_RPM.min(s.max_rpm));
        // A cable at v in the plan changes speed by v x (change of rate): within
        // half its acceleration at its speed limit (the plan's own
        // acceleration has the other half).
        let clock_accel = 0.5
            * MARGIN
            * profile.motors.iter().map(|m| m.accel_limit / m.speed_limit).fold(f64::INFINITY, f64::min).min(1e3);
        let guard = WireGuard::new(&profile);
        let mut console = Console {
            profile,
            arms,
            selected: 0,
            frame: JogFrame::Robot,
            step: 1,
            arming: Arming::Disarmed,
            link_lost: false,
            pack: None,
            current_rms: Default::default(),
            gripper_closed: false,
            spindle_on: false,
            spindle_rpm,
            help: false,
            panel: Panel::Overview,
            solve: None,
            link: LinkView::default(),
            log_path: None,
            log: Default::default(),
            now: 0.0,
            commanded: [0; MOTORS],
            position: [0.0; MOTORS],
            keys: BTreeMap::new(),
            sequence: None,
            prompt: None,
            last_path: String::new(),
            said: 0,
            recording: None,
            recorder: None,
            viewer: None,
            banner: None,
            confirm: None,
            too_small: false,
            answer: None,
            log_view: None,
            replay: None,
            settings,
            cable_motors,
            straight,
            in_flight: None,
            jobs: 0,
            intents: VecDeque::new(),
            commands: Commands::default(),
            reset_at: f64::NEG_INFINITY,
            restarted: None,
            unwanted_stop_at: f64::NEG_INFINITY,
            outgoing: Vec::new(),
            gripper_move: None,
            last_fit: f64::NEG_INFINITY,
            clock_accel,
            heard_at: f64::NEG_INFINITY,
            stale_hold: false,
            guard,
            fitted_from: Vec::new(),
            wire_fault: None,
        };
        console.fitted_from = vec![None; console.arms.len()];
        if let Ok(keymap) = Keymap::builtin() {
            console.use_keymap(&keymap);
        }
        // Until telemetry says where the motors are: where the home shapes put them.
        for i in 0..console.arms.len() {
            let counts = console.arm_counts(i, &console.arms[i].shape);
            console.set_arm_position(i, &counts);
        }
        console.round();
        console
    }

    /// Name the keys of the keymap in use in messages.
    pub fn use_keymap(&mut self, keymap: &Keymap) {
        self.keys =
            Action::ALL.iter().filter_map(|&a| keymap.keys_for(a).first().map(|k| (a, k.to_string()))).collect();
    }

    /// The key for `action`, for messages that tell the operator what to press.
    pub fn key(&self, action: Action) -> &str {
        self.keys.get(&action).map_or("unbound", String::as_str)
    }

    /// Add a line to the operator's message log, and to the recording now.
    /// An answer, a question, progress.
    pub fn say(&mut self, message: impl Into<String>) {
        self.tell(Severity::Info, message);
    }

    /// Something refused, or to be looked at; nothing stopped.
    pub fn warn(&mut self, message: impl Into<String>) {
        self.tell(Severity::Warning, message);
    }

    /// The robot stopped, halted or disarmed by something but the operator's
    /// own disarm, or a fault.
    pub fn alarm(&mut self, message: impl Into<String>) {
        self.tell(Severity::Fault, message);
    }

    /// Add a line to the operator's message log, and to the recording now.
    pub fn tell(&mut self, severity: Severity, message: impl Into<String>) {
        let said = Said::new(severity, message);
        if let Some(r) = &self.recorder {
            r.record(Record::Log(LogRecord {
                console_time_s: self.now,
                text: said.text.clone(),
                severity: Some(severity),
            }));
        }
        if self.log.len() == LOG {
            self.log.pop_front();
        }
        self.log.push_back((self.now, said));
        self.said += 1;
        self.answer = None;
    }

    /// Answer a key on the bottom line without keeping it in the log (the
    /// recording has the key itself).
    pub fn reply(&mut self, message: impl Into<String>) {
        self.answer = Some((self.now, Said::new(Severity::Info, message)));
        self.said += 1;
    }

    /// The same, for a key that was refused.
    pub fn refuse(&mut self, message: impl Into<String>) {
        self.answer = Some((self.now, Said::new(Severity::Warning, message)));
        self.said += 1;
    }

    /// The bottom line's message and its stream time: the newest of the
    /// latest answer and the latest message.
    pub fn last_word(&self) -> Option<(f64, &Said)> {
        match (&self.answer, self.log.back()) {
            (Some((t, m)), _) => Some((*t, m)),
            (None, Some((t, m))) => Some((*t, m)),
            (None, None) => None,
        }
    }

    /// The terminal's size: below `MIN_SIZE` the screen hides what keys do.
    pub fn resize(&mut self, width: u16, height: u16) {
        let small = width < MIN_SIZE.0 || height < MIN_SIZE.1;
        if small != self.too_small {
            self.too_small = small;
            if small {
                // Nothing half-asked survives a screen that cannot show it.
                self.confirm = None;
                self.prompt = None;
            }
        }
    }

    /// Whether anything is commanded to move: a move, a job, a gripper, a run.
    pub fn busy(&self) -> bool {
        self.in_flight.is_some()
            || self.gripper_move.is_some()
            || self.arms.iter().any(ArmState::in_motion)
            || self.sequence.as_ref().is_some_and(|r| r.state == RunState::Running)
    }

    /// Whether the robot may move now: armed, and the pack says so too.
    fn may_move(&self) -> bool {
        self.arming.is_armed() && !self.link_lost && self.pack.as_ref().is_some_and(|t| t.state == PackState::Armed)
    }

    /// Armed: the pack reports ARMED and the console has armed it.
    pub fn armed(&self) -> bool {
        self.arming.is_armed()
    }

    /// The operator's stop is latched: nothing arms until it is reset.
    pub fn estop(&self) -> bool {
        self.arming.is_stopped()
    }

    /// Why the robot may not move now, if it may not.
    pub fn blocked(&self) -> Option<String> {
        if self.estop() {
            return Some(format!(
                "E-STOP latched: reset it ({}) once it is safe, then arm ({})",
                self.key(Action::ResetStop),
                self.key(Action::Arm)
            ));
        }
        if self.link_lost {
            return Some("link lost: nothing moves until it is back and the pack is armed again".into());
        }
        let state = self.pack.as_ref().map(|t| t.state);
        match state {
            Some(PackState::Fault) => Some(format!(
                "pack in fault: clear the fault ({}), then arm ({})",
                self.key(Action::ClearFault),
                self.key(Action::Arm)
            )),
            _ if self.arming.is_arming() => Some("arming: waiting for the pack to report ARMED".into()),
            _ if !self.armed() => Some(format!("disarmed: arm the pack ({}) to move", self.key(Action::Arm))),
            Some(PackState::Armed) => None,
            Some(other) => Some(format!(
                "the pack reports {}, not ARMED: arm again ({})",
                state_name(other),
                self.key(Action::Arm)
            )),
            None => Some("no telemetry from the pack yet: check the link".into()),
        }
    }

    /// What the pack says, what the console wants, and why they differ, in one line.
    pub fn arming_line(&self) -> String {
        let wants = if self.armed() {
            "armed"
        } else if self.arming.is_arming() {
            "arming"
        } else {
            "disarmed"
        };
        if self.link_lost {
            return format!("pack silent (link lost), console {wants}");
        }
        let Some(t) = &self.pack else { return format!("no telemetry yet, console {wants}") };
        let pack = state_name(t.state);
        let why = match (t.state, wants) {
            (PackState::Armed, "armed") | (PackState::Idle, "disarmed") => String::new(),
            (_, "arming") => format!(": waiting for ARMED ({ARM_GRACE} s at most)"),
            (PackState::Fault, _) => {
                format!(": clear the fault ({}), then arm ({})", self.key(Action::ClearFault), self.key(Action::Arm))
            }
            (PackState::Stopping, _) => ": the pack is stopping; wait for IDLE".into(),
            (PackState::Armed, _) => format!(
                ": the pack holds; arm ({}) to move, or disarm ({})",
                self.key(Action::Arm),
                self.key(Action::Disarm)
            ),
            (PackState::Idle, _) => format!(": arm again ({})", self.key(Action::Arm)),
        };
        format!("pack {pack}, console {wants}{why}")
    }
}

impl Console {
    /// Send a command and wait for its acknowledgement (sent again until then).
    fn command(&mut self, command: Command, argument: u16) -> Message {
        self.commands.send(command, argument, self.now)
    }

    /// The sender framed `message` with `sequence`: an acknowledgement is
    /// matched to the command it answers by that number.
    pub fn sent(&mut self, message: &Message, sequence: u64) {
        self.commands.framed(message, sequence);
    }

    /// Move the arming by `event` and do what its transition says: commands
    /// into `outgoing` (a stop's queue emptied first), goals settled, a run
    /// halted. The words are the caller's.
    fn transit(&mut self, event: Event) -> super::arming::Does {
        let (next, does) = self.arming.next(event);
        self.arming = next;
        if does.clear_commands {
            self.commands.clear();
            self.outgoing.clear();
        }
        if does.cancel_enable {
            self.commands.cancel(Command::Enable);
        }
        if let Some(ended) = does.ended {
            let why = match ended {
                Ended::Stopped => "the operator pressed stop".to_string(),
                Ended::Disarmed => "disarmed".into(),
                Ended::Refused => "the pack refused to arm".into(),
                Ended::ArmTimedOut => "the pack did not arm".into(),
                Ended::PackLeft(state) => format!("the pack reports {} on its own", state_name(state)),
                Ended::Link => "the link is lost".into(),
                Ended::Guard => "the wire guard stopped a setpoint".into(),
                Ended::PackLatched => "the pack's E-STOP is latched".into(),
            };
            self.halt(&why);
            // Off, and it stays off until asked again: re-arming starts nothing.
            self.spindle_on = false;
        }
        if does.settle {
            self.settle();
        }
        if does.send_enable {
            let m = self.command(Command::Enable, 0);
            self.outgoing.push(m);
        }
        if does.send_disable {
            let m = self.command(Command::Disable, 0);
            self.outgoing.push(m);
        }
        if does.send_quick_stop {
            let m = self.command(Command::QuickStop, 0);
            self.outgoing.push(m);
        }
        if does.send_reset {
            let m = self.command(Command::ResetStop, 0);
            self.outgoing.push(m);
        }
        does
    }

    /// What a transition sends, as effects of an action (sent at once).
    fn sends(&mut self) -> Vec<Effect> {
        self.outgoing.drain(..).map(Effect::Send).collect()
    }

    /// The one function that changes the state from an operator action.
    pub fn act(&mut self, action: Action) -> Vec<Effect> {
        // A second press confirms what was asked; any other key lets it go.
        let confirmed = match self.confirm.take() {
            Some(c) if c.action == action && self.now <= c.until => true,
            Some(c) if action != Action::Stop && self.now <= c.until => {
                // The key that lets the question go does nothing else: it may
                // have been pressed only to say no.
                self.reply(format!("cancelled, not done: {}", c.what));
                return Vec::new();
            }
            _ => false,
        };
        let always = matches!(action, Action::Stop | Action::Quit);
        if self.too_small && !always {
            self.refuse(format!(
                "refused: the terminal is too small to show what \"{}\" would do; make it at least {}x{} (only \
                 stop and quit work until then)",
                action.help(),
                MIN_SIZE.0,
                MIN_SIZE.1
            ));
            return Vec::new();
        }
        if self.help && !always && action != Action::Help {
            // The help covers the screen: a key closes it and does nothing else.
            self.help = false;
            self.refuse(format!("help closed; \"{}\" was not done: press its key again", action.help()));
            return Vec::new();
        }
        if self.log_view.is_some() && !always {
            self.browse_log(action);
            return Vec::new();
        }
        match action {
            Action::Stop => {
                self.prompt = None;
                self.help = false;
                self.transit(Event::Stop);
                self.alarm(format!(
                    "E-STOP: every motor quick-stopped, the console disarmed; it stays latched until you reset it \
                     ({}), and nothing moves until you arm again",
                    self.key(Action::ResetStop)
                ));
                return self.sends();
            }
            Action::ResetStop => {
                if self.transit(Event::Reset).refused.is_some() {
                    self.reply("no E-STOP is latched: nothing to reset");
                } else {
                    self.wire_fault = None;
                    self.say(format!(
                        "E-STOP reset: the console stays disarmed and nothing moves; arm ({}) to go on",
                        self.key(Action::Arm)
                    ));
                    return self.sends();
                }
            }
            Action::Quit => {
                let run = self.started_run();
                if (self.arming.wants_armed() || run.is_some()) && !confirmed {
                    let run = run.map_or(String::new(), |r| format!(", the run of {r} ends and cannot be resumed"));
                    self.ask(Action::Quit, format!("quit: the robot is quick-stopped and disarmed{run}"));
                    return Vec::new();
                }
                return self.quit();
            }
            Action::Help => self.help = !self.help,
            Action::Messages => {
                self.log_view = Some(0);
            }
            Action::NextPanel => {
                self.panel = self.panel.next();
                self.reply(format!("panel: {} (on a big terminal every panel shows at once)", self.panel.name()));
            }
            Action::LoadPath => {
                if self.sequence.as_ref().is_some_and(|r| r.state == RunState::Running && r.pausing) {
                    self.warn("refused: the run is still slowing to its pause; load once it has paused");
                } else if self.sequence.as_ref().is_some_and(|r| r.state == RunState::Running) {
                    self.warn("refused: a sequence is running; pause or abort it first");
                } else if let Some(run) = self.started_run().filter(|_| !confirmed) {
                    self.ask(Action::LoadPath, format!("load another sequence: the paused run of {run} is dropped"));
                } else {
                    self.prompt = Some(self.last_path.clone());
                }
            }
            Action::SpeedOverride => match &mut self.sequence {
                Some(run) => {
                    run.speed = (run.speed + 1) % OVERRIDES.len();
                    let percent = run.override_percent();
                    self.say(format!("speed override {percent}%"));
                }
                None => self.reply("no sequence loaded: the speed override applies to a run"),
            },
            Action::Abort => {
                let Some(run) = self.started_run() else {
                    self.reply("no run to abort");
                    return Vec::new();
                };
                if !confirmed {
                    self.ask(
                        Action::Abort,
                        format!(
                            "abort the run of {run}: it cannot be resumed, only loaded again; the arms hold where they \
                             are and the spindle stops"
                        ),
                    );
                    return Vec::new();
                }
                // A running clock slows to rest first, like a pause.
                if self.sequence.as_mut().is_some_and(|r| !r.abort()) {
                    self.say("sequence aborting: slowing to rest within the cables' limits; the run ends there");
                } else {
                    self.aborted();
                }
            }
            Action::SelectLeft | Action::SelectRight => {
                let name = if action == Action::SelectLeft { "left" } else { "right" };
                match self.profile.arms.iter().position(|a| a.name == name) {
                    Some(i) => {
                        self.selected = i;
                        let arm = &self.profile.arms[i];
                        let mode = self.arms[i].mode;
                        self.reply(format!("jogging the {name} arm ({}, {} mode)", arm.tool.name(), mode.name()));
                    }
                    None => self.refuse(format!("this robot has no {name} arm")),
                }
            }
            Action::ToggleFrame => {
                self.frame = if self.frame == JogFrame::Robot { JogFrame::Tool } else { JogFrame::Robot };
                self.reply(match self.frame {
                    JogFrame::Robot => "jogs along the robot's x, y and z",
                    JogFrame::Tool => "jogs along the tool's own x, y and z (its z is the tool axis)",
                });
            }
            Action::CycleMode => {
                let arm = &mut self.arms[self.selected];
                arm.mode = match arm.mode {
                    Mode::Pose => Mode::Axis,
                    Mode::Axis => Mode::Position,
                    Mode::Position => Mode::Planar,
                    Mode::Planar => Mode::Pose,
                };
                let mode = arm.mode;
                // The new mode starts from where the arm is: an orientation the
                // old mode left free (axis mode's roll) is not a hidden goal.
                arm.target = Target::from_pose(&tool_pose(&self.profile.arms[self.selected], &arm.shape));
                let what = match mode {
                    Mode::Pose => "position and full orientation held",
                    Mode::Axis => "position and tool axis held, roll about the axis free",
                    Mode::Position => "position only, orientation free",
                    Mode::Planar => "every section bends in the xz plane",
                };
                let name = &self.profile.arms[self.selected].name;
                self.reply(format!("{name} arm in {} mode: {what}", mode.name()));
            }
            Action::StepSmaller | Action::StepLarger => {
                let before = self.step;
                self.step = match action {
                    Action::StepSmaller => self.step.saturating_sub(1),
                    _ => (self.step + 1).min(STEPS.len() - 1),
                };
                let (mm, degrees) = STEPS[self.step];
                let end = if self.step == before { "already the smallest" } else { "now" };
                let end = if self.step == before && action == Action::StepLarger { "already the largest" } else { end };
                self.reply(format!("jog step {end}: {mm} mm, {degrees} deg"));
            }
            Action::Arm => return self.arm(),
            Action::Disarm => {
                self.transit(Event::Disarm);
                self.say("disarmed");
                return self.sends();
            }
            Action::ClearFault => match self.pack.as_ref().map(|t| t.state) {
                Some(PackState::Fault) => {
                    self.reply("clear fault sent: waiting for the pack's answer");
                    return vec![Effect::Send(self.command(Command::ClearFault, 0))];
                }
                Some(state) => self.reply(format!("no fault to clear: the pack reports {}", state_name(state))),
                None => self.reply("no fault to clear: no telemetry from the pack yet"),
            },
            Action::SetZero => {
                if self.arming.wants_armed() {
                    self.warn(format!("refused: set zero needs the pack disarmed ({})", self.key(Action::Disarm)));
                } else if !confirmed {
                    let what = self.zero_consequence();
                    self.ask(Action::SetZero, what);
                } else {
                    self.say("set zero sent: waiting for the pack's answer");
                    return vec![Effect::Send(self.command(Command::SetZero, 0))];
                }
            }
            _ => return self.act_on_robot(action),
        }
        Vec::new()
    }

    /// The run has ended by an abort: the arms hold where they are.
    fn aborted(&mut self) {
        // The arms stay where they are and are jogged from there.
        for (arm, state) in self.profile.arms.iter().zip(&mut self.arms) {
            state.target = Target::from_pose(&tool_pose(arm, &state.shape));
        }
        let spindle = if self.spindle_on { "; the spindle is off" } else { "" };
        self.spindle_on = false;
        self.say(format!("sequence aborted: the arms hold where they are, under manual jog{spindle}"));
    }

    /// Quit now: the robot is stopped first.
    pub fn quit(&mut self) -> Vec<Effect> {
        self.halt("the console quit");
        self.transit(Event::Stop);
        let mut effects = self.sends();
        effects.push(Effect::Quit);
        effects
    }

    /// The file of a run started and not ended (running, paused or halted).
    fn started_run(&self) -> Option<String> {
        self.sequence
            .as_ref()
            .filter(|r| matches!(r.state, RunState::Running | RunState::Paused { .. }))
            .map(|r| r.path.clone())
    }

    /// Ask for a second press of `action` before it is done.
    pub fn ask(&mut self, action: Action, what: String) {
        let key = self.key(action).to_string();
        self.say(format!("{what}; press {key} again within {CONFIRM_WITHIN:.0} s to do it, any other key cancels"));
        // (The bottom line shows it key first, as a question.)
        self.confirm = Some(Confirm { action, until: self.now + CONFIRM_WITHIN, what });
    }

    /// The question's time is up: it leaves the screen, and the bottom line
    /// says what was not done.
    pub fn let_go(&mut self) {
        if let Some(c) = self.confirm.take() {
            let key = self.key(c.action).to_string();
            self.reply(format!("not done: {key} was not pressed again within {CONFIRM_WITHIN:.0} s: {}", c.what));
        }
    }

    /// What set zero would do, in numbers: where the console would then
    /// believe each arm's tip to be.
    fn zero_consequence(&self) -> String {
        let jumps: Vec<String> = self
            .profile
            .arms
            .iter()
            .zip(&self.arms)
            .filter_map(|(arm, state)| {
                let (measured, _) = state.measured?;
                let at = tool_pose(arm, &measured).translation.vector;
                let straight = tool_pose(arm, &ArmShape::straight()).translation.vector;
                Some(format!("{} tip {:.1} mm", arm.name, (at - straight).norm()))
            })
            .collect();
        let jumps = if jumps.is_empty() { String::new() } else { format!(" (it would jump: {})", jumps.join(", ")) };
        format!(
            "set zero: every motor's present position becomes its zero, and the console then takes every arm to \
             be straight where it is{jumps}; do it only with the arms straight"
        )
    }

    /// A key while the full-screen message log is open: it scrolls, or closes.
    fn browse_log(&mut self, action: Action) {
        let Some(offset) = self.log_view else { return };
        // Scrolled by screen lines: a long message takes a few at 80 columns.
        let last: usize = self.log.iter().map(|(_, m)| m.len() / 60 + 1).sum();
        self.log_view = match action {
            Action::Messages | Action::Help => None,
            Action::JogYPlus | Action::RotXPlus => Some((offset + 1).min(last)),
            Action::JogYMinus | Action::RotXMinus => Some(offset.saturating_sub(1)),
            Action::JogZPlus | Action::RotZPlus => Some((offset + 10).min(last)),
            Action::JogZMinus | Action::RotZMinus => Some(offset.saturating_sub(10)),
            _ => {
                self.refuse(format!(
                    "the message log is open, and \"{}\" was not done: {} closes it",
                    action.help(),
                    self.key(Action::Messages)
                ));
                Some(offset)
            }
        };
    }

    /// Actions that move the robot or its tools: only while it may move.
    fn act_on_robot(&mut self, action: Action) -> Vec<Effect> {
        if let Some(reason) = self.blocked() {
            self.warn(format!("refused: {reason}"));
            return Vec::new();
        }
        let running = self.sequence.as_ref().is_some_and(|r| r.state == RunState::Running);
        let sequence_key = matches!(action, Action::RunPause | Action::StepForward | Action::StepBack);
        if running && !sequence_key {
            self.warn(format!(
                "refused: a sequence is running; pause ({}) or abort ({}) first",
                self.key(Action::RunPause),
                self.key(Action::Abort)
            ));
            return Vec::new();
        }
        match action {
            Action::RunPause | Action::StepForward | Action::StepBack => return self.run_key(action),
            Action::GripperOpen => self.grip(false),
            Action::GripperClose => self.grip(true),
            Action::SpindleToggle => {
                if self.profile.spindle.is_none() {
                    self.warn("refused: this robot's profile has no spindle");
                } else {
                    self.spindle_on = !self.spindle_on;
                    let rpm = self.spindle_rpm;
                    self.say(if self.spindle_on {
                        format!("spindle on at {rpm:.0} rpm")
                    } else {
                        "spindle off".into()
                    });
                }
            }
            Action::SpindleFaster | Action::SpindleSlower => {
                let change = if action == Action::SpindleFaster { 500.0 } else { -500.0 };
                self.spindle_rpm = (self.spindle_rpm + change).clamp(0.0, self.spindle_max());
                let rpm = self.spindle_rpm;
                let state = if self.spindle_on {
                    "on".to_string()
                } else {
                    format!("off; {} starts it", self.key(Action::SpindleToggle))
                };
                self.reply(format!("spindle speed {rpm:.0} rpm (of {:.0}); it is {state}", self.spindle_max()));
            }
            Action::Home => return self.intend(Intent::Home { arm: self.selected }),
            jog => {
                let intent = Intent::Jog { arm: self.selected, action: jog, step: self.step, frame: self.frame };
                return self.intend(intent);
            }
        }
        Vec::new()
    }

    /// Arm the pack where the motors are, if they are where they may be.
    fn arm(&mut self) -> Vec<Effect> {
        // What the arming's own table refuses, in its words first.
        match self.arming.next(Event::Arm { now: self.now }).1.refused {
            Some(Refusal::StopLatched) => {
                self.warn(format!(
                    "cannot arm: the E-STOP is latched; reset it ({}) once it is safe, then arm",
                    self.key(Action::ResetStop)
                ));
                return Vec::new();
            }
            // Arming again must not re-seat the stream on the measured
            // positions, which lag a moving arm: that would be a jump.
            Some(Refusal::AlreadyArmed) => {
                self.warn("already armed");
                return Vec::new();
            }
            Some(Refusal::NothingToReset) | None => {}
        }
        if self.link_lost {
            self.warn("cannot arm: the link is lost");
            return Vec::new();
        }
        let Some(t) = self.pack else {
            self.warn("cannot arm: no telemetry from the pack yet; check the link panel");
            return Vec::new();
        };
        if self.link.limits_differ {
            self.warn(
                "cannot arm: the pack enforces other limits than this console's profile (its welcome's digest \
                 differs); give both the same profile file",
            );
            return Vec::new();
        }
        match t.state {
            PackState::Fault => {
                let key = self.key(Action::ClearFault).to_string();
                self.warn(format!("cannot arm: the pack is in fault; clear it ({key}) once the cause is gone"));
                return Vec::new();
            }
            PackState::Stopping => {
                self.warn("cannot arm: the pack is still stopping; wait until it reports IDLE");
                return Vec::new();
            }
            PackState::Idle | PackState::Armed => {}
        }
        if let Some(why) = self.outside_travel(&t) {
            self.warn(format!("cannot arm: {why}"));
            return Vec::new();
        }
        if let Some((mm, id)) = self.restarted {
            self.warn(format!(
                "cannot arm: the pack restarted and its motors read up to {mm:.1} mm from where they were (motor \
                 {id}); straighten the arms, set zero ({} twice), then arm",
                self.key(Action::SetZero)
            ));
            return Vec::new();
        }
        // Arm where the motors are: nothing is commanded anywhere else until
        // the operator asks.
        self.refresh_measured();
        self.transit(Event::Arm { now: self.now });
        self.say("arming: waiting for the pack to report ARMED");
        self.sends()
    }

    /// A motor the pack reports outside its travel, which arming would command
    /// back at once.
    fn outside_travel(&self, t: &Telemetry) -> Option<String> {
        for m in &self.profile.motors {
            let Some(report) = t.motors.get(usize::from(m.id).wrapping_sub(1)) else { continue };
            let (low, high) = m.travel_counts();
            let at = i64::from(report.position);
            if at < low || at > high {
                return Some(format!(
                    "motor {} reports {} counts ({:+.1} mm), outside its travel of {:+.0} to {:+.0} mm; move its \
                     cable back within travel by hand, or set zero if the counts are wrong",
                    m.id,
                    report.position,
                    m.change_mm(at),
                    m.travel[0],
                    m.travel[1]
                ));
            }
        }
        None
    }

    /// Goals where the arms are measured, nothing moving, nothing waiting.
    fn settle(&mut self) {
        self.in_flight = None;
        self.intents.clear();
        self.gripper_move = None;
        for i in 0..self.arms.len() {
            let state = &mut self.arms[i];
            state.moving = None;
            state.next = None;
            self.adopt_measured(i);
        }
        if let Some(t) = &self.pack {
            for (p, m) in self.position.iter_mut().zip(&t.motors) {
                *p = f64::from(m.position);
            }
        }
    }

    fn spindle_max(&self) -> f64 {
        self.profile.spindle.as_ref().map_or(0.0, |s| s.max_rpm)
    }

    /// Open or close the gripper: its cable ramps within its limits, from
    /// the velocity it has (a reversal slows down before it turns).
    fn grip(&mut self, close: bool) {
        self.gripper_closed = close;
        let Some(g) = &self.profile.gripper else {
            self.warn("refused: this robot's profile has no gripper");
            return;
        };
        let Some(m) = self.profile.motor(g.motor) else { return };
        let index = usize::from(g.motor) - 1;
        let to = m.counts_within(if close { g.closed } else { g.open }) as f64;
        let from = self.position[index];
        let v0 = self.gripper_move.map_or(0.0, |g| g.glide.at(self.now - g.start).1);
        let per_mm = m.counts_per_mm().abs();
        let glide = Glide::new(to - from, v0, MARGIN * m.speed_limit * per_mm, MARGIN * m.accel_limit * per_mm);
        self.gripper_move = Some(GripperMove { glide, start: self.now, from, to });
        let (what, done) = if close { ("closing", "closed") } else { ("opening", "open") };
        self.say(format!("gripper {what}: {done} in {:.1} s", glide.duration()));
    }

    /// Do `intent` now, or after the job being worked out.
    fn intend(&mut self, intent: Intent) -> Vec<Effect> {
        if self.in_flight.is_some() {
            if self.intents.len() >= INTENTS {
                self.warn("refused: jogs are coming faster than they can be solved; wait for the arm");
            } else {
                self.intents.push_back(intent);
            }
            return Vec::new();
        }
        let job = match intent {
            Intent::Home { arm } => {
                let a = &self.profile.arms[arm];
                let goal = Goal::Shape { shape: a.home, target: Target::from_pose(&tool_pose(a, &a.home)) };
                self.say(format!("{} arm returning home at half speed", a.name));
                // The last jog's solve says nothing of a move home.
                self.solve = None;
                self.job(arm, goal, HOME_SPEED)
            }
            Intent::Jog { arm, action, step, frame } => match self.jog_target(arm, action, step, frame) {
                Some(target) => {
                    let state = &self.arms[arm];
                    if let Some(why) = self.free_turn(state.mode, &state.target, &target) {
                        self.warn(why);
                        return Vec::new();
                    }
                    let obstacle = self.other(arm).map(|i| self.arms[i].shape);
                    let goal = Goal::Solve { start: state.shape, target, mode: state.mode, obstacle };
                    self.job(arm, goal, 1.0)
                }
                None => return Vec::new(),
            },
            Intent::Transit { arm, shape } => {
                let target = Target::from_pose(&tool_pose(&self.profile.arms[arm], &shape));
                self.job(arm, Goal::Shape { shape, target }, 1.0)
            }
        };
        self.in_flight = Some((job.id, intent));
        vec![Effect::Solve(Box::new(job))]
    }

    fn other(&self, arm: usize) -> Option<usize> {
        (0..self.arms.len()).find(|&i| i != arm)
    }

    /// A job moving arm `a` to `goal`: from the end of the move under way (the
    /// one waiting after it is replaced), or from where the arm rests.
    fn job(&mut self, a: usize, goal: Goal, speed_scale: f64) -> Job {
        self.jobs += 1;
        let state = &self.arms[a];
        let (from, from_counts) = match &state.moving {
            Some(m) => (m.to, self.arm_counts(a, &m.to)),
            None => (state.shape, self.arm_position(a)),
        };
        let other = self.other(a).and_then(|i| {
            let shapes = self.arms[i].path(&self.profile.arms[i], self.cable_motors.get(i)?);
            Some((i, shapes))
        });
        Job {
            id: self.jobs,
            arm: a,
            profile: self.profile.clone(),
            settings: self.settings,
            goal,
            from,
            from_counts,
            other,
            speed_scale,
        }
    }

    /// A job's outcome: its move is taken if the job is still the one waited
    /// for; then the next waiting intent goes.
    pub fn solved(&mut self, outcome: Outcome) -> Vec<Effect> {
        let Some((id, intent)) = self.in_flight else { return Vec::new() };
        if id != outcome.id {
            // Stopped, disarmed or faulted meanwhile: nothing of it moves.
            return Vec::new();
        }
        self.in_flight = None;
        if outcome.solved.is_some() {
            self.solve = outcome.solved;
        }
        let mut effects = Vec::new();
        match outcome.result {
            Err(why) => {
                let what = if outcome.solved.is_some() { "step" } else { "move" };
                self.warn(format!("{what} refused: {why}"));
                if matches!(intent, Intent::Transit { .. }) {
                    // The run cannot start from here: its clock must not go on.
                    self.intents.retain(|i| !matches!(i, Intent::Transit { .. }));
                    self.halt("the move onto the plan was refused");
                }
            }
            Ok((shape, target, mut mv)) => {
                if let Some(shortfall) = &outcome.shortfall {
                    self.warn(format!("step made as far as it goes, {shortfall}"));
                } else if let Intent::Jog { arm, action, step, .. } = intent {
                    let name = &self.profile.arms[arm].name;
                    self.reply(format!("{name} arm: {} under way", jog_words(action, step)));
                }
                let now = self.now;
                let state = &mut self.arms[outcome.arm];
                match &state.moving {
                    Some(m) if m.to == mv.from => {
                        mv.start = m.end().max(now);
                        state.next = Some(mv);
                        state.accept(shape, target);
                    }
                    None if state.next.is_none() => {
                        mv.start = now;
                        state.moving = Some(mv);
                        state.accept(shape, target);
                    }
                    // The move it was to follow has given way to the next one
                    // meanwhile: plan again from there.
                    _ => self.intents.push_front(Intent::Transit { arm: outcome.arm, shape }),
                }
            }
        }
        if let Some(intent) = self.intents.pop_front() {
            effects.extend(self.resume_intent(intent));
        }
        effects
    }

    /// A waiting intent, checked again as if it came now.
    fn resume_intent(&mut self, intent: Intent) -> Vec<Effect> {
        if let Some(why) = self.blocked() {
            self.intents.clear();
            self.warn(format!("refused: {why}"));
            return Vec::new();
        }
        self.intend(intent)
    }

    /// Why a turn from `from` to `to` is nothing to do in `mode`: the roll
    /// about the tool axis in axis mode, any turn in position mode.
    fn free_turn(&self, mode: Mode, from: &Target, to: &Target) -> Option<String> {
        if from.rotation == to.rotation {
            return None;
        }
        let key = self.key(Action::CycleMode);
        match mode {
            Mode::Axis if crate::math::angle_between(&from.axis(), &to.axis()) < 1e-12 => Some(format!(
                "nothing to do: the roll about the tool axis is free in axis mode; press {key} for pose mode to set it"
            )),
            Mode::Position => Some(format!(
                "nothing to do: the tool's rotation is free in position mode; press {key} for pose or axis mode"
            )),
            _ => None,
        }
    }

    /// The target one jog step away from the selected arm's.
    fn jog_target(&self, arm: usize, action: Action, step: usize, frame: JogFrame) -> Option<Target> {
        let (mm, degrees) = STEPS[step.min(STEPS.len() - 1)];
        let (axis, sign, turn) = jog_axis(action)?;
        let axis = [Vec3::x(), Vec3::y(), Vec3::z()][axis];
        let state = &self.arms[arm];
        let direction = match frame {
            JogFrame::Robot => axis,
            JogFrame::Tool => state.target.rotation * axis,
        };
        let mut target = state.target;
        if turn {
            target.rotation = Rotation::from_scaled_axis(direction * sign * rad(degrees)) * target.rotation;
        } else {
            target.position += direction * sign * mm;
        }
        Some(target)
    }

    /// A key of the file prompt.
    pub fn prompt_key(&mut self, key: PromptKey) -> Vec<Effect> {
        let Some(text) = &mut self.prompt else { return Vec::new() };
        match key {
            PromptKey::Char(c) => text.push(c),
            PromptKey::Backspace => {
                text.pop();
            }
            PromptKey::Cancel => self.prompt = None,
            PromptKey::Enter => {
                let path = text.trim().to_string();
                self.prompt = None;
                self.last_path.clone_from(&path);
                if !path.is_empty() {
                    return vec![Effect::Load(path.into())];
                }
            }
        }
        Vec::new()
    }

    /// The shapes a sequence loaded now would start from.
    pub fn start_shapes(&self) -> Vec<ArmShape> {
        self.arms.iter().map(|a| a.shape).collect()
    }

    /// A sequence read and planned (from `start`), or why it could not be.
    pub fn loaded(&mut self, path: String, result: Result<(Sequence, Plan), String>, start: Vec<ArmShape>) {
        self.loaded_from(path, result, start, false);
    }

    /// The same, knowing whether a failed preflight passes from home.
    pub fn loaded_from(
        &mut self,
        path: String,
        result: Result<(Sequence, Plan), String>,
        start: Vec<ArmShape>,
        from_home_passes: bool,
    ) {
        if self.sequence.as_ref().is_some_and(|r| r.state == RunState::Running) {
            // Planned while the run was paused, answered after it was resumed
            // (or asked while it was still slowing to its pause): replacing it
            // would stop its motion dead.
            self.warn(format!(
                "not loaded: {path} was planned while a sequence was paused, and it is running again; pause or \
                 abort it ({} or {}), then load the file again",
                self.key(Action::RunPause),
                self.key(Action::Abort)
            ));
            return;
        }
        if let Some(run) = &self.sequence
            && matches!(run.state, RunState::Paused { .. })
        {
            let dropped = run.path.clone();
            self.warn(format!("the paused run of {dropped} is dropped"));
        }
        match result {
            Err(why) => self.warn(format!("cannot load {path}: {why}")),
            Ok((sequence, plan)) => {
                match plan.failures.first() {
                    Some(f) => {
                        let fix = self.preflight_fix(from_home_passes);
                        self.warn(format!("preflight FAILED, the sequence will not run: {f}; {fix}"))
                    }
                    None => self.say(format!(
                        "loaded {path}: preflight passed, {} waypoints, {:.1} s; {} runs, {} steps",
                        plan.waypoints,
                        plan.total_time,
                        self.key(Action::RunPause),
                        self.key(Action::StepForward)
                    )),
                }
                let mut run = SequenceRun::new(path, sequence, plan, start);
                run.from_home_passes = from_home_passes;
                self.sequence = Some(run);
            }
        }
    }
}

impl Console {
    /// Run, pause, resume, or step the loaded sequence.
    fn run_key(&mut self, action: Action) -> Vec<Effect> {
        self.refresh_measured();
        let key = self.key(Action::LoadPath).to_string();
        let Some(run) = &self.sequence else {
            self.warn(format!("no sequence loaded: press {key} to load one"));
            return Vec::new();
        };
        if let Some(f) = run.plan.failures.first() {
            let why = format!("refused: the preflight failed ({f}); {}", self.preflight_fix(run.from_home_passes));
            self.warn(why);
            return Vec::new();
        }
        let state = run.state.clone();
        if action == Action::RunPause && state == RunState::Running {
            let Some(run) = &mut self.sequence else { return Vec::new() };
            if run.aborting {
                self.warn("refused: the run is aborting; it ends once it has slowed to rest");
                return Vec::new();
            }
            // Slowed to rest within the cables' acceleration, not stopped in a tick.
            run.pausing = !run.pausing;
            let what = if run.pausing { "sequence pausing" } else { "sequence going on" };
            self.say(what);
            return Vec::new();
        }
        if state == RunState::Running {
            return self.step_while_running(action);
        }
        if self.in_flight.is_some() || self.arms.iter().any(ArmState::in_motion) {
            self.warn("refused: an arm is still moving; wait until it has arrived");
            return Vec::new();
        }
        // Where the plan has each arm now, and whether the measured arm is there.
        let places: Vec<(usize, ArmShape)> = match &state {
            RunState::Finished | RunState::Aborted => {
                let how = if state == RunState::Aborted { "was aborted" } else { "has finished" };
                self.warn(format!("the sequence {how}; load it again ({key}) to run it again"));
                return Vec::new();
            }
            RunState::Ready => run.start.iter().copied().enumerate().collect(),
            // Every arm, the one that waits too: it may have been jogged meanwhile.
            _ => {
                (0..self.arms.len()).filter_map(|i| run.shape_of(&self.profile, i, run.clock).map(|s| (i, s))).collect()
            }
        };
        for &(i, shape) in &places {
            if let Some(why) = self.off(i, &shape) {
                let fix = if state == RunState::Ready {
                    format!("load it again ({key}) to plan it from here")
                } else {
                    format!(
                        "jog it back onto the plan (within {RESUME_TOLERANCE} mm and {RESUME_ANGLE} deg), step back ({}) or abort ({})",
                        self.key(Action::StepBack),
                        self.key(Action::Abort)
                    )
                };
                self.warn(format!("refused: {why}; {fix}"));
                return Vec::new();
            }
        }
        let profile = &self.profile;
        let Some(run) = &mut self.sequence else { return Vec::new() };
        match action {
            Action::StepForward => {
                let Some(next) = run.waypoint_times().find(|&t| t > run.clock + 1e-9) else {
                    self.reply("no waypoint after this one: run (r) to the end, or step back");
                    return Vec::new();
                };
                let next = Some(next);
                run.direction = 1.0;
                run.stop_at = next;
            }
            Action::StepBack => {
                if run.clock <= 1e-9 {
                    self.reply("already at the start of the sequence: nothing to step back to");
                    return Vec::new();
                }
                let previous = run.waypoint_times().filter(|&t| t < run.clock - 1e-9).last().unwrap_or(0.0);
                run.direction = -1.0;
                run.stop_at = Some(previous);
            }
            _ => {
                run.direction = 1.0;
                run.stop_at = None;
            }
        }
        run.start();
        let stage = run.place(profile, run.clock).map_or(0, |p| p.stage + 1);
        let total = run.sequence.stages.len();
        self.say(match action {
            Action::StepForward => {
                format!("stepping to the next waypoint, from stage {stage} of {total}; it pauses there")
            }
            Action::StepBack => format!("stepping back a waypoint, from stage {stage} of {total}; it pauses there"),
            _ => format!("sequence running from stage {stage} of {total}"),
        });
        // The arms go the last millimetre onto the plan as checked moves; the
        // run's clock waits for them.
        let mut effects = Vec::new();
        for (arm, shape) in places {
            // Onto the plan's very counts: a goal within a fit's noise of the
            // plan may still have its motors a count or two away.
            let (at, there) = (self.arm_position(arm), self.arm_counts(arm, &shape));
            let off = (0..CABLES).any(|c| (at[c] - there[c]).abs() > 1e-6);
            if off || (self.arms[arm].shape.0 - shape.0).amax() > 1e-12 {
                effects.extend(self.intend(Intent::Transit { arm, shape }));
            }
        }
        effects
    }

    /// A step key while the run's clock runs: forwards, the run goes on at
    /// its rate and pauses at the next waypoint it can come to rest at;
    /// backwards it would have to stop first, so it is refused.
    fn step_while_running(&mut self, action: Action) -> Vec<Effect> {
        let pause = self.key(Action::RunPause).to_string();
        let clock_accel = self.clock_accel;
        let Some(run) = &mut self.sequence else { return Vec::new() };
        if run.pausing {
            self.warn("refused: the run is slowing to its pause; step once it has paused");
            return Vec::new();
        }
        if action == Action::StepBack || run.direction < 0.0 {
            self.warn(format!("refused: the run is moving; pause first ({pause}), then step"));
            return Vec::new();
        }
        let Some(stop) = run.next_stop(clock_accel) else {
            self.warn(format!("refused: no waypoint ahead to pause at; pause ({pause}) or let it run to the end"));
            return Vec::new();
        };
        run.stop_at = Some(stop);
        let stage = run.place(&self.profile, stop).map_or(0, |p| p.stage + 1);
        self.say(format!("the run goes on and pauses at the next waypoint (stage {stage}, {stop:.1} s into the plan)"));
        Vec::new()
    }

    /// The likely fix of a failed preflight, in words.
    pub fn preflight_fix(&self, from_home_passes: bool) -> String {
        let load = self.key(Action::LoadPath);
        if from_home_passes {
            format!(
                "it passes from the arms' home shapes: home each arm ({} with {} or {} selected), then load it again \
                 ({load})",
                self.key(Action::Home),
                self.key(Action::SelectLeft),
                self.key(Action::SelectRight)
            )
        } else {
            format!("change the file where it says, then load it again ({load})")
        }
    }

    /// Why measured arm `i` is not where `shape` has it, if it is not: its
    /// tool point, its tool's turn (the whole rotation, roll included) and
    /// every cable, each against its own tolerance.
    fn off(&self, i: usize, shape: &ArmShape) -> Option<String> {
        let arm = &self.profile.arms[i];
        let Some((measured, _)) = self.arms[i].measured else {
            return Some(format!("the {} arm's position is not measured yet (no telemetry)", arm.name));
        };
        let (at, plan) = (tool_pose(arm, &measured), tool_pose(arm, shape));
        let off = (at.translation.vector - plan.translation.vector).norm();
        if off > RESUME_TOLERANCE {
            return Some(format!(
                "the {} arm is {off:.1} mm from where the plan has it (at most {RESUME_TOLERANCE} mm)",
                arm.name
            ));
        }
        let turned = crate::math::deg(at.rotation.angle_to(&plan.rotation));
        if turned > RESUME_ANGLE {
            return Some(format!(
                "the {} arm's tool is turned {turned:.1} deg from the plan's (at most {RESUME_ANGLE} deg)",
                arm.name
            ));
        }
        let (a, b) = (crate::cables::cable_lengths(arm, &measured), crate::cables::cable_lengths(arm, shape));
        let (cable, most) =
            (0..CABLES).map(|c| (c, (a[c] - b[c]).abs())).fold((0, 0.0), |m, x| if x.1 > m.1 { x } else { m });
        (most > RESUME_CABLE).then(|| {
            format!(
                "the {} arm's cable {} is {most:.1} mm from the plan's length (at most {RESUME_CABLE} mm): the \
                 sections are bent otherwise",
                arm.name,
                cable + 1
            )
        })
    }

    /// Halt a running sequence, saying why.
    fn halt(&mut self, why: &str) {
        if let Some(run) = &mut self.sequence
            && run.state == RunState::Running
        {
            run.state =
                if run.aborting { RunState::Aborted } else { RunState::Paused { halted: Some(why.to_string()) } };
            run.stop_at = None;
            run.rate = 0.0;
            run.pausing = false;
            let stage = run.place(&self.profile, run.clock).map_or(0, |p| p.stage + 1);
            let aborting = run.aborting;
            self.alarm(if aborting {
                format!("sequence aborted at stage {stage} on its way to rest: {why}")
            } else {
                format!("sequence halted at stage {stage}: {why}; resuming checks the arm is where the plan expects")
            });
        }
    }

    /// Advance a running sequence by `dt` of the stream, moving the arm it
    /// drives and doing its actions. It waits while a move onto the plan is
    /// under way.
    fn follow_sequence(&mut self, dt: f64) {
        if self.in_flight.is_some() || self.arms.iter().any(ArmState::in_motion) {
            return;
        }
        let Some(run) = &mut self.sequence else { return };
        if run.state != RunState::Running {
            return;
        }
        let before = run.place(&self.profile, run.clock).map_or(0, |p| p.point);
        let pausing = run.pausing;
        let acts = run.advance(dt, self.clock_accel);
        let paused = pausing && matches!(run.state, RunState::Paused { .. });
        let aborted = run.state == RunState::Aborted;
        let place = run.place(&self.profile, run.clock);
        let finished = run.state == RunState::Finished;
        // A handle on the plan (no copy), so that the arms can be set while
        // its points are read; no list is built at every tick.
        let plan = run.plan.clone();
        if let Some(place) = place {
            // Points passed within this tick end where the plan ends them (an arm
            // whose stage ended mid-tick reaches its last point exactly).
            for p in plan.points.get(before..place.point).unwrap_or(&[]) {
                self.put(p.arm, p.shape);
            }
            match if finished { plan.points.last() } else { None } {
                Some(p) => self.put(p.arm, p.shape),
                None => self.put(place.arm, place.shape),
            }
        }
        for act in acts {
            match act {
                Act::GripperOpen => self.grip(false),
                Act::GripperClose => self.grip(true),
                Act::SpindleOn { rpm } => {
                    self.spindle_on = true;
                    self.spindle_rpm = rpm.min(self.spindle_max());
                }
                Act::SpindleOff => self.spindle_on = false,
                Act::Dwell { .. } => {}
            }
            self.say(format!("sequence: {}", act.describe()));
        }
        if finished {
            self.say("sequence finished");
        }
        if paused {
            self.say("sequence paused");
        }
        if aborted {
            self.aborted();
        }
    }

    /// Arm `arm` at `shape` now: its goal, and its motors' positions.
    fn put(&mut self, arm: usize, shape: ArmShape) {
        let target = Target::from_pose(&tool_pose(&self.profile.arms[arm], &shape));
        self.arms[arm].accept(shape, target);
        let counts = self.arm_counts(arm, &shape);
        self.set_arm_position(arm, &counts);
    }

    /// New telemetry from the pack. The console is armed only while the pack
    /// says so; while it is not, the goals follow the measured arm.
    pub fn telemetry(&mut self, t: Telemetry) {
        let was = self.pack.as_ref().map(|p| p.state);
        if let Some(before) = self.pack
            && t.time_us < before.time_us
            && self.banner.is_none()
        {
            self.pack_restarted(&before, &t);
        }
        self.link_lost = false;
        self.pack = Some(t);
        self.heard_at = self.now;
        self.current_rms.update(&t);
        if t.state == PackState::Fault && was != Some(PackState::Fault) {
            self.halt("the pack reports a fault");
            self.transit(Event::Pack { state: t.state });
            let key = self.key(Action::ClearFault);
            self.alarm(format!(
                "the pack reports a fault: {}; clear it ({key}) once the cause is gone",
                faulted_motors(&self.profile, &t)
            ));
        } else {
            if t.state == PackState::Armed && matches!(self.arming, Arming::Enabling { accepted: true, .. }) {
                // The goals at arming are fitted to this very telemetry's counts.
                self.refresh_measured();
            }
            let does = self.transit(Event::Pack { state: t.state });
            if does.armed {
                self.say("armed: nothing moves until you jog, home or run");
            } else if let Some(Ended::PackLeft(state)) = does.ended {
                let key = self.key(Action::Arm);
                self.alarm(format!(
                    "DISARMED: the pack reports {} on its own; the console has disarmed too; arm again ({key}) \
                     when ready",
                    state_name(state)
                ));
            }
        }
        // The pack's latch, set by this console before it restarted or in an
        // earlier session, is the console's too (telemetry sent before the
        // pack took the console's own reset is not).
        if t.flags & PACK_ESTOP != 0
            && !self.estop()
            && self.banner.is_none()
            && !self.commands.awaits(Command::ResetStop)
            && self.now - self.reset_at > RESET_SEEN
            && self.transit(Event::PackLatched).ended.is_some()
        {
            self.alarm(format!(
                "the pack's E-STOP is latched (from before this console started, or an earlier session): it stays \
                 latched here too; reset it ({}) once it is safe, then arm ({})",
                self.key(Action::ResetStop),
                self.key(Action::Arm)
            ));
        }
        // The pack armed while the console is not (an enable whose
        // acknowledgement came too late, a copy of an enable that met a
        // stop, a disarm of the console's own): the console brings it down.
        // Not in a replay, which sends nothing.
        if self.arming.unwanted(t.state)
            && self.banner.is_none()
            && self.now - self.unwanted_stop_at >= UNWANTED_STOP_EVERY
            // Telemetry sent before the pack took the console's own stop.
            && !self.commands.awaits(Command::QuickStop)
            && !self.commands.awaits(Command::Disable)
        {
            self.unwanted_stop_at = self.now;
            self.alarm("the pack reports ARMED but the console is not armed: quick-stopping the pack");
            let stop = self.command(Command::QuickStop, 0);
            self.outgoing.push(stop);
        }
        if self.arming == Arming::Disarmed || self.arming == Arming::Stopped {
            for (p, m) in self.position.iter_mut().zip(&t.motors) {
                *p = f64::from(m.position);
            }
        }
        let period = if self.busy() { FIT_PERIOD } else { FIT_PERIOD_STILL };
        if self.now - self.last_fit >= period {
            self.refresh_measured();
        }
    }

    /// The pack's clock began again: it restarted (a new session after it, or
    /// the same one resumed by a pack that forgot it). What its motors read
    /// now may not be where the arms are: said, and arming waits for a set
    /// zero where the readings moved.
    fn pack_restarted(&mut self, before: &Telemetry, now: &Telemetry) {
        let (mm, id) = self
            .profile
            .motors
            .iter()
            .filter_map(|m| {
                let i = usize::from(m.id).checked_sub(1)?;
                let moved = i64::from(now.motors.get(i)?.position) - i64::from(before.motors.get(i)?.position);
                Some((m.change_mm(moved).abs(), m.id))
            })
            .fold((0.0, 0), |a, b| if b.0 > a.0 { b } else { a });
        // Less than a millimetre of cable: the drives kept their turns.
        let zero = if mm >= 1.0 {
            self.restarted = Some((mm, id));
            format!("; arming waits until you straighten the arms and set zero ({} twice)", self.key(Action::SetZero))
        } else {
            String::new()
        };
        self.warn(format!(
            "the pack restarted (its clock began again): its motors read up to {mm:.1} mm from where they were \
             (motor {id}); check the arms{zero}"
        ));
    }

    /// Fit each arm's shape to its measured cables (warm-started from the last
    /// fit), for the measured tip pose; while the robot may not move, that is
    /// also its goal.
    pub fn refresh_measured(&mut self) {
        self.last_fit = self.now;
        let still = matches!(self.arming, Arming::Disarmed | Arming::Stopped);
        for i in 0..self.arms.len() {
            let Some(fit) = self.fit(i) else { continue };
            let arm = &self.profile.arms[i];
            self.arms[i].tip_speed.update(self.now, tool_pose(arm, &fit).translation.vector);
            if still {
                self.adopt_measured(i);
            }
        }
        if let Some(run) = &mut self.sequence
            && run.state == RunState::Running
        {
            for (i, state) in self.arms.iter().enumerate() {
                if let Some((shape, _)) = state.measured {
                    run.track(&self.profile, i, &shape);
                }
            }
        }
    }

    /// Fit arm `i`'s shape to its measured cables now (warm-started from the
    /// last fit).
    fn fit(&mut self, i: usize) -> Option<ArmShape> {
        let lengths = self.measured_lengths(i)?;
        let arm = &self.profile.arms[i];
        let state = &mut self.arms[i];
        let guess = state.measured.map_or(state.shape, |(shape, _)| shape);
        let fit = shape_from_lengths(arm, &lengths, &guess);
        state.measured = Some(fit);
        if let Some(f) = self.fitted_from.get_mut(i) {
            *f = Some(lengths);
        }
        Some(fit.0)
    }

    /// Arm `i`'s goal becomes its measured shape, unless every cable of the goal
    /// is within the encoders' noise of what is measured. The shape is fitted
    /// to the very telemetry whose counts the motors are then commanded to
    /// (a fit up to 100 ms old would leave the first move an offset to fade
    /// out from a shape the arm is not in).
    fn adopt_measured(&mut self, i: usize) {
        let current = self.measured_lengths(i);
        if current.is_some() && self.fitted_from.get(i).is_some_and(|f| *f != current) {
            self.fit(i);
        }
        let (Some((fit, _)), Some(t), Some(motors)) = (self.arms[i].measured, &self.pack, self.cable_motors.get(i))
        else {
            return;
        };
        let goal = self.arm_counts(i, &self.arms[i].shape);
        let near = (0..CABLES).all(|c| {
            let measured = t.motors.get(usize::from(motors[c].id) - 1).map_or(0, |m| m.position);
            (goal[c] - f64::from(measured)).abs() <= SETTLE_COUNTS
        });
        if !near {
            let target = Target::from_pose(&tool_pose(&self.profile.arms[i], &fit));
            self.arms[i].accept(fit, target);
        }
    }

    /// The fractional counts of arm `i`'s motors for `shape`.
    fn arm_counts(&self, i: usize, shape: &ArmShape) -> Counts {
        let (Some(motors), Some(straight)) = (self.cable_motors.get(i), self.straight.get(i)) else {
            return [0.0; CABLES];
        };
        let refs: [&Motor; CABLES] = std::array::from_fn(|c| &motors[c]);
        counts_of(&self.profile.arms[i], &refs, straight, shape)
    }

    /// Arm `i`'s motors' commanded positions, fractional counts.
    fn arm_position(&self, i: usize) -> Counts {
        let Some(motors) = self.cable_motors.get(i) else { return [0.0; CABLES] };
        std::array::from_fn(|c| self.position[usize::from(motors[c].id) - 1])
    }

    fn set_arm_position(&mut self, i: usize, counts: &Counts) {
        let Some(motors) = self.cable_motors.get(i) else { return };
        for c in 0..CABLES {
            self.position[usize::from(motors[c].id) - 1] = counts[c];
        }
    }

    /// Cable lengths, mm, of arm `i` from motor counts (commanded or measured).
    fn lengths_from_counts(&self, i: usize, counts: impl Fn(usize) -> i32) -> Option<CableLengths> {
        let motors = self.cable_motors.get(i)?;
        let straight = self.straight.get(i)?;
        Some(CableLengths::from_fn(|c, _| {
            let m = motors[c];
            straight[c] + m.change_mm(i64::from(counts(usize::from(m.id) - 1)))
        }))
    }

    /// The cable lengths being commanded to arm `i`, mm.
    pub fn commanded_lengths(&self, i: usize) -> Option<CableLengths> {
        self.lengths_from_counts(i, |m| self.commanded[m])
    }

    /// The cable lengths the pack measures on arm `i`, mm.
    pub fn measured_lengths(&self, i: usize) -> Option<CableLengths> {
        let t = self.pack.as_ref()?;
        self.lengths_from_counts(i, |m| t.motors[m].position)
    }

    /// The pack's answer to the command frame `sequence` (which carried
    /// `code`): the wait for that command ends; refusals are told to the
    /// operator. An answer to nothing waited for is dropped: a copy sent again
    /// whose first answer was taken (an arm accepted, then refused when its
    /// copy met the pack armed or faulted, was "armed" and "refused" at once),
    /// or an old command replaced or cancelled by a stop since.
    pub fn acknowledged(&mut self, sequence: u64, code: u8, reply: Reply) {
        let Some(answered) = self.commands.answer(sequence, code) else {
            tracing::debug!(sequence, code, ?reply, "an answer to no command waited for");
            return;
        };
        if answered == Command::ResetStop {
            self.reset_at = self.now;
        }
        if answered == Command::Enable {
            self.transit(Event::EnableAnswered { accepted: reply == Reply::Accepted });
        }
        let name = command_name(answered);
        let why = match reply {
            Reply::Accepted => {
                match answered {
                    Command::SetZero => {
                        self.restarted = None;
                        self.say(
                            "zero set: every motor's present position is now its zero; the arms are taken to be \
                         straight there",
                        )
                    }
                    Command::ClearFault => {
                        self.say(format!("fault cleared: arm ({}) when ready", self.key(Action::Arm)))
                    }
                    _ => {}
                }
                return;
            }
            Reply::UnknownCommand => "it does not know the command; check the pack's firmware version",
            Reply::NotInThisState => "not in its present state (disarm first, or clear the fault)",
            Reply::FaultCausePresent => "the fault's cause is still there; see the motor table",
            Reply::ArgumentOutOfRange => "the value is out of its range",
            Reply::NotZeroed => {
                "its motors have had no zero since it started (they lose their turns over a restart); \
                 straighten the arms, set zero (press shift-z twice), then arm"
            }
            Reply::StopLatched => "its E-STOP is latched; reset it (shift-r) once it is safe, then arm",
        };
        self.warn(format!("the pack refused {name}: {why}"));
    }

    pub fn lost(&mut self) {
        // (The transition below halts a run and settles.)
        self.commands.clear();
        if !self.link_lost {
            self.alarm(
                "link lost: the console has disarmed, sent a quick-stop and stopped feeding the pack's watchdog, \
                 so the pack stops within its watchdog time either way",
            );
            // Once, unacknowledged: no acknowledgement can come back.
            self.outgoing.push(Message::command(Command::QuickStop, 0));
        }
        self.link_lost = true;
        self.transit(Event::LinkFault);
    }

    /// Commands due to be sent again, for the stream to send after its setpoint.
    pub fn take_outgoing(&mut self) -> Vec<Message> {
        std::mem::take(&mut self.outgoing)
    }

    /// Time-outs of arming and of commands, and commands sent again.
    fn expire(&mut self) {
        if self.confirm.as_ref().is_some_and(|c| self.now > c.until) {
            self.let_go();
        }
        if self.transit(Event::Tick { now: self.now }).ended == Some(Ended::ArmTimedOut) {
            let state = self.pack.as_ref().map_or("nothing", |t| state_name(t.state));
            self.warn(format!(
                "not armed: the pack still reports {state} {ARM_GRACE} s after the enable; check its power and the \
                 link, then arm again ({})",
                self.key(Action::Arm)
            ));
        }
        if let Some(late) = self.commands.expired(self.now) {
            let armed = self.arming.wants_armed();
            self.transit(Event::LinkFault);
            self.alarm(format!(
                "the pack did not acknowledge {} in {COMMAND_TIMEOUT} s: frames are being lost; {}check the link",
                command_name(late),
                if armed { "the console has disarmed; " } else { "" }
            ));
        }
        self.commands.due(self.now, &mut self.outgoing);
    }

    /// Advance every arm's moves and the gripper's to the stream's time.
    fn follow_moves(&mut self) {
        let now = self.now;
        for i in 0..self.arms.len() {
            let Some(motors) = self.cable_motors.get(i) else { continue };
            let refs: [&Motor; CABLES] = std::array::from_fn(|c| &motors[c]);
            let arm = &self.profile.arms[i];
            let state = &mut self.arms[i];
            let mut counts = None;
            while let Some(m) = &state.moving {
                if now < m.end() {
                    if now >= m.start {
                        counts = Some(m.counts_at(arm, &refs, now));
                    }
                    break;
                }
                // Arrived: exactly on the move's end, then the next move.
                counts = Some(m.counts_at(arm, &refs, m.end()));
                state.moving = state.next.take();
            }
            if let Some(counts) = counts {
                self.set_arm_position(i, &counts);
            }
        }
        if let (Some(g), Some(gripper)) = (self.gripper_move, &self.profile.gripper) {
            let t = now - g.start;
            let index = usize::from(gripper.motor) - 1;
            self.position[index] = g.from + g.glide.at(t).0;
            if t >= g.glide.duration() {
                self.position[index] = g.to;
                self.gripper_move = None;
            }
        }
    }

    /// Round the positions for the wire.
    fn round(&mut self) {
        for (c, p) in self.commanded.iter_mut().zip(&self.position) {
            *c = p.round().clamp(f64::from(i32::MIN), f64::from(i32::MAX)) as i32;
        }
    }

    /// The next setpoint, `dt` seconds after the last: every move and the
    /// sequence advanced by `dt`. While the robot may not move, it holds.
    pub fn setpoint(&mut self, dt: f64) -> Setpoint {
        self.now += dt;
        self.expire();
        let moving = self.telemetry_fresh() && self.may_move();
        if moving {
            self.follow_sequence(dt);
            self.follow_moves();
        } else if self.sequence.as_ref().is_some_and(|r| r.state == RunState::Running) {
            let why = self.blocked().unwrap_or_default();
            self.halt(&why);
        }
        // The last guard: whatever the solver, the telemetry adopted at arming,
        // a run's plan or a defect asked for, no motion-enabled setpoint leaves
        // a motor's travel, speed or acceleration; it halts, never clamps.
        let before = self.commanded;
        if moving {
            if let Err(v) = self.guard.check(dt, &self.position) {
                self.guard_tripped(v);
                self.commanded = before;
                return self.hold_setpoint();
            }
        } else {
            self.guard.hold();
        }
        self.round();
        if !moving {
            return self.hold_setpoint();
        }
        let rpm = if self.spindle_on { self.spindle_rpm.min(self.spindle_max()) } else { 0.0 };
        Setpoint {
            time_us: (self.now * 1e6) as u64,
            positions: self.commanded,
            spindle_rpm: rpm.round() as u16,
            flags: MOTION_ENABLED,
        }
    }

    /// The wire guard stopped a setpoint: nothing of it is sent, the pack is
    /// quick-stopped, and the console disarms with its stop latched.
    fn guard_tripped(&mut self, v: Violation) {
        let words = v.words(&super::view::motor_label(&self.profile, v.motor));
        self.transit(Event::Guard);
        self.wire_fault = Some(v);
        self.guard.hold();
        self.alarm(format!(
            "STOPPED by the wire guard: {words}; the console has disarmed and latched a stop; report this as a \
             defect, then reset ({}) and arm",
            self.key(Action::ResetStop)
        ));
    }

    fn hold_setpoint(&self) -> Setpoint {
        // The latch goes out with every setpoint: the pack latches its own.
        let flags = if self.estop() { ESTOP_LATCHED } else { 0 };
        // A hold's positions are ignored by the pack; while disarmed they are
        // what it reports, whatever that is, and no frame of the console's
        // names a position outside travel.
        let mut positions = self.commanded;
        for m in &self.profile.motors {
            let (low, high) = m.travel_counts();
            if let Some(p) = usize::from(m.id).checked_sub(1).and_then(|i| positions.get_mut(i)) {
                *p = i64::from(*p).clamp(low, high).clamp(i64::from(i32::MIN), i64::from(i32::MAX)) as i32;
            }
        }
        Setpoint { time_us: (self.now * 1e6) as u64, positions, spindle_rpm: 0, flags }
    }
}

/// The motors in fault, by id, what they drive and their error bits ("motor
/// 7 (left middle 1) BUS"); the motor table's word when none says why.
fn faulted_motors(profile: &crate::profile::Profile, t: &Telemetry) -> String {
    let faulted: Vec<String> = t
        .motors
        .iter()
        .enumerate()
        .filter(|(_, m)| m.errors & crate::link::protocol::errors::FAULTS != 0)
        .map(|(i, m)| {
            let id = (i + 1) as u8;
            format!("motor {id} ({}) {}", super::view::motor_label(profile, id), super::view::error_names(m.errors))
        })
        .collect();
    let first = t.motors.iter().map(|m| m.errors).find(|e| e & crate::link::protocol::errors::FAULTS != 0);
    match faulted.len() {
        0 => "see the motor table".into(),
        1 => format!("{}{}", faulted[0], first.map_or(String::new(), fault_hint)),
        2..=3 => faulted.join(", "),
        n => format!("{} and {} more (see the motor table)", faulted[..2].join(", "), n - 2),
    }
}

/// What an engineer checks for a motor's first fault bit, after a comma.
fn fault_hint(bits: u16) -> String {
    use crate::link::protocol::errors;
    let hint = if bits & errors::BUS != 0 {
        "(its drive does not answer on the pack's bus: check its power, cable, id and baud rate; the pack's own terminal says which)"
    } else if bits & errors::SUPPLY != 0 {
        "(its drive's supply: check the voltage and the power wiring)"
    } else if bits & errors::OVER_TEMPERATURE != 0 {
        "(let it cool below the limit)"
    } else if bits & errors::OVER_CURRENT != 0 {
        "(check the cable and drum are free, not jammed)"
    } else if bits & errors::ENCODER != 0 {
        "(check the motor's encoder and its cable)"
    } else if bits & errors::FOLLOWING != 0 {
        "(it fell behind its goal: check the cable is free)"
    } else {
        return String::new();
    };
    format!(" {hint}")
}
