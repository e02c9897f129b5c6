//! The model-based proof of issue 22: the real console state (`Console`, driven
//! as `src/console/run.rs` drives it, through one adapter, `Driver`) against a
//! model of the actuation pack written from `docs/protocol.md` alone (`Pack`:
//! idle / armed / stopping / fault, the command results table, quick-stop
//! through stopping to idle, the watchdog while armed, telemetry every period,
//! the acknowledgement naming the command frame's sequence, sessions), over a
//! model link that drops, duplicates, delays and so reorders frames in both
//! directions (`Wire`), driven by random operator inputs, terminal resizes,
//! pack restarts (a new pack, a new session) and motor faults.
//!
//! Tool: `proptest-state-machine`. The console is a large, non-hashable
//! struct with float clocks, so a model checker that stores and compares
//! states (`stateright`) cannot hold it; a random walk over histories, shrunk
//! to the shortest failing one, can drive the real code unchanged. The
//! reference machine generates the operator's and the world's transitions;
//! the system under test is the console with the pack and link models around
//! it, all on simulated time (integer microseconds: no wall clock, no
//! threads), so a case is a pure function of its transitions and seeds.
//!
//! Each property is its own test (the same machine, checking only that
//! property), so that each fails and shrinks on its own:
//! - `after_a_stop_nothing_arms_until_reset_and_arm`: an enable that the
//!   console sent after the operator's stop, and before the operator reset
//!   the stop and pressed arm, never arms the pack (the strict form, counted
//!   at the pack model as it takes the enable; an enable sent before the stop
//!   that overtakes the stop's quick-stop on the wire is not counted: the
//!   quick-stop, sent after it, has a greater sequence and brings it down);
//! - `the_console_is_armed_only_while_the_pack_is`: while `console.armed`,
//!   the newest telemetry the console took was sent by the pack model while
//!   ARMED, and it is at most `ARMED_LATENCY` old (the link-loss timeout, the
//!   model link's longest delay and the longest tick: the telemetry in flight);
//! - `every_setpoint_is_within_the_limits`: every motion-enabled setpoint is
//!   within each motor's travel, and successive ones within its speed and
//!   acceleration, in counts as `docs/protocol.md` converts them, with one
//!   count of rounding on each setpoint (see `Limits`);
//! - `every_ack_completes_its_own_command`: the console arms only after an
//!   accepted acknowledgement naming a frame of the operator's latest enable
//!   (not an older enable's), says "zero set" or "fault cleared" only on an
//!   accepted acknowledgement of that command, and when the first answer to
//!   the operator's latest command (not cancelled by a stop, a disarm, a lost
//!   link or its 0.5 s timeout) is a refusal, the log says the pack refused;
//! - `nothing_moves_that_no_command_asked_for`: a motion-enabled setpoint
//!   changes a motor's position (or runs the spindle) only while a jog, home,
//!   gripper move or spindle start that the operator asked for since arming
//!   can be under way (its move's duration, as the solver planned it).
//!
//! Cases: `CASES` (1000) per property, each of 5 to `STEPS` (50)
//! transitions (a step is up to 0.7 s of simulated time, a key, a burst of up
//! to 5 keys, a resize, a change of the link's weather, a pack restart, a
//! motor fault, or a stall of the console's thread of up to 40 ms), from the
//! fixed seed `SEED`: the same cases every run. `PROPTEST_CASES` overrides the
//! count and `PROPTEST_RNG_SEED` the seed, for long runs. The whole file
//! takes about 15 s on 2 cores in release (16 s with the three properties that
//! fail on that branch shrinking).
//!
//! Not from the document: the limits digest in the model pack's welcome is
//! the console's own (`tendon::link::limits`), so that arming is never refused
//! for a digest the model got wrong; `tests/protocol_doc.rs` checks the digest.
//!
//! Below the properties, the shortest failing histories they found on the
//! branch this was written on (findings 1, 2 and 6 of issue 22), replayed.

use proptest::prelude::*;
use proptest::test_runner::{Config, RngSeed};
use proptest_state_machine::{ReferenceStateMachine, StateMachineTest, prop_state_machine};
use std::collections::{BTreeMap, VecDeque};
use tendon::console::action::Action;
use tendon::console::state::{Console, Effect};
use tendon::link::protocol::{
    Command, ESTOP_LATCHED, Frame, MOTION_ENABLED, MOTORS, Message, MotorReport, MotorState, PackState, Reply,
    Setpoint, Telemetry, errors,
};
use tendon::link::session::ConsoleSession;
use tendon::link::stats::LinkStats;
use tendon::motion::job::Outcome;
use tendon::profile::Profile;

const CASES: u32 = 1000;
const STEPS: usize = 50;
const SEED: u64 = 22;

/// Simulated time, microseconds.
type Us = u64;
const MS: Us = 1_000;

/// The console's link-loss timeout (`--timeout-ms`' default) and hello period,
/// and the longest interval one setpoint covers (`run.rs`' `MAX_DT`).
const LINK_TIMEOUT: Us = 250 * MS;
const HELLO_EVERY: Us = 50 * MS;
const MAX_DT: Us = 10 * MS;
/// The console's command timeout (docs/protocol.md: 500 ms without an
/// acknowledgement is a fault of the link).
const COMMAND_TIMEOUT: Us = 500 * MS;
/// The longest the model link delays a frame.
const MAX_DELAY: Us = 30 * MS;
/// How old the telemetry behind an armed console may be: no frame for the link
/// timeout and the console counts the link lost; that frame may have been
/// `MAX_DELAY` in flight, and the loss is noticed at the next tick, which may
/// come `MAX_DT` late (a stalled thread) and a tick after that.
const ARMED_LATENCY: Us = LINK_TIMEOUT + MAX_DELAY + 4 * MAX_DT + 2 * MS;
/// The pack's watchdog timeout at start (docs/protocol.md, "Watchdog").
const WATCHDOG: Us = 100 * MS;
/// Frames the controller takes from the link per tick (`run.rs`).
const FRAMES_PER_TICK: usize = 32;
/// The console plans every move within this share of the limits (docs/protocol.md, "Limits").
const PLAN_SHARE: f64 = 0.97;

// ---------------------------------------------------------------------------
// The properties.

const STOP: u8 = 1;
const ARMED: u8 = 2;
const LIMITS: u8 = 4;
const ACKS: u8 = 8;
const UNASKED: u8 = 16;

fn property_name(p: u8) -> &'static str {
    match p {
        STOP => "after a stop the pack armed before reset and arm",
        ARMED => "the console shows armed while the pack is not",
        LIMITS => "a setpoint beyond the profile's limits",
        ACKS => "an acknowledgement completed another command, or a refusal was lost",
        UNASKED => "something moved that no command asked for",
        _ => "?",
    }
}

// ---------------------------------------------------------------------------
// A small deterministic generator (SplitMix64): the link's fates.

#[derive(Debug, Clone)]
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }

    /// True with `percent` % chance.
    fn chance(&mut self, percent: u8) -> bool {
        self.next() % 100 < u64::from(percent)
    }

    fn below(&mut self, n: u64) -> u64 {
        if n == 0 { 0 } else { self.next() % (n + 1) }
    }
}

// ---------------------------------------------------------------------------
// Limits in counts, as docs/protocol.md ("Limits and their digest") converts
// the profile: counts = mm x counts_per_rev / (2 pi drum_radius_mm), with the
// motor's direction; travel ends rounded towards zero, speed and acceleration
// rounded down.

#[derive(Debug, Clone, Copy)]
struct Limits {
    low: f64,
    high: f64,
    speed: f64,
    accel: f64,
}

fn limits(profile: &Profile) -> [Option<Limits>; MOTORS] {
    let mut out = [None; MOTORS];
    for m in &profile.motors {
        let per_mm = f64::from(m.counts_per_rev) / (std::f64::consts::TAU * m.drum_radius);
        let a = (m.travel[0] * per_mm * m.direction).trunc();
        let b = (m.travel[1] * per_mm * m.direction).trunc();
        let i = usize::from(m.id) - 1;
        if i < MOTORS {
            out[i] = Some(Limits {
                low: a.min(b),
                high: a.max(b),
                speed: (m.speed_limit * per_mm).floor(),
                accel: (m.accel_limit * per_mm).floor(),
            });
        }
    }
    out
}

// ---------------------------------------------------------------------------
// The pack, from docs/protocol.md alone.

#[derive(Debug, Clone, Copy, Default)]
struct Motor {
    position: f64,
    velocity: f64,
    target: f64,
    state: MotorState,
    errors: u16,
    /// An injected fault's cause is present until then.
    cause_until: Us,
}

/// What the world knows of a frame the console sent.
#[derive(Debug, Clone, Copy, Default)]
struct Meta {
    /// Every frame the console sends, numbered in order (across sessions).
    number: u64,
    /// Sent after the operator's stop and before the operator reset it and
    /// pressed arm: an enable among these must not arm the pack.
    after_stop: bool,
}

#[derive(Debug, Clone)]
struct Pack {
    /// Restarts so far: a restarted pack is a new one.
    generation: u32,
    booted: Us,
    state: PackState,
    motors: [Motor; MOTORS],
    limits: [Option<Limits>; MOTORS],
    limits_digest: [u8; 8],
    /// The present session: its number, the greatest sequence taken in it.
    session: Option<u64>,
    taken: u64,
    /// The pack's own sequence in the present or offered session.
    sent: u64,
    /// The offered session (one console, one address: at most one offer).
    offer: Option<(u64, u64)>,
    last_feed: Us,
    watchdog: Us,
    last_applied: u64,
    /// When the present stop began (a period in stopping at least).
    stopping_since: Us,
    /// A DYNAMIXEL-like pack: enable refused (5) until set zero.
    needs_zero: bool,
    zeroed: bool,
    /// The E-STOP latch ("E-STOP"): set by a setpoint with flag bit 1,
    /// cleared only by reset E-STOP (7); enable is refused (6) while set.
    latched: bool,
    refused: u32,
    rng: Rng,
    /// Frames for the console, in order.
    out: Vec<Frame>,
    /// The enable that armed the pack, if one did in the last call.
    armed_by: Option<Meta>,
}

impl Pack {
    fn new(profile: &Profile, digest: [u8; 8], generation: u32, now: Us, needs_zero: bool, seed: u64) -> Pack {
        Pack {
            generation,
            booted: now,
            state: PackState::Idle,
            motors: [Motor::default(); MOTORS],
            limits: limits(profile),
            limits_digest: digest,
            session: None,
            taken: 0,
            sent: 0,
            offer: None,
            last_feed: now,
            watchdog: WATCHDOG,
            last_applied: 0,
            stopping_since: now,
            needs_zero,
            zeroed: false,
            latched: false,
            refused: 0,
            rng: Rng(seed ^ 0x5eed_0000 ^ u64::from(generation)),
            out: Vec::new(),
            armed_by: None,
        }
    }

    fn refuse(&mut self) {
        self.refused = self.refused.saturating_add(1);
    }

    fn faulted(&self) -> bool {
        self.motors.iter().any(|m| m.errors & errors::FAULTS != 0)
    }

    /// A frame from the console ("Sessions", "Refusing frames").
    fn receive(&mut self, frame: Frame, meta: Meta, now: Us) {
        match frame.message {
            Message::Hello { nonce } => {
                if frame.session != 0 || self.state == PackState::Armed {
                    return self.refuse();
                }
                let (id, sequence) = match self.offer {
                    Some((id, sequence)) => (id, sequence + 1),
                    None => (self.rng.next() | 1, 1),
                };
                self.offer = Some((id, sequence));
                self.out.push(Frame {
                    session: id,
                    sequence,
                    message: Message::Welcome { nonce, limits: self.limits_digest },
                });
            }
            Message::Telemetry(_) | Message::Ack { .. } | Message::Welcome { .. } => self.refuse(),
            message => {
                if self.session == Some(frame.session) && frame.session != 0 {
                    if frame.sequence <= self.taken {
                        return self.refuse();
                    }
                } else if let Some((id, sequence)) = self.offer.filter(|(id, _)| *id == frame.session) {
                    if frame.sequence == 0 || self.state == PackState::Armed {
                        return self.refuse();
                    }
                    self.session = Some(id);
                    self.sent = sequence;
                    self.offer = None;
                    self.last_applied = 0;
                } else {
                    return self.refuse();
                }
                self.taken = frame.sequence;
                self.take(frame.sequence, message, meta, now);
            }
        }
    }

    fn take(&mut self, sequence: u64, message: Message, meta: Meta, now: Us) {
        match message {
            Message::Setpoint(s) => {
                self.last_feed = now;
                if s.flags & ESTOP_LATCHED != 0 {
                    self.latched = true;
                    if self.state == PackState::Armed {
                        self.stop(now);
                    }
                }
                if self.state == PackState::Armed {
                    self.apply(&s);
                    self.last_applied = sequence;
                }
            }
            Message::Heartbeat { .. } => self.last_feed = now,
            Message::Command { code, argument } => {
                let reply = self.command(code, argument, meta, now);
                let Some(session) = self.session else { return };
                self.sent += 1;
                self.out.push(Frame {
                    session,
                    sequence: self.sent,
                    message: Message::Ack { sequence, command: code, reply },
                });
            }
            _ => {}
        }
    }

    /// A setpoint taken while armed ("0x01 setpoint").
    fn apply(&mut self, s: &Setpoint) {
        for (i, m) in self.motors.iter_mut().enumerate() {
            let Some(l) = self.limits[i] else { continue };
            if s.flags & MOTION_ENABLED == 0 {
                // Hold: brake at the limit and stay where it comes to rest.
                m.target = m.position + m.velocity * m.velocity.abs() / (2.0 * l.accel);
            } else {
                let p = f64::from(s.positions[i]);
                if p < l.low || p > l.high {
                    m.errors |= errors::SETPOINT_OUT_OF_RANGE;
                } else {
                    m.errors &= !errors::SETPOINT_OUT_OF_RANGE;
                    m.target = p;
                }
            }
        }
    }

    /// The results table of "0x02 command".
    fn command(&mut self, code: u8, argument: u16, meta: Meta, now: Us) -> Reply {
        use PackState::*;
        let Some(command) = tendon::link::protocol::command(code) else { return Reply::UnknownCommand };
        match (command, self.state) {
            (Command::Enable, _) if self.latched => Reply::StopLatched,
            (Command::ResetStop, _) => {
                self.latched = false;
                Reply::Accepted
            }
            (Command::Enable, Idle) => {
                if self.needs_zero && !self.zeroed {
                    return Reply::NotZeroed;
                }
                for m in &mut self.motors {
                    m.state = MotorState::Enabled;
                    m.target = m.position;
                    m.velocity = 0.0;
                }
                self.state = Armed;
                self.last_feed = now;
                self.armed_by = Some(meta);
                Reply::Accepted
            }
            (Command::Enable, Armed) => Reply::Accepted,
            (Command::Enable, _) => Reply::NotInThisState,
            (Command::Disable, Fault) => Reply::Accepted,
            (Command::Disable, _) => {
                for m in self.motors.iter_mut().filter(|m| m.state != MotorState::Fault) {
                    m.state = MotorState::Disabled;
                    m.velocity = 0.0;
                }
                self.state = if self.faulted() { Fault } else { Idle };
                if self.state == Fault {
                    for m in self.motors.iter_mut().filter(|m| m.errors & errors::FAULTS != 0) {
                        m.state = MotorState::Fault;
                    }
                }
                Reply::Accepted
            }
            (Command::QuickStop, Armed) => {
                self.stop(now);
                Reply::Accepted
            }
            (Command::QuickStop, _) => Reply::Accepted,
            (Command::ClearFault, Fault) => {
                let present = self.motors.iter().any(|m| m.errors & errors::FAULTS != 0 && m.cause_until > now);
                if present {
                    return Reply::FaultCausePresent;
                }
                for m in &mut self.motors {
                    m.state = MotorState::Disabled;
                    m.errors = 0;
                }
                self.state = Idle;
                Reply::Accepted
            }
            (Command::ClearFault, _) => Reply::Accepted,
            (Command::SetZero, Idle) => {
                for m in &mut self.motors {
                    m.position = 0.0;
                    m.target = 0.0;
                }
                self.zeroed = true;
                Reply::Accepted
            }
            (Command::SetZero, _) => Reply::NotInThisState,
            (Command::SetWatchdog, _) => {
                if (10..=1000).contains(&argument) {
                    self.watchdog = Us::from(argument) * MS;
                    Reply::Accepted
                } else {
                    Reply::ArgumentOutOfRange
                }
            }
        }
    }

    /// Every enabled motor decelerates to rest; the pack is *stopping*.
    fn stop(&mut self, now: Us) {
        for m in self.motors.iter_mut().filter(|m| m.state == MotorState::Enabled) {
            m.state = MotorState::QuickStop;
        }
        self.state = PackState::Stopping;
        self.stopping_since = now;
    }

    fn inject(&mut self, motor: usize, bit: u16, until: Us) {
        if let Some(m) = self.motors.get_mut(motor) {
            m.errors |= bit;
            m.cause_until = m.cause_until.max(until);
        }
    }

    /// One control period (1 ms): the watchdog, faults, the motors' motion,
    /// the end of a stop, telemetry.
    fn step(&mut self, now: Us) {
        let dt = 1e-3;
        if self.state == PackState::Armed && now.saturating_sub(self.last_feed) > self.watchdog {
            for m in &mut self.motors {
                m.errors |= errors::WATCHDOG;
            }
        }
        if self.faulted() && matches!(self.state, PackState::Idle | PackState::Armed) {
            self.stop(now);
        }
        for (i, m) in self.motors.iter_mut().enumerate() {
            let Some(l) = self.limits[i] else { continue };
            let dv = l.accel * dt;
            match m.state {
                MotorState::Enabled => {
                    let e = m.target - m.position;
                    let wanted = e.signum() * l.speed.min((2.0 * l.accel * e.abs()).sqrt());
                    m.velocity += (wanted - m.velocity).clamp(-dv, dv);
                    m.position += m.velocity * dt;
                    if (m.target - m.position).abs() < 0.5 && m.velocity.abs() <= dv {
                        m.position = m.target;
                        m.velocity = 0.0;
                    }
                }
                MotorState::QuickStop => {
                    m.velocity -= m.velocity.clamp(-dv, dv);
                    m.position += m.velocity * dt;
                }
                _ => m.velocity = 0.0,
            }
        }
        if self.state == PackState::Stopping
            && now >= self.stopping_since + MS
            && self.motors.iter().all(|m| m.velocity == 0.0)
        {
            let fault = self.faulted();
            for m in &mut self.motors {
                m.state = if m.errors & errors::FAULTS != 0 { MotorState::Fault } else { MotorState::Disabled };
            }
            self.state = if fault { PackState::Fault } else { PackState::Idle };
        }
        if let Some(session) = self.session {
            self.sent += 1;
            let motors = std::array::from_fn(|i| {
                let m = &self.motors[i];
                MotorReport {
                    position: m.position.round() as i32,
                    velocity: m.velocity.round() as i32,
                    current_ma: 0,
                    temperature_decidegrees: 250,
                    state: m.state,
                    errors: m.errors,
                }
            });
            let t = Telemetry {
                time_us: now - self.booted,
                last_setpoint: self.last_applied,
                state: self.state,
                flags: u8::from(self.latched),
                spindle_rpm: 0,
                refused: self.refused,
                motors,
            };
            self.out.push(Frame { session, sequence: self.sent, message: Message::Telemetry(Box::new(t)) });
        }
    }
}

// ---------------------------------------------------------------------------
// The link: each frame is dropped, or delivered once or twice, each copy after
// its own delay (so frames overtake each other).

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Weather {
    /// Percent of frames lost towards the pack, and towards the console.
    drop_to_pack: u8,
    drop_to_console: u8,
    /// Percent of frames delivered twice.
    duplicate: u8,
    /// Each copy is delayed by 0 to this, us.
    delay: u32,
    /// The solver takes this long, ms.
    solve_ms: u8,
}

impl Weather {
    const CLEAR: Weather = Weather { drop_to_pack: 0, drop_to_console: 0, duplicate: 0, delay: 0, solve_ms: 0 };
}

#[derive(Debug, Clone)]
struct InFlight<T> {
    arrive: Us,
    order: u64,
    frame: Frame,
    extra: T,
}

#[derive(Debug, Clone)]
struct Wire<T> {
    queue: Vec<InFlight<T>>,
}

impl<T: Clone> Wire<T> {
    fn new() -> Self {
        Wire { queue: Vec::new() }
    }

    /// Put `frame` on the wire to arrive at each of `arrivals` (none: lost).
    fn send(&mut self, frame: Frame, extra: T, arrivals: &[Us], order: &mut u64) {
        for &arrive in arrivals {
            *order += 1;
            self.queue.push(InFlight { arrive, order: *order, frame: frame.clone(), extra: extra.clone() });
        }
    }

    /// The frames arrived by `now`, in their order of arrival, `most` at most.
    fn arrived(&mut self, now: Us, most: usize) -> Vec<InFlight<T>> {
        self.queue.sort_by_key(|f| (f.arrive, f.order));
        let n = self.queue.iter().take(most).take_while(|f| f.arrive <= now).count();
        self.queue.drain(..n).collect()
    }
}

// ---------------------------------------------------------------------------
// The adapter: every call into the console, as `run.rs`' controller makes it.
// When the console's API changes (commands correlated by sequence), this is
// the one place to change: `send` is where each frame gets its sequence (tell
// the console a command frame's there), `deliver` where an acknowledgement's
// `sequence` is in hand (pass it to `acknowledged`).

/// A frame the console sent, and whether it is a command it issued just now
/// (an `Effect::Send`, not a resend from `take_outgoing`).
#[derive(Debug, Clone)]
struct Sent {
    frame: Frame,
    fresh: bool,
}

struct Driver {
    console: Console,
    session: ConsoleSession,
    stats: LinkStats,
    limits: [u8; 8],
    last_received: Option<Us>,
    hello_at: Option<Us>,
    last_tick: Us,
    quit: bool,
    /// Jobs being solved, and when each outcome comes back.
    solving: Vec<(Us, Outcome)>,
    solve_us: Us,
    /// Frames to put on the wire, in order.
    out: Vec<Sent>,
    /// The last tick counted the link lost.
    lost: bool,
    /// When it started (no frame for the link timeout from then is a loss).
    opened: Us,
}

impl Driver {
    fn new(profile: Profile, now: Us) -> Driver {
        let limits = tendon::link::limits::Limits::from_profile(&profile).digest();
        Driver {
            console: Console::new(profile),
            session: ConsoleSession::default(),
            stats: LinkStats::default(),
            limits,
            last_received: None,
            hello_at: None,
            last_tick: now,
            quit: false,
            solving: Vec::new(),
            solve_us: 0,
            out: Vec::new(),
            lost: false,
            opened: now,
        }
    }

    /// An operator action, as a key bound to it delivers it.
    fn send_action(&mut self, action: Action, now: Us) {
        if self.quit {
            return;
        }
        let effects = self.console.act(action);
        self.effects(effects, true, now);
    }

    fn resize(&mut self, width: u16, height: u16) {
        if !self.quit {
            self.console.resize(width, height);
        }
    }

    /// Outcomes of jobs due by `now`, handed to the console as `run.rs` does
    /// (`Input::Solved`); the moves they planned: (arm, duration s).
    fn solved_due(&mut self, now: Us) -> Vec<(usize, f64)> {
        let mut moves = Vec::new();
        while let Some(i) = self.solving.iter().position(|(due, _)| *due <= now) {
            let (_, outcome) = self.solving.remove(i);
            if self.quit {
                continue;
            }
            if let Ok((_, _, mv)) = &outcome.result {
                moves.push((outcome.arm, mv.duration()));
            }
            let effects = self.console.solved(outcome);
            self.effects(effects, true, now);
        }
        moves
    }

    fn effects(&mut self, effects: Vec<Effect>, fresh: bool, now: Us) {
        for effect in effects {
            match effect {
                Effect::Send(message) => self.send(message, fresh, now),
                Effect::Solve(job) => self.solving.push((now + self.solve_us, job.run())),
                Effect::Load(_) => {}
                Effect::Quit => self.quit = true,
            }
        }
    }

    /// `Link::send`: a hello first if one is due, then the message as a frame
    /// of the session (nothing before a welcome).
    fn send(&mut self, message: Message, fresh: bool, now: Us) {
        self.hello_if_due(now);
        let setpoint = matches!(message, Message::Setpoint(_));
        if let Some(frame) = self.session.frame(message.clone()) {
            if !setpoint {
                // Its answer is matched by this number.
                self.console.sent(&message, frame.sequence);
            }
            self.out.push(Sent { frame, fresh });
        }
    }

    /// `Link::hello_if_due`.
    fn hello_if_due(&mut self, now: Us) {
        let silent = self.last_received.is_none_or(|t| now - t > LINK_TIMEOUT);
        let due = self.hello_at.is_none_or(|t| now - t >= HELLO_EVERY);
        if (self.session.id().is_none() || silent) && due {
            self.hello_at = Some(now);
            let hello = self.session.hello();
            self.out.push(Sent { frame: hello, fresh: false });
        }
    }

    /// A frame from the pack, as the controller's tick takes it: the message
    /// if the console's session layer admitted it.
    fn deliver(&mut self, frame: Frame, now: Us) -> Option<Message> {
        let frame = self.session.admit(frame, &mut self.stats).ok()?;
        self.last_received = Some(now);
        if self.quit {
            return None;
        }
        match &frame.message {
            Message::Telemetry(t) => self.console.telemetry(**t),
            // The acknowledgement names its command frame's `sequence`;
            // today's console matches by the code alone.
            Message::Ack { sequence, command, reply } => self.console.acknowledged(*sequence, *command, *reply),
            Message::Welcome { limits, .. } => self.console.link.limits_differ = *limits != self.limits,
            _ => {}
        }
        Some(frame.message)
    }

    /// The rest of the controller's tick, after the frames: link loss, the
    /// setpoint (with the time it covers, s), the commands due again.
    fn tick(&mut self, now: Us) -> Option<(f64, Setpoint)> {
        if self.quit {
            return None;
        }
        let dt = (now - self.last_tick).min(MAX_DT) as f64 * 1e-6;
        self.last_tick = now;
        let lost = self.last_received.map_or(now - self.opened > LINK_TIMEOUT, |t| now - t > LINK_TIMEOUT);
        self.lost = lost;
        if lost {
            self.console.lost();
        }
        let setpoint = self.console.setpoint(dt);
        if lost {
            self.hello_if_due(now);
        } else {
            self.send(Message::Setpoint(setpoint), false, now);
        }
        for message in self.console.take_outgoing() {
            self.send(message, false, now);
        }
        Some((dt, setpoint))
    }
}

// ---------------------------------------------------------------------------
// The world: console, pack and link on one simulated clock, and the checks.

struct World {
    checks: u8,
    profile: Profile,
    limits: [Option<Limits>; MOTORS],
    driver: Driver,
    pack: Pack,
    to_pack: Wire<Meta>,
    to_console: Wire<Us>,
    weather: Weather,
    rng: Rng,
    seed: u64,
    order: u64,
    t: Us,
    /// The console's thread does not tick until then.
    stalled_until: Us,
    /// The terminal's size, for a console started again.
    size: (u16, u16),
    /// Consoles started so far (after a quit, the operator starts it again).
    consoles: u32,
    /// Frames the console has sent.
    numbered: u64,
    /// Every frame to the console takes exactly this long (a hand-made
    /// history's link); those to the pack none.
    fixed_delay: Option<Us>,
    // -- property 1: the operator stopped and has not yet reset and armed.
    after_stop: bool,
    // -- property 2: the newest telemetry the console took (sent at, state).
    newest: Option<(Us, PackState)>,
    // -- property 3: the motion-enabled stream since it last held (stream time s, positions).
    stream_time: f64,
    run: Vec<(f64, [i32; MOTORS])>,
    // -- property 4: per command code, the operator's latest such command: the
    // first frame number of it, when it was issued, whether it is still
    // waited for, whether an answer to it came, whether it was accepted.
    commands: BTreeMap<u8, Current>,
    /// Command frames by (session, sequence): their numbers.
    command_frames: BTreeMap<(u64, u64), (u64, u8)>,
    was_armed: bool,
    // -- property 5: until when (stream time) each motor may move; the spindle may run.
    may_move_until: [f64; MOTORS],
    spindle_asked: bool,
    /// What happened lately, for the failure's message.
    trace: VecDeque<String>,
    /// The pack armed at least once, and a move went out (for the smoke test).
    armed_ever: bool,
    moved_ever: bool,
}

#[derive(Debug, Clone, Copy)]
struct Current {
    from: u64,
    at: Us,
    live: bool,
    answered: bool,
    accepted: bool,
    /// The console has said that the pack refused this command since it was issued.
    told: bool,
}

impl World {
    fn new(checks: u8, init: &Init) -> World {
        let profile = Profile::builtin().expect("the built-in profile is valid");
        let driver = Driver::new(profile.clone(), 0);
        let digest = driver.limits;
        let pack = Pack::new(&profile, digest, 0, 0, init.needs_zero, init.seed);
        let mut world = World {
            checks,
            limits: limits(&profile),
            profile,
            driver,
            pack,
            to_pack: Wire::new(),
            to_console: Wire::new(),
            weather: init.weather,
            rng: Rng(init.seed),
            seed: init.seed,
            order: 0,
            t: 0,
            stalled_until: 0,
            size: (200, 60),
            consoles: 1,
            numbered: 0,
            fixed_delay: None,
            after_stop: false,
            newest: None,
            stream_time: 0.0,
            run: Vec::new(),
            commands: BTreeMap::new(),
            command_frames: BTreeMap::new(),
            was_armed: false,
            may_move_until: [f64::NEG_INFINITY; MOTORS],
            spindle_asked: false,
            trace: VecDeque::new(),
            armed_ever: false,
            moved_ever: false,
        };
        world.driver.solve_us = Us::from(init.weather.solve_ms) * MS;
        world.driver.resize(200, 60);
        world
    }

    fn note(&mut self, what: String) {
        if self.trace.len() == 60 {
            self.trace.pop_front();
        }
        self.trace.push_back(format!("{:9.3} s  {what}", self.t as f64 * 1e-6));
    }

    fn fail(&self, property: u8, what: String) {
        if self.checks & property != 0 {
            let log: Vec<String> =
                self.driver.console.log.iter().rev().take(8).rev().map(|(t, m)| format!("  {t:.3} {m}")).collect();
            panic!(
                "{}: {what}\n-- recent events:\n{}\n-- console log:\n{}",
                property_name(property),
                self.trace.iter().cloned().collect::<Vec<_>>().join("\n"),
                log.join("\n")
            );
        }
    }

    /// When a frame sent now arrives: lost (`drop` %), once, or twice
    /// (`duplicate` %), each copy after its own delay.
    fn fates(&mut self, drop: u8, to_console: bool) -> Vec<Us> {
        if self.rng.chance(drop) {
            return Vec::new();
        }
        if let Some(delay) = self.fixed_delay.filter(|_| to_console) {
            return vec![self.t + delay];
        }
        let copies = if self.rng.chance(self.weather.duplicate) { 2 } else { 1 };
        let delay = u64::from(self.weather.delay).min(MAX_DELAY);
        (0..copies).map(|_| self.t + self.rng.below(delay)).collect()
    }

    /// Put the console's frames on the wire, numbered.
    fn flush(&mut self) {
        for Sent { frame, fresh } in std::mem::take(&mut self.driver.out) {
            self.numbered += 1;
            let meta = Meta { number: self.numbered, after_stop: self.after_stop };
            if let Message::Command { code, .. } = frame.message {
                self.command_frames.insert((frame.session, frame.sequence), (self.numbered, code));
                self.note(format!(
                    "console sends {} #{} (seq {}){}",
                    code_name(code),
                    self.numbered,
                    frame.sequence,
                    if fresh { "" } else { ", again" }
                ));
            }
            let arrivals = self.fates(self.weather.drop_to_pack, false);
            self.to_pack.send(frame, meta, &arrivals, &mut self.order);
        }
    }

    /// An operator action; a few are followed by the world's bookkeeping.
    fn act(&mut self, action: Action) {
        if self.driver.quit {
            return;
        }
        self.note(format!("operator: {action:?}"));
        let armed = self.driver.console.armed();
        let was_arming = self.driver.console.arming.is_arming();
        let first = self.numbered + 1;
        match action {
            Action::Stop | Action::Quit => {
                if action == Action::Stop {
                    self.after_stop = true;
                }
                for c in self.commands.values_mut() {
                    c.live = false;
                }
            }
            Action::Disarm => {
                if let Some(c) = self.commands.get_mut(&(Command::Enable as u8)) {
                    c.live = false;
                }
            }
            Action::GripperOpen | Action::GripperClose if armed => {
                if let Some(g) = &self.profile.gripper {
                    let until = self.stream_time + gripper_time(&self.profile, g) + 2e-3;
                    let m = usize::from(g.motor) - 1;
                    self.may_move_until[m] = self.may_move_until[m].max(until);
                }
            }
            Action::SpindleToggle if armed => self.spindle_asked = true,
            _ => {}
        }
        self.driver.send_action(action, self.t);
        // The commands it issued just now.
        let fresh: Vec<u8> = self
            .driver
            .out
            .iter()
            .filter(|s| s.fresh)
            .filter_map(|s| if let Message::Command { code, .. } = s.frame.message { Some(code) } else { None })
            .collect();
        for code in fresh {
            self.commands.insert(
                code,
                Current { from: first, at: self.t, live: true, answered: false, accepted: false, told: false },
            );
            if code == Command::Enable as u8 && action == Action::Arm {
                // The operator armed anew: enables from here on are theirs.
                self.after_stop = false;
            }
        }
        // (However the console sends its enable: at once, or queued for the tick.)
        if action == Action::Arm && !was_arming && self.driver.console.arming.is_arming() {
            self.after_stop = false;
        }
        self.flush();
    }

    fn run_for(&mut self, us: Us) {
        let end = self.t + us;
        while self.t < end {
            self.t += MS / 2;
            if self.t % MS == MS / 2 {
                self.pack_period();
            } else if self.t >= self.stalled_until {
                self.console_tick();
            }
        }
    }

    fn pack_period(&mut self) {
        for f in self.to_pack.arrived(self.t, usize::MAX) {
            self.pack.receive(f.frame, f.extra, self.t);
            if let Some(meta) = self.pack.armed_by.take() {
                self.note(format!("pack ARMED by the enable #{}", meta.number));
                self.armed_ever = true;
                if meta.after_stop {
                    self.fail(
                        STOP,
                        format!(
                            "the pack took the enable #{} that the console sent after the operator's stop \
                             (and before reset and arm) and armed",
                            meta.number
                        ),
                    );
                }
            }
        }
        let before = self.pack.state;
        self.pack.step(self.t);
        if self.pack.state != before {
            self.note(format!("pack {before:?} -> {:?}", self.pack.state));
        }
        for frame in std::mem::take(&mut self.pack.out) {
            if let Message::Ack { sequence, command, reply } = frame.message {
                self.note(format!("pack acks {} seq {sequence}: {reply:?}", code_name(command)));
            }
            let arrivals = self.fates(self.weather.drop_to_console, true);
            self.to_console.send(frame, self.t, &arrivals, &mut self.order);
        }
    }

    fn console_tick(&mut self) {
        if self.driver.quit {
            // The operator starts the console again 100 ms after it quit.
            let quit_at = self.driver.last_tick;
            if self.t >= quit_at + 100 * MS {
                self.start_console();
            }
            return;
        }
        let t = self.t;
        for (arm, duration) in self.driver.solved_due(t) {
            for c in &self.profile.arms[arm].cables {
                let m = usize::from(c.motor) - 1;
                self.may_move_until[m] = self.may_move_until[m].max(self.stream_time) + duration + 2e-3;
            }
        }
        self.flush();
        for f in self.to_console.arrived(t, FRAMES_PER_TICK) {
            self.deliver(f.frame, f.extra);
        }
        let Some((dt, setpoint)) = self.driver.tick(t) else { return };
        if self.driver.lost {
            // A lost link ends every wait for an answer.
            for c in self.commands.values_mut() {
                c.live = false;
            }
        }
        self.flush();
        self.stream_time += dt;
        self.check_armed();
        self.check_setpoint(&setpoint);
    }

    fn deliver(&mut self, frame: Frame, sent_at: Us) {
        let said = self.driver.console.said;
        let session = frame.session;
        let Some(message) = self.driver.deliver(frame, self.t) else { return };
        // What the console said on it (an acknowledgement says one line at most).
        let console = &self.driver.console;
        let new_lines: Vec<String> = if console.said > said {
            console.log.back().map(|(_, m)| m.clone()).into_iter().collect()
        } else {
            Vec::new()
        };
        match message {
            Message::Telemetry(t) => {
                self.newest = Some((sent_at, t.state));
                if self.driver.console.armed() && !self.was_armed {
                    self.note("console armed".into());
                    let ok = self.commands.get(&(Command::Enable as u8)).is_some_and(|c| c.accepted);
                    if !ok {
                        self.fail(
                            ACKS,
                            "the console armed without an accepted acknowledgement of a frame of the \
                             operator's latest enable (an older enable's answer completed it)"
                                .into(),
                        );
                    }
                }
            }
            Message::Ack { sequence, command, reply } => {
                let frame = self.command_frames.get(&(session, sequence)).copied();
                let current = self.commands.get(&command).copied();
                let of_current = match (frame, current) {
                    (Some((number, _)), Some(c)) => number >= c.from,
                    _ => false,
                };
                self.note(format!(
                    "console takes the ack of {} seq {sequence}: {reply:?}{}",
                    code_name(command),
                    if of_current { "" } else { " (of an older command)" }
                ));
                let refusal_told = new_lines.iter().any(|m| m.contains("refused"));
                if let Some(c) = self.commands.get_mut(&command).filter(|_| refusal_told) {
                    c.told = true;
                }
                if let (true, Some(c)) = (of_current, current) {
                    let live = c.live && self.t - c.at < COMMAND_TIMEOUT;
                    // The first answer to the operator's latest command, a
                    // refusal: the operator must hear of it (on this answer, or
                    // already on an older copy's).
                    if live && !c.answered && reply != Reply::Accepted && !(refusal_told || c.told) {
                        self.fail(
                            ACKS,
                            format!(
                                "the pack refused the operator's {} ({reply:?}) and the console did not say so",
                                code_name(command)
                            ),
                        );
                    }
                    if let Some(c) = self.commands.get_mut(&command) {
                        c.answered = true;
                        c.accepted |= reply == Reply::Accepted;
                    }
                }
                // What an answer completes, it completes for its own command.
                // (An answer to an older copy of the same command may say so:
                // the pack did it.)
                for (text, code) in [("zero set", Command::SetZero), ("fault cleared", Command::ClearFault)] {
                    if new_lines.iter().any(|m| m.starts_with(text)) {
                        let ok = frame.is_some_and(|(_, c)| c == code as u8) && reply == Reply::Accepted;
                        if !ok {
                            self.fail(
                                ACKS,
                                format!(
                                    "the console said \"{text}\" on the ack of {} seq {sequence} ({reply:?}), \
                                     not on an accepted ack of a {} frame",
                                    code_name(command),
                                    code_name(code as u8)
                                ),
                            );
                        }
                    }
                }
            }
            Message::Welcome { .. } => self.note("console takes a welcome: new session".into()),
            _ => {}
        }
        self.was_armed = self.driver.console.armed();
    }

    /// Property 2, after every tick.
    fn check_armed(&mut self) {
        let armed = self.driver.console.armed();
        if armed != self.was_armed {
            self.note(format!("console {}", if armed { "armed" } else { "disarmed" }));
        }
        if !armed {
            // Nothing it asked for moves once it is disarmed.
            self.may_move_until = [f64::NEG_INFINITY; MOTORS];
            self.spindle_asked = false;
        }
        self.was_armed = armed;
        if !armed {
            return;
        }
        match self.newest {
            Some((_, PackState::Armed)) | None => {}
            Some((_, state)) => {
                self.fail(ARMED, format!("the console is armed on telemetry that says {state:?}"));
            }
        }
        match self.newest {
            None => self.fail(ARMED, "the console is armed without any telemetry".into()),
            Some((sent, _)) if self.t - sent > ARMED_LATENCY => self.fail(
                ARMED,
                format!(
                    "the console is still armed on telemetry {:.0} ms old (the pack is {:?})",
                    (self.t - sent) as f64 * 1e-3,
                    self.pack.state
                ),
            ),
            Some(_) => {}
        }
    }

    /// Properties 3 and 5, on every setpoint the console makes.
    fn check_setpoint(&mut self, s: &Setpoint) {
        if s.flags & MOTION_ENABLED == 0 {
            self.run.clear();
            return;
        }
        let now = self.stream_time;
        if self.run.is_empty() {
            // The pack holds at rest where it armed: the stream starts at rest.
            for k in (1..=80).rev() {
                self.run.push((now - k as f64 * 1e-3, s.positions));
            }
        }
        for (i, l) in self.limits.iter().enumerate() {
            let Some(l) = l else { continue };
            let p = f64::from(s.positions[i]);
            if p < l.low || p > l.high {
                self.fail(LIMITS, format!("motor {} at {p} counts, outside its travel [{}, {}]", i + 1, l.low, l.high));
            }
        }
        self.run.push((now, s.positions));
        let n = self.run.len();
        for window in [1usize, 10, 40] {
            if n < 2 * window + 1 {
                continue;
            }
            let (ti, pi) = self.run[n - 1 - 2 * window];
            let (tj, pj) = self.run[n - 1 - window];
            let (tl, pl) = self.run[n - 1];
            for (m, l) in self.limits.iter().enumerate() {
                let Some(l) = l else { continue };
                let (a, b, c) = (f64::from(pi[m]), f64::from(pj[m]), f64::from(pl[m]));
                if window == 1 {
                    // Speed: one count of rounding (half at each end).
                    let most = l.speed * (tl - tj) + 1.0 + 1e-9;
                    if (c - b).abs() > most {
                        self.fail(
                            LIMITS,
                            format!(
                                "motor {} moved {} counts in {:.1} ms, over its speed limit's {most:.1}",
                                m + 1,
                                c - b,
                                (tl - tj) * 1e3
                            ),
                        );
                    }
                }
                // Acceleration: the mean speeds over two adjacent windows differ
                // by at most the limit times the distance between their
                // centres, plus the rounding of their ends.
                let (va, vb) = ((b - a) / (tj - ti), (c - b) / (tl - tj));
                let most = l.accel * (tl - ti) / 2.0 + 1.0 / (tj - ti) + 1.0 / (tl - tj) + 1e-6;
                if (vb - va).abs() > most {
                    self.fail(
                        LIMITS,
                        format!(
                            "motor {} changed speed from {va:.0} to {vb:.0} counts/s over {:.1} ms, more than its \
                             acceleration limit allows ({most:.0} counts/s)",
                            m + 1,
                            (tl - ti) * 1e3
                        ),
                    );
                }
            }
        }
        if n > 200 {
            self.run.drain(..n - 100);
        }
        // Property 5.
        // A change since the setpoint before is asked for if a move was
        // under way at any time since then (a late tick covers up to 10 ms).
        let (since, before) = self.run[self.run.len() - 2];
        for (m, (&now_at, &was)) in s.positions.iter().zip(&before).enumerate() {
            if now_at != was {
                self.moved_ever = true;
                if since > self.may_move_until[m] {
                    self.fail(
                        UNASKED,
                        format!(
                            "motor {} moved from {} to {} counts with no jog, home or gripper move under way \
                             (the last one asked for it until {:.3} s of stream time, now {since:.3} to {now:.3})",
                            m + 1,
                            was,
                            now_at,
                            self.may_move_until[m]
                        ),
                    );
                }
            }
        }
        if s.spindle_rpm > 0 && !self.spindle_asked {
            self.fail(UNASKED, format!("the spindle runs at {} rpm and nobody started it since arming", s.spindle_rpm));
        }
    }

    /// A new console process: nothing of the old one's state, a new session.
    fn start_console(&mut self) {
        self.note("the operator starts the console again".into());
        self.consoles += 1;
        self.driver = Driver::new(self.profile.clone(), self.t);
        self.driver.solve_us = Us::from(self.weather.solve_ms) * MS;
        self.driver.resize(self.size.0, self.size.1);
        self.commands.clear();
        self.newest = None;
        self.run.clear();
        self.was_armed = false;
        self.may_move_until = [f64::NEG_INFINITY; MOTORS];
        self.spindle_asked = false;
    }

    fn restart_pack(&mut self, needs_zero: bool) {
        let generation = self.pack.generation + 1;
        self.note(format!("the pack restarts{}", if needs_zero { " (needs set zero)" } else { "" }));
        self.pack = Pack::new(&self.profile, self.driver.limits, generation, self.t, needs_zero, self.seed);
    }
}

/// The longest the gripper takes over its whole travel at the console's
/// planning share of its limits (a rest-to-rest trapezoid), s.
fn gripper_time(profile: &Profile, g: &tendon::profile::Gripper) -> f64 {
    let Some(m) = profile.motor(g.motor) else { return 0.0 };
    let d = (g.closed - g.open).abs();
    let (v, a) = (PLAN_SHARE * m.speed_limit, PLAN_SHARE * m.accel_limit);
    if d >= v * v / a { d / v + v / a } else { 2.0 * (d / a).sqrt() }
}

fn code_name(code: u8) -> &'static str {
    match tendon::link::protocol::command(code) {
        Some(Command::Enable) => "enable",
        Some(Command::Disable) => "disable",
        Some(Command::QuickStop) => "quick-stop",
        Some(Command::ClearFault) => "clear fault",
        Some(Command::SetZero) => "set zero",
        Some(Command::SetWatchdog) => "set watchdog",
        Some(Command::ResetStop) => "reset E-STOP",
        None => "an unknown command",
    }
}

// ---------------------------------------------------------------------------
// The transitions and the reference machine.

#[derive(Debug, Clone)]
enum Step {
    /// Simulated time passes, ms.
    Wait(u16),
    Act(Action),
    /// Several keys at one instant (a burst, a paste).
    Burst(Vec<Action>),
    Resize(u16, u16),
    Weather(Weather),
    /// The pack restarts: a new pack, idle, its motors at 0, no session; a
    /// DYNAMIXEL-like one refuses enable until set zero.
    RestartPack {
        needs_zero: bool,
    },
    /// A motor fault with a cause that lasts this long, ms.
    Fault {
        motor: u8,
        bit: u16,
        lasting_ms: u16,
    },
    /// The console's thread is late by this long, ms.
    Stall(u8),
}

#[derive(Debug, Clone)]
struct Init {
    weather: Weather,
    seed: u64,
    needs_zero: bool,
}

fn weather() -> impl Strategy<Value = Weather> {
    let drop = || prop_oneof![4 => Just(0u8), 3 => 0u8..=30, 1 => 0u8..=100];
    (drop(), drop(), prop_oneof![Just(0u8), 0u8..=20], prop_oneof![Just(0u32), 0u32..=5_000, 0u32..=30_000], 0u8..=20)
        .prop_map(|(drop_to_pack, drop_to_console, duplicate, delay, solve_ms)| Weather {
            drop_to_pack,
            drop_to_console,
            duplicate,
            delay,
            solve_ms,
        })
}

/// An operator's key, weighted by what the operator is about: after a stop,
/// mostly resetting it; disarmed, mostly arming; armed, mostly jogging.
fn action(operator: &Intent) -> BoxedStrategy<Action> {
    use Action::*;
    let reset = if operator.stopped { 10 } else { 1 };
    let arm = if operator.arming || operator.stopped { 2 } else { 10 };
    let jog = if operator.arming { 24 } else { 2 };
    let clear = if operator.faulted { 8 } else { 1 };
    let disarm = if operator.arming { 4 } else { 1 };
    prop_oneof![
        2 => Just(Stop),
        reset => Just(ResetStop),
        arm => Just(Arm),
        disarm => Just(Disarm),
        clear => Just(ClearFault),
        3 => Just(SetZero),
        2 => Just(Home),
        1 => Just(SelectLeft),
        1 => Just(SelectRight),
        1 => Just(StepLarger),
        jog => prop::sample::select(vec![JogXPlus, JogXMinus, JogYPlus, JogZMinus, RotXPlus, RotYMinus]),
        2 => Just(GripperOpen),
        2 => Just(GripperClose),
        1 => Just(SpindleToggle),
        1 => Just(Quit),
        1 => Just(Help),
    ]
    .boxed()
}

fn step(operator: &Intent) -> BoxedStrategy<Step> {
    prop_oneof![
        10 => (1u16..=120).prop_map(Step::Wait),
        2 => (120u16..=700).prop_map(Step::Wait),
        12 => action(operator).prop_map(Step::Act),
        2 => prop::collection::vec(action(operator), 2..6).prop_map(Step::Burst),
        // A hand on the command keys: arming, disarming and stopping at once.
        1 => prop::collection::vec(
            prop::sample::select(vec![Action::Arm, Action::Disarm, Action::Stop, Action::ResetStop, Action::ClearFault]),
            2..6
        )
        .prop_map(Step::Burst),
        1 => (prop_oneof![Just(200u16), 20u16..=200], prop_oneof![Just(60u16), 8u16..=60])
            .prop_map(|(w, h)| Step::Resize(w, h)),
        3 => weather().prop_map(Step::Weather),
        1 => any::<bool>().prop_map(|needs_zero| Step::RestartPack { needs_zero }),
        1 => (
            1u8..=19,
            prop::sample::select(vec![errors::OVER_CURRENT, errors::FOLLOWING, errors::ENCODER, errors::BUS]),
            0u16..=2000
        )
            .prop_map(|(motor, bit, lasting_ms)| Step::Fault { motor, bit, lasting_ms }),
        1 => (2u8..=40).prop_map(Step::Stall),
    ]
    .boxed()
}

struct Operator;

/// What the operator believes and is about: it only weights the next key.
/// Every transition is allowed in every state (the console must cope with
/// any key at any time), so there are no preconditions.
#[derive(Debug, Clone)]
struct Intent {
    init: Init,
    stopped: bool,
    arming: bool,
    faulted: bool,
}

impl Intent {
    fn press(&mut self, action: Action) {
        match action {
            Action::Stop | Action::Quit => {
                self.stopped = action == Action::Stop;
                self.arming = false;
            }
            Action::ResetStop => self.stopped = false,
            Action::Arm => self.arming = true,
            Action::Disarm => self.arming = false,
            Action::ClearFault => self.faulted = false,
            _ => {}
        }
    }
}

impl ReferenceStateMachine for Operator {
    type State = Intent;
    /// A step and the seed of the link's fates during it: a step's fates do
    /// not change when shrinking removes another step.
    type Transition = (Step, u64);

    fn init_state() -> BoxedStrategy<Intent> {
        (weather(), any::<u64>(), prop::bool::weighted(0.2))
            .prop_map(|(weather, seed, needs_zero)| Intent {
                init: Init { weather, seed, needs_zero },
                stopped: false,
                arming: false,
                faulted: false,
            })
            .boxed()
    }

    fn transitions(operator: &Intent) -> BoxedStrategy<(Step, u64)> {
        (step(operator), any::<u64>()).boxed()
    }

    fn apply(mut operator: Intent, (step, _): &(Step, u64)) -> Intent {
        match step {
            Step::Act(a) => operator.press(*a),
            Step::Burst(actions) => actions.iter().for_each(|a| operator.press(*a)),
            Step::RestartPack { .. } => operator.arming = false,
            Step::Fault { .. } => {
                operator.arming = false;
                operator.faulted = true;
            }
            _ => {}
        }
        operator
    }
}

/// The machine checking the properties in `CHECKS`.
struct Machine<const CHECKS: u8>;

impl<const CHECKS: u8> StateMachineTest for Machine<CHECKS> {
    type SystemUnderTest = World;
    type Reference = Operator;

    fn init_test(operator: &Intent) -> World {
        let mut world = World::new(CHECKS, &operator.init);
        // The console starts: its first ticks say hello and open a session.
        world.run_for(20 * MS);
        world
    }

    fn apply(mut world: World, _: &Intent, (step, seed): (Step, u64)) -> World {
        world.rng = Rng(seed ^ world.seed);
        match step {
            Step::Wait(ms) => world.run_for(Us::from(ms) * MS),
            Step::Act(action) => {
                world.act(action);
                world.run_for(MS);
            }
            Step::Burst(actions) => {
                for a in actions {
                    world.act(a);
                }
                world.run_for(MS);
            }
            Step::Resize(w, h) => {
                world.note(format!("terminal resized to {w}x{h}"));
                world.size = (w, h);
                world.driver.resize(w, h);
            }
            Step::Weather(w) => {
                world.note(format!("link now {w:?}"));
                world.weather = w;
                world.driver.solve_us = Us::from(w.solve_ms) * MS;
            }
            Step::RestartPack { needs_zero } => world.restart_pack(needs_zero),
            Step::Fault { motor, bit, lasting_ms } => {
                world.note(format!("motor {motor} faults ({bit:#x}) for {lasting_ms} ms"));
                let until = world.t + Us::from(lasting_ms) * MS;
                world.pack.inject(usize::from(motor) - 1, bit, until);
            }
            Step::Stall(ms) => {
                world.note(format!("the console's thread stalls {ms} ms"));
                world.stalled_until = world.t + Us::from(ms) * MS;
                world.run_for(Us::from(ms) * MS + MS);
            }
        }
        world
    }

    fn teardown(world: World, _: Intent) {
        if std::env::var_os("MODEL_STATS").is_some() {
            eprintln!(
                "case: {:.2} s simulated, armed {}, moved {}, frames {}, pack generation {}, consoles {}",
                world.t as f64 * 1e-6,
                world.armed_ever,
                world.moved_ever,
                world.numbered,
                world.pack.generation,
                world.consoles
            );
            if std::env::var_os("MODEL_STATS_LOG").is_some() {
                for (t, m) in &world.driver.console.log {
                    eprintln!("    log {t:.3} {m}");
                }
            }
        }
    }

    fn check_invariants(world: &World, _: &Intent) {
        // Every property is checked as it happens, at each tick and frame
        // (`World::fail`), which is at least after every step.
        let _ = world;
    }
}

fn config() -> Config {
    let mut config = Config::default();
    if std::env::var_os("PROPTEST_CASES").is_none() {
        config.cases = CASES;
    }
    if std::env::var_os("PROPTEST_RNG_SEED").is_none() {
        config.rng_seed = RngSeed::Fixed(SEED);
    }
    // A failing case shrinks for a while, not for ever.
    config.max_shrink_iters = 4096;
    // Each run is the same cases, from the fixed seed: none are saved to
    // re-run first (the shortest failing histories are the tests below).
    config.failure_persistence = None;
    config
}

prop_state_machine! {
    #![proptest_config(config())]

    #[test]
    fn after_a_stop_nothing_arms_until_reset_and_arm(sequential 5..STEPS => Machine<STOP>);

    #[test]
    fn the_console_is_armed_only_while_the_pack_is(sequential 5..STEPS => Machine<ARMED>);

    #[test]
    fn every_setpoint_is_within_the_limits(sequential 5..STEPS => Machine<LIMITS>);

    #[test]
    fn every_ack_completes_its_own_command(sequential 5..STEPS => Machine<ACKS>);

    #[test]
    fn nothing_moves_that_no_command_asked_for(sequential 5..STEPS => Machine<UNASKED>);
}

/// The harness itself, on a clear link: the console arms the model pack, a jog
/// moves its motors, a stop brings it through stopping to idle, and every
/// property holds throughout. (So that the properties cannot pass only
/// because nothing ever armed or moved.)
#[test]
fn on_a_clear_link_the_console_arms_the_model_pack_and_moves_it() {
    let init = Init { weather: Weather::CLEAR, seed: 1, needs_zero: false };
    let mut world = World::new(STOP | ARMED | LIMITS | ACKS | UNASKED, &init);
    world.run_for(20 * MS);
    assert!(world.driver.session.id().is_some(), "a session opened");
    assert_eq!(world.pack.session, world.driver.session.id());
    world.act(Action::Arm);
    world.run_for(20 * MS);
    assert_eq!(world.pack.state, PackState::Armed);
    assert!(world.driver.console.armed(), "{:?}", world.driver.console.log);
    world.act(Action::StepLarger);
    world.act(Action::JogZMinus);
    world.run_for(300 * MS);
    assert!(world.moved_ever, "the jog moved the commanded motors");
    let moved = world.pack.motors.iter().take(9).map(|m| m.position.abs()).fold(0.0, f64::max);
    assert!(moved > 100.0, "the pack's left-arm motors followed the jog: {moved} counts at most");
    // Stopped mid-move: the pack brakes (stopping), then idles.
    world.act(Action::Stop);
    world.run_for(2 * MS);
    assert_eq!(world.pack.state, PackState::Stopping);
    world.run_for(300 * MS);
    assert_eq!(world.pack.state, PackState::Idle);
    assert!(!world.driver.console.armed() && world.driver.console.estop());
    // A stop then reset and arm: the pack arms again.
    world.act(Action::ResetStop);
    world.act(Action::Arm);
    world.run_for(20 * MS);
    assert_eq!(world.pack.state, PackState::Armed);
    assert!(world.driver.console.armed());
    // A lasting fault: stopping, then fault; clear fault is refused while its
    // cause lasts, then accepted.
    let until = world.t + 500 * MS;
    world.pack.inject(3, errors::OVER_CURRENT, until);
    world.run_for(300 * MS);
    assert_eq!(world.pack.state, PackState::Fault);
    assert!(!world.driver.console.armed());
    world.act(Action::ClearFault);
    world.run_for(20 * MS);
    assert_eq!(world.pack.state, PackState::Fault);
    let (_, last) = world.driver.console.log.back().expect("a message");
    assert!(last.contains("refused clear fault"), "{last}");
    world.run_for(200 * MS);
    world.act(Action::ClearFault);
    world.run_for(20 * MS);
    assert_eq!(world.pack.state, PackState::Idle, "{:?}", world.driver.console.log);
    assert!(world.driver.console.log.iter().any(|(_, m)| m.starts_with("fault cleared")));
}

// ---------------------------------------------------------------------------
// The shortest failing histories the properties found on the main branch of
// issue 22 (its findings 1, 2 and 6), replayed as they were shrunk, and one
// made by hand. Each fails on that branch and passes once the console is right.

/// One history, checked for the properties in `C`.
fn replay<const C: u8>(init: Init, steps: Vec<(Step, u64)>) {
    let operator = Intent { init, stopped: false, arming: false, faulted: false };
    <Machine<C> as StateMachineTest>::test_sequential(Config::default(), operator, steps, None);
}

fn wait(ms: u16) -> (Step, u64) {
    (Step::Wait(ms), 0)
}

fn act(action: Action) -> (Step, u64) {
    (Step::Act(action), 0)
}

fn link(drop_to_pack: u8, drop_to_console: u8) -> (Step, u64) {
    (Step::Weather(Weather { drop_to_pack, drop_to_console, ..Weather::CLEAR }), 0)
}

/// Finding 1: the enable is lost, the operator stops (the quick-stop meets an
/// idle pack: nothing to stop), and the console's resend of the enable 50 ms
/// later arms the pack.
#[test]
fn a_stop_cancels_the_enable_not_yet_acknowledged() {
    let init = Init { weather: Weather::CLEAR, seed: 1, needs_zero: false };
    replay::<STOP>(init, vec![link(100, 0), act(Action::Arm), link(0, 0), act(Action::Stop), wait(120)]);
}

/// Finding 1 as the property shrank it: a confirmation cancelled by the reset
/// key, then arm and stop in one burst, 22 % of frames to the pack lost.
#[test]
fn a_stop_cancels_the_enable_shrunk() {
    let weather = Weather { drop_to_pack: 22, ..Weather::CLEAR };
    let init = Init { weather, seed: 4302211334212349855, needs_zero: false };
    replay::<STOP>(
        init,
        vec![
            wait(1),
            wait(1),
            act(Action::SetZero),
            act(Action::ResetStop),
            (Step::Burst(vec![Action::Arm, Action::Stop]), 15322679102134879902),
            (Step::Wait(120), 414328496764613588),
        ],
    );
}

/// Finding 2 as the property shrank it: arm, disarm, arm in one burst; the
/// first enable's acknowledgement (the second's is lost, 7 % of frames to the
/// console) arms the console for the third.
#[test]
fn an_old_enable_acknowledgement_does_not_arm_a_new_one_shrunk() {
    let weather = Weather { drop_to_console: 7, ..Weather::CLEAR };
    let init = Init { weather, seed: 9770800295076092513, needs_zero: false };
    replay::<ACKS>(
        init,
        vec![(Step::Burst(vec![Action::Arm, Action::Disarm, Action::Arm]), 7433619328616005439), wait(1)],
    );
}

/// Finding 6 as the property shrank it: the gripper reversed mid-ramp starts
/// a ramp from rest while its cable moves at 3000 counts/s.
#[test]
fn reversing_the_gripper_keeps_the_acceleration_limit_shrunk() {
    let init = Init { weather: Weather::CLEAR, seed: 0, needs_zero: false };
    replay::<LIMITS>(
        init,
        vec![act(Action::Arm), act(Action::GripperClose), wait(54), wait(7), act(Action::GripperOpen)],
    );
}

/// Finding 2, by hand: the pack's answers take 30 ms. Arm (the pack arms),
/// disarm, a motor faults, arm again before the console has heard of any of
/// it: the pack refuses the second enable (not in this state), and the
/// console, which took the first enable's late answer for the second's, must
/// still tell the operator of the refusal, and must not have armed on it.
#[test]
fn the_refusal_of_the_current_enable_is_told() {
    let init = Init { weather: Weather::CLEAR, seed: 3, needs_zero: false };
    let mut world = World::new(0, &init);
    world.run_for(20 * MS);
    world.fixed_delay = Some(30 * MS);
    world.act(Action::Arm);
    world.run_for(2 * MS);
    assert_eq!(world.pack.state, PackState::Armed);
    world.act(Action::Disarm);
    world.run_for(MS);
    let until = world.t + 10_000 * MS;
    world.pack.inject(0, errors::ENCODER, until);
    world.run_for(3 * MS);
    assert_eq!(world.pack.state, PackState::Fault);
    world.act(Action::Arm);
    let mut armed = false;
    for _ in 0..100 {
        world.run_for(MS);
        armed |= world.driver.console.armed();
    }
    let log: Vec<&str> = world.driver.console.log.iter().map(|(_, m)| m.as_str()).collect();
    assert!(
        log.iter().any(|m| m.starts_with("the pack refused arm")),
        "the pack refused the enable and the console did not say so: {log:#?}"
    );
    assert!(!armed, "the console armed on the first enable's answer: {log:#?}");
}
