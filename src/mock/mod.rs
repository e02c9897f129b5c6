//! The mock actuation pack: a simulation of the real one that speaks the same
//! protocol through the same codec, with the state machine, watchdog and limits
//! that docs/protocol.md asks of a pack, and faults to inject on request.
//!
//! Pure logic driven by explicit time (seconds): a transport feeds it frames and
//! calls `step` at its control rate, so tests run it faster than real time.

pub mod motor;
pub mod serve;

use crate::link::protocol::{
    Command, Frame, MOTION_ENABLED, MOTORS, Message, MotorState, PackState, Reply, Setpoint, Telemetry, command,
    decode, errors,
};
use crate::link::sequence::SequenceFilter;
use crate::link::stats::LinkStats;
use crate::profile::Profile;
use motor::{Axis, AxisModel, Contact};

/// A small deterministic random source (xorshift64): the simulation's noise and
/// impairments repeat run to run for a given seed.
#[derive(Debug, Clone, Copy)]
pub struct XorShift(u64);

impl XorShift {
    pub fn new(seed: u64) -> Self {
        XorShift(seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1)
    }

    /// Uniform in [0, 1).
    pub fn uniform(&mut self) -> f64 {
        let mut x = self.0;
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        self.0 = x;
        (x >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// The default watchdog, s (docs/protocol.md).
pub const DEFAULT_WATCHDOG: f64 = 0.1;
/// A winding's over-temperature limit and the level below which it counts as
/// cooled, degrees C.
pub const TEMPERATURE_LIMIT: f64 = 80.0;
pub const TEMPERATURE_RESET: f64 = 70.0;
/// Where an injected over-temperature leaves the winding, degrees C.
pub const OVERHEATED: f64 = 85.0;
/// The least time *stopping* lasts, s: one control step, so that telemetry shows it.
const LEAST_STOP: f64 = 0.001;

#[derive(Debug, Clone)]
pub struct PackConfig {
    pub axes: [AxisModel; MOTORS],
    pub spindle_max_rpm: f64,
    /// The spindle's ramp up and down, rpm/s.
    pub spindle_accel: f64,
}

impl PackConfig {
    /// Axes from the profile's motor map: travel, speed and acceleration exactly
    /// the profile's (the console plans within 97% of them), a 5 ms loop, a
    /// following limit of 2 mm of cable, 1 count of encoder noise.
    pub fn from_profile(profile: &Profile) -> Self {
        let axes = std::array::from_fn(|i| {
            let id = (i + 1) as u8;
            let Some(m) = profile.motor(id) else {
                return AxisModel {
                    travel: [0, 0],
                    max_speed: 0.0,
                    max_accel: 0.0,
                    lag: 0.005,
                    following_limit: 1.0,
                    noise: 0.0,
                    ma_per_accel: 0.0,
                    ma_per_speed: 0.0,
                    contact: None,
                    temperature_limit: TEMPERATURE_LIMIT,
                    temperature_reset: TEMPERATURE_RESET,
                };
            };
            let per_mm = m.counts_per_mm().abs();
            let (a, b) = (m.counts(m.travel[0]), m.counts(m.travel[1]));
            let travel = [a.min(b) as i32, a.max(b) as i32];
            let contact = profile.gripper.as_ref().filter(|g| g.motor == id).map(|g| Contact {
                // The object sits 80% of the way from open to closed.
                at: m.counts(g.open + 0.8 * (g.closed - g.open)) as i32,
                closing: (m.counts(g.closed) - m.counts(g.open)).signum() as f64,
            });
            AxisModel {
                travel,
                max_speed: m.speed_limit * per_mm,
                max_accel: m.accel_limit * per_mm,
                lag: 0.005,
                following_limit: 2.0 * per_mm,
                noise: 1.0,
                ma_per_accel: 0.02 * 1000.0 / per_mm.max(1.0),
                ma_per_speed: 20.0 / per_mm.max(1.0),
                contact,
                temperature_limit: TEMPERATURE_LIMIT,
                temperature_reset: TEMPERATURE_RESET,
            }
        });
        let (spindle_max_rpm, spindle_accel) =
            profile.spindle.as_ref().map_or((0.0, 0.0), |s| (s.max_rpm, s.accel_rpm_s));
        PackConfig { axes, spindle_max_rpm, spindle_accel }
    }
}

#[derive(Debug, Clone)]
pub struct Pack {
    config: PackConfig,
    pub axes: Vec<Axis>,
    pub state: PackState,
    spindle_rpm: f64,
    spindle_target: f64,
    watchdog: f64,
    /// The last setpoint or heartbeat (the watchdog), and the last frame taken.
    last_feed: f64,
    last_heard: f64,
    last_setpoint: u32,
    /// When the present stop began (pack time, s), and the control steps since.
    stop_began: f64,
    stop_steps: u32,
    from_console: SequenceFilter,
    sent: u32,
    now: f64,
    pub stats: LinkStats,
    /// Deaf and dumb, as behind a cut cable: what it is sent never arrives and
    /// it sends nothing (its watchdog runs on). For tests of a lost link.
    pub muted: bool,
}

impl Pack {
    pub fn new(config: PackConfig) -> Self {
        let axes = config.axes.iter().enumerate().map(|(i, m)| Axis::new(*m, i as u64 + 1)).collect();
        Pack {
            config,
            axes,
            state: PackState::Idle,
            spindle_rpm: 0.0,
            spindle_target: 0.0,
            watchdog: DEFAULT_WATCHDOG,
            last_feed: 0.0,
            last_heard: 0.0,
            last_setpoint: 0,
            stop_began: 0.0,
            stop_steps: 0,
            from_console: SequenceFilter::default(),
            sent: 0,
            now: 0.0,
            stats: LinkStats::default(),
            muted: false,
        }
    }

    /// One datagram or serial frame from the console, at time `now`; the reply, if any.
    pub fn receive(&mut self, bytes: &[u8], now: f64) -> Option<Frame> {
        match decode(bytes) {
            Ok(frame) => self.handle(frame, now),
            Err(error) => {
                self.stats.count_error(error);
                None
            }
        }
    }

    /// A decoded frame from the console; the acknowledgement of a command.
    pub fn handle(&mut self, frame: Frame, now: f64) -> Option<Frame> {
        // A pack's own messages coming back are not for it: dropped before they
        // can move the sequence on.
        if matches!(frame.message, Message::Telemetry(_) | Message::Ack { .. }) {
            self.stats.count_error(crate::link::protocol::FrameError::UnknownType);
            return None;
        }
        // After a silence longer than the watchdog, the console may have restarted.
        if now - self.last_heard > self.watchdog {
            self.from_console.reset();
        }
        if !self.from_console.take(frame.sequence, &mut self.stats) {
            return None;
        }
        self.last_heard = now;
        match frame.message {
            Message::Setpoint(s) => {
                self.last_feed = now;
                self.apply(&s, frame.sequence);
                None
            }
            Message::Heartbeat { .. } => {
                self.last_feed = now;
                None
            }
            Message::Command { code, argument } => {
                let reply = match command(code) {
                    Some(c) => self.command(c, argument, now),
                    None => Reply::UnknownCommand,
                };
                Some(self.frame(Message::Ack { sequence: frame.sequence, command: code, reply }))
            }
            Message::Telemetry(_) | Message::Ack { .. } => None,
        }
    }

    fn apply(&mut self, s: &Setpoint, sequence: u32) {
        if self.state != PackState::Armed {
            return;
        }
        if s.flags & MOTION_ENABLED == 0 {
            // Hold where you are.
            for axis in &mut self.axes {
                axis.hold();
            }
        } else {
            for (axis, &target) in self.axes.iter_mut().zip(&s.positions) {
                axis.set_target(target);
            }
        }
        self.spindle_target = f64::from(s.spindle_rpm).min(self.config.spindle_max_rpm);
        self.last_setpoint = sequence;
    }

    fn command(&mut self, command: Command, argument: u16, now: f64) -> Reply {
        match command {
            Command::Enable => match self.state {
                PackState::Idle => {
                    self.axes.iter_mut().for_each(|a| {
                        a.state = MotorState::Ready;
                        a.enable();
                    });
                    self.state = PackState::Armed;
                    // Arming starts the watchdog's clock.
                    self.last_feed = now;
                    Reply::Accepted
                }
                PackState::Armed => Reply::Accepted,
                PackState::Stopping | PackState::Fault => Reply::NotInThisState,
            },
            Command::Disable => {
                // A latched fault survives a disable, even one that cuts its stop short.
                self.release();
                self.spindle_target = 0.0;
                Reply::Accepted
            }
            Command::QuickStop => {
                self.quick_stop(now);
                Reply::Accepted
            }
            Command::ClearFault => {
                if self.state != PackState::Fault {
                    return Reply::Accepted;
                }
                // Every axis must clear; none clears while a cause remains.
                if self.axes.iter().any(|a| a.causes() != 0) {
                    return Reply::FaultCausePresent;
                }
                self.axes.iter_mut().for_each(|a| {
                    a.clear();
                });
                self.state = PackState::Idle;
                Reply::Accepted
            }
            Command::SetZero => {
                if self.state != PackState::Idle {
                    return Reply::NotInThisState;
                }
                self.axes.iter_mut().for_each(Axis::set_zero);
                Reply::Accepted
            }
            Command::SetWatchdog => {
                if !(10..=1000).contains(&argument) {
                    return Reply::ArgumentOutOfRange;
                }
                self.watchdog = f64::from(argument) / 1000.0;
                Reply::Accepted
            }
        }
    }

    /// Every enabled motor brakes at its acceleration limit; an armed pack is
    /// *stopping* from `now` until all are at rest.
    fn quick_stop(&mut self, now: f64) {
        self.axes.iter_mut().for_each(Axis::quick_stop);
        self.spindle_target = 0.0;
        if self.state == PackState::Armed {
            self.state = PackState::Stopping;
            self.stop_began = now.max(self.now);
            self.stop_steps = 0;
        }
    }

    /// The stop is over when every motor is at rest, and it has lasted a whole
    /// control step and `LEAST_STOP` (a stop begun at rest still shows).
    fn stopped(&self) -> bool {
        self.stop_steps >= 1 && self.now - self.stop_began >= LEAST_STOP - 1e-9 && self.axes.iter().all(Axis::at_rest)
    }

    /// Torque off: a motor with a fault latched goes to *fault*, the others
    /// *disabled*; the pack to *fault* if any has one, else *idle*.
    fn release(&mut self) {
        let faulted = self.axes.iter().any(Axis::faulted);
        for a in &mut self.axes {
            if a.faulted() {
                a.fault();
            } else {
                a.disable();
            }
        }
        self.state = if faulted { PackState::Fault } else { PackState::Idle };
    }

    /// Advance the simulation to `now`, in steps of at most 1 ms.
    pub fn step(&mut self, now: f64) {
        while self.now < now {
            let dt = (now - self.now).min(0.001);
            self.now += dt;
            self.tick(dt);
        }
    }

    fn tick(&mut self, dt: f64) {
        if self.state == PackState::Armed && self.now - self.last_feed > self.watchdog {
            tracing::debug!(now = self.now, "mock pack: watchdog expired");
            self.axes.iter_mut().for_each(|a| a.errors |= errors::WATCHDOG);
            self.quick_stop(self.now);
        }
        for a in &mut self.axes {
            a.step(dt);
        }
        // One motor's fault stops them all.
        let faulted = self.axes.iter().any(Axis::faulted);
        if faulted && self.state == PackState::Armed {
            self.quick_stop(self.now);
        }
        if self.state == PackState::Stopping {
            if self.stopped() {
                self.release();
            } else {
                self.stop_steps += 1;
            }
        }
        // A cause that arises while idle.
        if self.state == PackState::Idle && faulted {
            self.state = PackState::Fault;
        }
        let target = if self.state == PackState::Armed { self.spindle_target } else { 0.0 };
        let ramp = self.config.spindle_accel * dt;
        self.spindle_rpm += (target - self.spindle_rpm).clamp(-ramp, ramp);
    }

    /// The telemetry frame for now.
    pub fn telemetry(&mut self) -> Frame {
        let motors = std::array::from_fn(|i| self.axes[i].report());
        let telemetry = Telemetry {
            time_us: (self.now * 1e6) as u64,
            last_setpoint: self.last_setpoint,
            state: self.state,
            spindle_rpm: self.spindle_rpm.round() as u16,
            motors,
        };
        self.frame(Message::Telemetry(Box::new(telemetry)))
    }

    fn frame(&mut self, message: Message) -> Frame {
        self.sent = self.sent.wrapping_add(1);
        self.stats.sent += 1;
        Frame { sequence: self.sent, message }
    }

    /// Inject a fault on motor `index` (0-based). Over-temperature heats the
    /// winding to `OVERHEATED`: the cause lasts until it has cooled below the
    /// reset level. Every other bit persists until `remove_cause`.
    pub fn inject(&mut self, index: usize, bits: u16) {
        if let Some(a) = self.axes.get_mut(index) {
            if bits & errors::OVER_TEMPERATURE != 0 {
                a.heat_to(OVERHEATED);
            }
            a.cause |= bits & errors::FAULTS & !errors::OVER_TEMPERATURE;
        }
    }

    /// The injected cause on motor `index` has gone (the fault stays until
    /// cleared); a hot winding still has to cool.
    pub fn remove_cause(&mut self, index: usize) {
        if let Some(a) = self.axes.get_mut(index) {
            a.cause = 0;
            a.stuck_at = None;
        }
    }

    /// The encoder of motor `index` stops counting: it reports one position, and
    /// the drive flags an encoder fault until the cause is removed.
    pub fn stick_encoder(&mut self, index: usize) {
        if let Some(a) = self.axes.get_mut(index) {
            a.stuck_at = Some(a.position());
            a.cause |= errors::ENCODER;
        }
    }

    pub fn watchdog(&self) -> f64 {
        self.watchdog
    }

    pub fn spindle_rpm(&self) -> f64 {
        self.spindle_rpm
    }
}
