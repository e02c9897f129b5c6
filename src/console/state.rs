//! The console's state, changed only by `update` from events, so that every
//! behaviour can be tested without a terminal. The setpoint stream is derived
//! from it by `setpoint`, which moves the commanded cables towards the target
//! shape no faster than the profile allows and never outside a motor's travel.

use super::action::Action;
use super::keymap::Keymap;
use super::sequence::{OVERRIDES, RESUME_TOLERANCE, RunState, SequenceRun};
use crate::cables::{CableLengths, cable_lengths, shape_from_lengths, straight_lengths};
use crate::ik::{Mode, Request, Settings, Target, solve};
use crate::kinematics::tool_pose;
use crate::link::protocol::{Command, MOTION_ENABLED, MOTORS, Message, PackState, Reply, Setpoint, Telemetry};
use crate::link::stats::LinkStats;
use crate::math::{Rotation, Vec3, rad};
use crate::motors::arm_motors;
use crate::path::{Act, Plan, Sequence};
use crate::profile::{Profile, Tool};
use crate::shape::{ArmShape, CABLES, SECTIONS, unwrap_angle};
use std::collections::{BTreeMap, VecDeque};
use std::time::Duration;

/// Jog steps: mm and degrees, smallest first.
pub const STEPS: [(f64, f64); 3] = [(0.1, 0.5), (1.0, 2.0), (5.0, 5.0)];
/// Log lines kept.
const LOG: usize = 200;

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
    /// The shape the solver last accepted: where the arm is being sent.
    pub shape: ArmShape,
    pub target: Target,
    pub mode: Mode,
    /// Each section's phi, unwrapped along the arm's motion, rad.
    pub phi: [f64; SECTIONS],
    /// The shape the measured cables say the arm has, and how well they fit it
    /// (RMS cable residual, mm); `None` before telemetry.
    pub measured: Option<(ArmShape, f64)>,
}

impl ArmState {
    pub(crate) fn accept(&mut self, shape: ArmShape, target: Target) {
        for i in 0..SECTIONS {
            // A straight section has no phi to follow: keep the last one.
            if shape.theta(i) > 1e-9 {
                self.phi[i] = unwrap_angle(shape.phi(i), self.phi[i]);
            }
        }
        self.shape = shape;
        self.target = target;
    }
}

/// The latest solve, for the tip panel.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SolveReport {
    pub arm: usize,
    pub reached: bool,
    pub position_error: f64,
    pub rotation_error: f64,
    pub iterations: usize,
    pub elapsed: Duration,
}

/// What the console knows of its link, copied in by the loop that owns it.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct LinkView {
    pub address: String,
    pub stats: LinkStats,
    pub since_last: Option<Duration>,
}

/// What the console does to the world in answer to an event.
#[derive(Debug, Clone, PartialEq)]
pub enum Effect {
    Send(Message),
    /// Read this sequence file and plan it (`Console::loaded` takes the answer).
    Load(std::path::PathBuf),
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

#[derive(Debug, Clone)]
pub struct Console {
    pub profile: Profile,
    pub arms: Vec<ArmState>,
    pub selected: usize,
    pub frame: JogFrame,
    pub step: usize,
    /// Whether the operator has armed (the pack confirms it in telemetry).
    pub armed: bool,
    pub link_lost: bool,
    pub pack: Option<Telemetry>,
    pub gripper_closed: bool,
    pub spindle_on: bool,
    pub spindle_rpm: f64,
    pub help: bool,
    pub panel: Panel,
    pub solve: Option<SolveReport>,
    pub link: LinkView,
    /// Where diagnostics go, for the help screen.
    pub log_path: Option<String>,
    /// (seconds since start, message).
    pub log: VecDeque<(f64, String)>,
    pub now: f64,
    /// Motor positions being commanded, counts (motors 1-19).
    pub commanded: [i32; MOTORS],
    /// The first key bound to each action, for messages.
    keys: BTreeMap<Action, String>,
    /// The loaded sequence and its run.
    pub sequence: Option<SequenceRun>,
    /// The file prompt's text, while it is open.
    pub prompt: Option<String>,
    /// Messages said so far (the log keeps the latest), for the recording.
    pub said: u64,
    /// The session's recording, as the screen shows it.
    pub recording: Option<crate::record::RecordingView>,
    /// A line that heads the screen (a replay says so).
    pub banner: Option<String>,
    settings: Settings,
}

impl Console {
    pub fn new(profile: Profile) -> Self {
        let arms = profile
            .arms
            .iter()
            .map(|arm| {
                let mut state = ArmState {
                    shape: arm.home,
                    target: Target::from_pose(&tool_pose(arm, &arm.home)),
                    mode: if arm.tool == Tool::Grinder { Mode::Axis } else { Mode::Pose },
                    phi: [0.0; SECTIONS],
                    measured: None,
                };
                state.phi = std::array::from_fn(|i| arm.home.phi(i));
                state
            })
            .collect();
        let settings = Settings::new(&profile);
        let mut console = Console {
            profile,
            arms,
            selected: 0,
            frame: JogFrame::Robot,
            step: 1,
            armed: false,
            link_lost: false,
            pack: None,
            gripper_closed: false,
            spindle_on: false,
            spindle_rpm: 3000.0,
            help: false,
            panel: Panel::Overview,
            solve: None,
            link: LinkView::default(),
            log_path: None,
            log: VecDeque::new(),
            now: 0.0,
            commanded: [0; MOTORS],
            keys: BTreeMap::new(),
            sequence: None,
            prompt: None,
            said: 0,
            recording: None,
            banner: None,
            settings,
        };
        if let Ok(keymap) = Keymap::builtin() {
            console.use_keymap(&keymap);
        }
        console.commanded = console.goal_counts();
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

    /// Add a line to the operator's message log.
    pub fn say(&mut self, message: impl Into<String>) {
        if self.log.len() == LOG {
            self.log.pop_front();
        }
        self.log.push_back((self.now, message.into()));
        self.said += 1;
    }

    /// Why the robot may not move now, if it may not.
    pub fn blocked(&self) -> Option<String> {
        if self.link_lost {
            return Some("link lost: nothing moves until it is back and the pack is armed again".into());
        }
        match self.pack.as_ref().map(|t| t.state) {
            Some(PackState::Fault) => Some(format!(
                "pack in fault: clear the fault ({}), then arm ({})",
                self.key(Action::ClearFault),
                self.key(Action::Arm)
            )),
            _ if !self.armed => Some(format!("disarmed: arm the pack ({}) to move", self.key(Action::Arm))),
            _ => None,
        }
    }

    /// The one function that changes the state from an operator action.
    pub fn act(&mut self, action: Action) -> Vec<Effect> {
        let command = |c: Command| Effect::Send(Message::command(c, 0));
        match action {
            Action::Stop => {
                self.halt("stopped");
                self.prompt = None;
                self.armed = false;
                self.spindle_on = false;
                self.say("STOP: every motor quick-stopped, the console disarmed");
                return vec![command(Command::QuickStop)];
            }
            Action::Quit => {
                self.armed = false;
                return vec![command(Command::QuickStop), Effect::Quit];
            }
            Action::Help => self.help = !self.help,
            Action::NextPanel => self.panel = self.panel.next(),
            Action::LoadPath => {
                if self.sequence.as_ref().is_some_and(|r| r.state == RunState::Running) {
                    self.say("refused: a sequence is running; pause or abort it first");
                } else {
                    self.prompt = Some(String::new());
                }
            }
            Action::SpeedOverride => {
                if let Some(run) = &mut self.sequence {
                    run.speed = (run.speed + 1) % OVERRIDES.len();
                    let percent = run.override_percent();
                    self.say(format!("speed override {percent}%"));
                }
            }
            Action::Abort => {
                if let Some(run) = &mut self.sequence
                    && matches!(run.state, RunState::Running | RunState::Paused { .. })
                {
                    run.state = RunState::Aborted;
                    run.stop_at = None;
                    // The arms stay where they are and are jogged from there.
                    for (arm, state) in self.profile.arms.iter().zip(&mut self.arms) {
                        state.target = Target::from_pose(&tool_pose(arm, &state.shape));
                    }
                    self.say("sequence aborted: the arms hold where they are, under manual jog");
                }
            }
            Action::SelectLeft | Action::SelectRight => {
                let name = if action == Action::SelectLeft { "left" } else { "right" };
                if let Some(i) = self.profile.arms.iter().position(|a| a.name == name) {
                    self.selected = i;
                }
            }
            Action::ToggleFrame => {
                self.frame = if self.frame == JogFrame::Robot { JogFrame::Tool } else { JogFrame::Robot }
            }
            Action::CycleMode => {
                let arm = &mut self.arms[self.selected];
                arm.mode = match arm.mode {
                    Mode::Pose => Mode::Axis,
                    Mode::Axis => Mode::Position,
                    Mode::Position => Mode::Planar,
                    Mode::Planar => Mode::Pose,
                };
            }
            Action::StepSmaller => self.step = self.step.saturating_sub(1),
            Action::StepLarger => self.step = (self.step + 1).min(STEPS.len() - 1),
            Action::Arm => {
                if self.link_lost {
                    self.say("cannot arm: the link is lost");
                } else if self.armed {
                    // Arming again must not re-seat the stream on the measured
                    // positions, which lag a moving arm: that would be a jump.
                    self.say("already armed");
                } else {
                    // Arm where the motors are: the stream starts from the measured
                    // positions, so that nothing jumps to a stale command.
                    if let Some(t) = &self.pack {
                        for (c, m) in self.commanded.iter_mut().zip(&t.motors) {
                            *c = m.position;
                        }
                    }
                    self.armed = true;
                    self.say("armed");
                    return vec![command(Command::Enable)];
                }
            }
            Action::Disarm => {
                self.armed = false;
                self.say("disarmed");
                return vec![command(Command::Disable)];
            }
            Action::ClearFault => return vec![command(Command::ClearFault)],
            Action::SetZero => {
                if self.armed {
                    self.say("refused: set zero needs the pack disarmed");
                } else {
                    return vec![command(Command::SetZero)];
                }
            }
            _ => {
                if let Some(reason) = self.blocked() {
                    self.say(format!("refused: {reason}"));
                    return Vec::new();
                }
                let running = self.sequence.as_ref().is_some_and(|r| r.state == RunState::Running);
                let sequence_key = matches!(action, Action::RunPause | Action::StepForward | Action::StepBack);
                if running && !sequence_key {
                    self.say(format!(
                        "refused: a sequence is running; pause ({}) or abort ({}) first",
                        self.key(Action::RunPause),
                        self.key(Action::Abort)
                    ));
                    return Vec::new();
                }
                match action {
                    Action::RunPause | Action::StepForward | Action::StepBack => self.run_key(action),
                    Action::Home => self.home(),
                    Action::GripperOpen => self.gripper_closed = false,
                    Action::GripperClose => self.gripper_closed = true,
                    Action::SpindleToggle => self.spindle_on = !self.spindle_on,
                    Action::SpindleFaster => self.spindle_rpm = (self.spindle_rpm + 500.0).min(self.spindle_max()),
                    Action::SpindleSlower => self.spindle_rpm = (self.spindle_rpm - 500.0).max(0.0),
                    jog => self.jog(jog),
                }
            }
        }
        Vec::new()
    }

    fn spindle_max(&self) -> f64 {
        self.profile.spindle.as_ref().map_or(0.0, |s| s.max_rpm)
    }

    fn home(&mut self) {
        let arm = &self.profile.arms[self.selected];
        self.arms[self.selected].accept(arm.home, Target::from_pose(&tool_pose(arm, &arm.home)));
        self.say(format!("{} arm returning home", arm.name));
    }

    /// One jog step of the selected arm's target, solved from its present shape;
    /// refused, with the reason, when the solver cannot reach it.
    fn jog(&mut self, action: Action) {
        let (mm, degrees) = STEPS[self.step];
        let (axis, sign, turn) = match action {
            Action::JogXPlus => (Vec3::x(), 1.0, false),
            Action::JogXMinus => (Vec3::x(), -1.0, false),
            Action::JogYPlus => (Vec3::y(), 1.0, false),
            Action::JogYMinus => (Vec3::y(), -1.0, false),
            Action::JogZPlus => (Vec3::z(), 1.0, false),
            Action::JogZMinus => (Vec3::z(), -1.0, false),
            Action::RotXPlus => (Vec3::x(), 1.0, true),
            Action::RotXMinus => (Vec3::x(), -1.0, true),
            Action::RotYPlus => (Vec3::y(), 1.0, true),
            Action::RotYMinus => (Vec3::y(), -1.0, true),
            Action::RotZPlus => (Vec3::z(), 1.0, true),
            Action::RotZMinus => (Vec3::z(), -1.0, true),
            _ => return,
        };
        let state = &self.arms[self.selected];
        let direction = match self.frame {
            JogFrame::Robot => axis,
            JogFrame::Tool => state.target.rotation * axis,
        };
        let mut target = state.target;
        if turn {
            target.rotation = Rotation::from_scaled_axis(direction * sign * rad(degrees)) * target.rotation;
        } else {
            target.position += direction * sign * mm;
        }
        let arm = &self.profile.arms[self.selected];
        let Some(motors) = arm_motors(&self.profile, arm) else { return };
        let other = (0..self.arms.len())
            .find(|&i| i != self.selected)
            .map(|i| crate::ik::Obstacle { arm: &self.profile.arms[i], shape: self.arms[i].shape });
        let request = Request { arm, motors, start: state.shape, target, mode: state.mode };
        let solution = solve(&request, other.as_ref(), &self.settings);
        self.solve = Some(SolveReport {
            arm: self.selected,
            reached: solution.reached,
            position_error: solution.position_error,
            rotation_error: solution.rotation_error,
            iterations: solution.iterations,
            elapsed: solution.elapsed,
        });
        if solution.reached {
            self.arms[self.selected].accept(solution.shape, target);
        } else {
            let reason = solution.limit.map_or_else(|| "not reached".to_string(), |l| l.to_string());
            self.say(format!("step refused: {reason}"));
        }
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
        match result {
            Err(why) => self.say(format!("cannot load {path}: {why}")),
            Ok((sequence, plan)) => {
                match plan.failures.first() {
                    Some(f) => self.say(format!("preflight FAILED, the sequence will not run: {f}")),
                    None => self.say(format!(
                        "loaded {path}: preflight passed, {} waypoints, {:.1} s; {} runs, {} steps",
                        plan.waypoints,
                        plan.total_time,
                        self.key(Action::RunPause),
                        self.key(Action::StepForward)
                    )),
                }
                self.sequence = Some(SequenceRun::new(path, sequence, plan, start));
            }
        }
    }

    /// Run, pause, resume, or step the loaded sequence.
    fn run_key(&mut self, action: Action) {
        let key = self.key(Action::LoadPath).to_string();
        let Some(run) = &self.sequence else {
            self.say(format!("no sequence loaded: press {key} to load one"));
            return;
        };
        if let Some(f) = run.plan.failures.first() {
            let why = format!("refused: the preflight failed ({f}); fix the file and load it again");
            self.say(why);
            return;
        }
        let state = run.state.clone();
        if action == Action::RunPause && state == RunState::Running {
            if let Some(run) = &mut self.sequence {
                run.state = RunState::Paused { halted: None };
            }
            self.say("sequence paused");
            return;
        }
        match state {
            RunState::Finished | RunState::Aborted => {
                self.say(format!("the sequence has ended; load it again ({key}) to run it again"));
                return;
            }
            RunState::Ready => {
                // The plan starts where the arms were when it was loaded.
                let moved = run.start.iter().zip(&self.arms).any(|(s, a)| (s.0 - a.shape.0).amax() > 1e-9);
                if moved {
                    self.say(format!(
                        "refused: the arms have moved since the sequence was planned; load it again ({key})"
                    ));
                    return;
                }
            }
            _ => {
                // Resuming: the arm must be where the plan has it.
                if let Some(why) = self.off_plan() {
                    self.say(format!("refused: {why}; step back, or abort and jog it there"));
                    return;
                }
            }
        }
        let profile = &self.profile;
        let Some(run) = &mut self.sequence else { return };
        match action {
            Action::StepForward => {
                let next = run.solved_times().find(|&t| t > run.clock + 1e-9);
                run.direction = 1.0;
                run.stop_at = next;
            }
            Action::StepBack => {
                let previous = run.solved_times().filter(|&t| t < run.clock - 1e-9).last().unwrap_or(0.0);
                run.direction = -1.0;
                run.stop_at = Some(previous);
            }
            _ => {
                run.direction = 1.0;
                run.stop_at = None;
            }
        }
        run.state = RunState::Running;
        let stage = run.place(profile, run.clock).map_or(0, |p| p.stage + 1);
        let total = run.sequence.stages.len();
        self.say(format!("sequence running from stage {stage} of {total}"));
    }

    /// Why the arm the plan moves next is not where the plan has it, if it is not.
    fn off_plan(&self) -> Option<String> {
        let run = self.sequence.as_ref()?;
        let place = run.place(&self.profile, run.clock)?;
        let arm = &self.profile.arms[place.arm];
        let (shape, _) = self.arms[place.arm].measured?;
        let off = (tool_pose(arm, &shape).translation.vector - place.target.position).norm();
        (off > RESUME_TOLERANCE).then(|| {
            format!("the {} arm is {off:.1} mm from where the plan has it (at most {RESUME_TOLERANCE} mm)", arm.name)
        })
    }

    /// Halt a running sequence, saying why.
    fn halt(&mut self, why: &str) {
        if let Some(run) = &mut self.sequence
            && run.state == RunState::Running
        {
            run.state = RunState::Paused { halted: Some(why.to_string()) };
            run.stop_at = None;
            let stage = run.place(&self.profile, run.clock).map_or(0, |p| p.stage + 1);
            self.say(format!(
                "sequence halted at stage {stage}: {why}; resuming checks the arm is where the plan expects"
            ));
        }
    }

    /// Advance a running sequence by `dt` of the stream, moving the arm it
    /// drives and doing its actions.
    fn follow_sequence(&mut self, dt: f64) {
        let Some(run) = &mut self.sequence else { return };
        if run.state != RunState::Running {
            return;
        }
        let scaled = dt * f64::from(run.override_percent()) / 100.0;
        let before = run.place(&self.profile, run.clock).map_or(0, |p| p.point);
        let acts = run.advance(scaled);
        let place = run.place(&self.profile, run.clock);
        let finished = run.state == RunState::Finished;
        if let Some(place) = place {
            // Points passed within this tick end where the plan ends them (an arm
            // whose stage ended mid-tick reaches its last point exactly).
            for p in run.plan.points.get(before..place.point).unwrap_or(&[]) {
                let arm = &self.profile.arms[p.arm];
                self.arms[p.arm].accept(p.shape, Target::from_pose(&tool_pose(arm, &p.shape)));
            }
            let last = if finished { run.plan.points.last() } else { None };
            match last {
                Some(p) => {
                    let arm = &self.profile.arms[p.arm];
                    self.arms[p.arm].accept(p.shape, Target::from_pose(&tool_pose(arm, &p.shape)));
                }
                None => self.arms[place.arm].accept(place.shape, place.target),
            }
        }
        for act in acts {
            match act {
                Act::GripperOpen => self.gripper_closed = false,
                Act::GripperClose => self.gripper_closed = true,
                Act::SpindleOn { rpm } => {
                    self.spindle_on = true;
                    self.spindle_rpm = rpm;
                }
                Act::SpindleOff => self.spindle_on = false,
                Act::Dwell { .. } => {}
            }
            self.say(format!("sequence: {}", act.describe()));
        }
        if finished {
            self.say("sequence finished");
        }
    }

    /// New telemetry from the pack.
    pub fn telemetry(&mut self, t: Telemetry) {
        if t.state == PackState::Fault && self.pack.as_ref().is_none_or(|p| p.state != PackState::Fault) {
            self.halt("the pack reports a fault");
            self.armed = false;
            let key = self.key(Action::ClearFault);
            self.say(format!("the pack reports a fault: see the motor table; clear it ({key}) once the cause is gone"));
        }
        self.link_lost = false;
        self.pack = Some(t);
    }

    /// Fit each arm's shape to its measured cables (warm-started from the last
    /// fit), for the measured tip pose. Cheap; the screen calls it before drawing.
    pub fn refresh_measured(&mut self) {
        for (i, arm) in self.profile.arms.iter().enumerate() {
            let Some(lengths) = self.measured_lengths(i) else { continue };
            let state = &mut self.arms[i];
            let guess = state.measured.map_or(state.shape, |(shape, _)| shape);
            state.measured = Some(shape_from_lengths(arm, &lengths, &guess));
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

    /// Cable lengths, mm, of arm `i` from motor counts (commanded or measured).
    fn lengths_from_counts(&self, i: usize, counts: impl Fn(usize) -> i32) -> Option<CableLengths> {
        let arm = &self.profile.arms[i];
        let motors = arm_motors(&self.profile, arm)?;
        let straight = straight_lengths(arm);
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

    /// The pack's answer to a command: refusals are told to the operator.
    pub fn acknowledged(&mut self, code: u8, reply: Reply) {
        let name = match crate::link::protocol::command(code) {
            Some(Command::Enable) => "arm",
            Some(Command::Disable) => "disarm",
            Some(Command::QuickStop) => "stop",
            Some(Command::ClearFault) => "clear fault",
            Some(Command::SetZero) => "set zero",
            Some(Command::SetWatchdog) => "set watchdog",
            None => "an unknown command",
        };
        let why = match reply {
            Reply::Accepted => return,
            Reply::UnknownCommand => "it does not know the command; check the pack's firmware version",
            Reply::NotInThisState => "not in its present state (disarm first, or clear the fault)",
            Reply::FaultCausePresent => "the fault's cause is still there; see the motor table",
            Reply::ArgumentOutOfRange => "the value is out of its range",
        };
        if code == Command::Enable as u8 {
            self.armed = false;
        }
        self.say(format!("the pack refused {name}: {why}"));
    }

    pub fn lost(&mut self) {
        self.halt("the link is lost");
        if !self.link_lost {
            self.say("link lost: the console has disarmed; the pack's watchdog stops the motors");
        }
        self.link_lost = true;
        self.armed = false;
    }

    /// The motor counts of the target shapes (cables) and the gripper.
    fn goal_counts(&self) -> [i32; MOTORS] {
        let mut goal = self.commanded;
        for (arm, state) in self.profile.arms.iter().zip(&self.arms) {
            let Some(motors) = arm_motors(&self.profile, arm) else { continue };
            let change = cable_lengths(arm, &state.shape) - straight_lengths(arm);
            for c in 0..CABLES {
                let m = motors[c];
                // Never beyond travel, whatever the solver said.
                goal[usize::from(m.id) - 1] = m.counts_within(change[c]) as i32;
            }
        }
        if let Some(g) = &self.profile.gripper
            && let Some(m) = self.profile.motor(g.motor)
        {
            let mm = if self.gripper_closed { g.closed } else { g.open };
            goal[usize::from(g.motor) - 1] = m.counts_within(mm) as i32;
        }
        goal
    }

    /// The next setpoint, `dt` seconds after the last: every motor moves towards
    /// its goal by at most its speed limit times `dt`. While the robot may not
    /// move, it holds.
    pub fn setpoint(&mut self, dt: f64) -> Setpoint {
        self.now += dt;
        let moving = self.blocked().is_none();
        if !moving {
            let why = self.blocked().unwrap_or_default();
            self.halt(&why);
        } else {
            self.follow_sequence(dt);
        }
        if moving {
            let goal = self.goal_counts();
            for (i, position) in self.commanded.iter_mut().enumerate() {
                let Some(m) = self.profile.motor((i + 1) as u8) else { continue };
                let most = (m.speed_limit * m.counts_per_mm().abs() * dt).floor().max(1.0) as i64;
                let step = (i64::from(goal[i]) - i64::from(*position)).clamp(-most, most);
                *position = (i64::from(*position) + step) as i32;
            }
        }
        // The last guard: whatever the solver, the telemetry adopted at arming or
        // a sequence asked for, no setpoint leaves a motor's travel.
        for (i, position) in self.commanded.iter_mut().enumerate() {
            let Some(m) = self.profile.motor((i + 1) as u8) else { continue };
            let (low, high) = m.travel_counts();
            *position = i64::from(*position).clamp(low, high) as i32;
        }
        let rpm = if moving && self.spindle_on { self.spindle_rpm } else { 0.0 };
        Setpoint {
            time_us: (self.now * 1e6) as u64,
            positions: self.commanded,
            spindle_rpm: rpm.round() as u16,
            flags: if moving { MOTION_ENABLED } else { 0 },
        }
    }
}
