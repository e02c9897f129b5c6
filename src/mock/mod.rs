//! The mock actuation pack: a simulation of the real one that speaks the same
//! protocol through the same codec, with the state machine, watchdog and limits
//! that docs/protocol.md asks of a pack, and faults to inject on request.
//!
//! Pure logic driven by explicit time (seconds): a transport feeds it frames and
//! calls `step` at its control rate, so tests run it faster than real time.

pub mod motor;
pub mod serve;

use crate::link::auth::{Key, Signer};
use crate::link::limits::Limits;
use crate::link::protocol::{
    Command, Frame, MOTION_ENABLED, MOTORS, Message, MotorState, PackState, Reply, Setpoint, Telemetry, command,
    decode, errors,
};
use crate::link::session::{Admitted, ConsoleSession, PackSession, PackView, Peer};
use crate::link::stats::LinkStats;
use crate::profile::Profile;
use motor::{Axis, AxisModel};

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

#[derive(Debug, Clone)]
pub struct PackConfig {
    pub axes: [AxisModel; MOTORS],
    pub spindle_max_rpm: f64,
    /// rpm per second.
    pub spindle_ramp: f64,
    /// The profile's limits in the wire's units, which the pack's welcome
    /// names: the drives' own (`axes`) have headroom beyond them.
    pub limits: Limits,
}

impl PackConfig {
    /// Axes from the profile's motor map: travel and speed from its limits (the
    /// drive itself may run 50% faster than the console is allowed to ask, and
    /// ramp 50% harder than the profile's acceleration), a 5 ms loop, a following
    /// limit of 2 mm of cable, 1 count of encoder noise.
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
                };
            };
            let per_mm = m.counts_per_mm().abs();
            let (a, b) = (m.counts(m.travel[0]), m.counts(m.travel[1]));
            let travel = [a.min(b) as i32, a.max(b) as i32];
            let max_speed = 1.5 * m.speed_limit * per_mm;
            let contact = profile.gripper.as_ref().filter(|g| g.motor == id).map(|g| {
                // The object sits 80% of the way from open to closed.
                m.counts(g.open + 0.8 * (g.closed - g.open)) as i32
            });
            AxisModel {
                travel,
                max_speed,
                max_accel: 1.5 * m.accel_limit * per_mm,
                lag: 0.005,
                following_limit: 2.0 * per_mm,
                noise: 1.0,
                ma_per_accel: 0.02 * 1000.0 / per_mm.max(1.0),
                ma_per_speed: 20.0 / per_mm.max(1.0),
                contact,
            }
        });
        let spindle_max_rpm = profile.spindle.as_ref().map_or(0.0, |s| s.max_rpm);
        PackConfig { axes, spindle_max_rpm, spindle_ramp: spindle_max_rpm / 2.0, limits: Limits::from_profile(profile) }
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
    /// The last setpoint or heartbeat taken (the watchdog's clock).
    last_feed: f64,
    /// The sequence of the last setpoint applied in this session (0: none).
    last_setpoint: u64,
    signer: Signer,
    session: PackSession,
    /// The digest of the limits the pack enforces, for its welcome.
    limits: [u8; 8],
    now: f64,
    pub stats: LinkStats,
    /// Deaf and dumb, as behind a cut cable: what it is sent never arrives and
    /// it sends nothing (its watchdog runs on). For tests of a lost link.
    pub muted: bool,
}

impl Pack {
    pub fn new(config: PackConfig) -> Self {
        let limits = config.limits.digest();
        let axes = config.axes.iter().enumerate().map(|(i, m)| Axis::new(*m, i as u64 + 1)).collect();
        Pack {
            config,
            axes,
            state: PackState::Idle,
            spindle_rpm: 0.0,
            spindle_target: 0.0,
            watchdog: DEFAULT_WATCHDOG,
            last_feed: 0.0,
            last_setpoint: 0,
            signer: Signer::unauthenticated(),
            session: PackSession::default(),
            limits,
            now: 0.0,
            stats: LinkStats::default(),
            muted: false,
        }
    }

    /// The pack signs and checks with this key (the all-zero key by default:
    /// unauthenticated, loopback and serial only).
    pub fn with_key(mut self, key: &Key) -> Self {
        self.signer = Signer::new(key);
        self
    }

    pub fn signer(&self) -> &Signer {
        &self.signer
    }

    /// Where the pack's frames go: the session's console, once a hello started one.
    pub fn peer(&self) -> Option<Peer> {
        self.session.peer()
    }

    /// Start a session with a console that talks to this pack without a wire
    /// (the tests' rigs, the benches): its hello, the pack's welcome. Whether
    /// the pack welcomed it.
    pub fn welcome(&mut self, console: &mut ConsoleSession, from: Peer, now: f64) -> bool {
        let hello = console.hello();
        let Some(welcome) = self.handle(hello, from, now) else { return false };
        console.admit(welcome, &mut LinkStats::default()).is_ok()
    }

    /// One datagram or serial frame from `from` at time `now`; the reply, if any.
    pub fn receive(&mut self, bytes: &[u8], from: Peer, now: f64) -> Option<Frame> {
        match decode(bytes, &self.signer) {
            Ok(frame) => self.handle(frame, from, now),
            Err(error) => {
                self.stats.count_error(error);
                None
            }
        }
    }

    /// A signed frame from `from`: taken only if it is the console's, of the
    /// session and newer (docs/protocol.md, "Sessions"); the reply, if any:
    /// a welcome to a hello, an acknowledgement to a command.
    pub fn handle(&mut self, frame: Frame, from: Peer, now: f64) -> Option<Frame> {
        let view = PackView {
            armed: self.state == PackState::Armed,
            quiet_after: self.watchdog,
            unauthenticated: self.signer.is_unauthenticated(),
        };
        let frame = match self.session.admit(frame, from, now, view, &mut self.stats) {
            Ok(Admitted::Take(frame)) => frame,
            Ok(Admitted::Hello { nonce }) => {
                // A new session: nothing of the last one's is "applied" in it.
                self.last_setpoint = 0;
                return Some(self.frame(Message::Welcome { nonce, limits: self.limits }));
            }
            Err(error) => {
                self.stats.count_error(error);
                return None;
            }
        };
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
            Message::Hello { .. } | Message::Telemetry(_) | Message::Ack { .. } | Message::Welcome { .. } => None,
        }
    }

    fn apply(&mut self, s: &Setpoint, sequence: u64) {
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
                self.axes.iter_mut().filter(|a| a.state != MotorState::Fault).for_each(Axis::disable);
                if self.state != PackState::Fault {
                    self.state = PackState::Idle;
                }
                self.spindle_target = 0.0;
                Reply::Accepted
            }
            Command::QuickStop => {
                self.quick_stop();
                Reply::Accepted
            }
            Command::ClearFault => {
                if self.state != PackState::Fault {
                    return Reply::Accepted;
                }
                // Every axis must clear; none clears while a cause remains.
                if self.axes.iter().any(|a| a.cause != 0) {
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

    fn quick_stop(&mut self) {
        for a in &mut self.axes {
            if a.state == MotorState::Enabled {
                a.state = MotorState::QuickStop;
            }
        }
        self.spindle_target = 0.0;
        if self.state == PackState::Armed {
            self.state = PackState::Stopping;
        }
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
            self.quick_stop();
        }
        for a in &mut self.axes {
            a.step(dt);
        }
        let faulted = self.axes.iter().any(|a| a.errors & errors::FAULTS != 0);
        if faulted && self.state == PackState::Armed {
            self.quick_stop();
        }
        if self.state == PackState::Stopping && self.axes.iter().all(Axis::at_rest) {
            for a in &mut self.axes {
                if a.errors & errors::FAULTS != 0 {
                    a.state = MotorState::Fault;
                } else if a.state != MotorState::Fault {
                    a.disable();
                }
            }
            self.state = if faulted { PackState::Fault } else { PackState::Idle };
        }
        if self.state == PackState::Idle && faulted {
            self.state = PackState::Fault;
        }
        let target = if self.state == PackState::Armed { self.spindle_target } else { 0.0 };
        let ramp = self.config.spindle_ramp * dt;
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
            refused: u32::try_from(self.stats.error_total()).unwrap_or(u32::MAX),
            motors,
        };
        self.frame(Message::Telemetry(Box::new(telemetry)))
    }

    fn frame(&mut self, message: Message) -> Frame {
        self.stats.sent += 1;
        self.session.frame(message)
    }

    /// Inject a fault on motor `index` (0-based): its error `bits` persist until `remove_cause`.
    pub fn inject(&mut self, index: usize, bits: u16) {
        if let Some(a) = self.axes.get_mut(index) {
            a.cause |= bits & errors::FAULTS;
        }
    }

    /// The injected cause on motor `index` has gone (the fault stays until cleared).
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
