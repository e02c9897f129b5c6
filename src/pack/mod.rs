//! The actuation pack: the link's far end. Its state machine, watchdog and
//! limits are what docs/protocol.md asks of a pack; the motors are behind a
//! `Bus` (`bus`): simulated (`sim`, what `tendon mock` runs) or DYNAMIXEL
//! servos (`dynamixel`).
//!
//! Pure logic driven by explicit time (seconds): a transport feeds it frames and
//! calls `step` at its control rate, so tests run it faster than real time.

pub mod bus;
pub mod dynamixel;
pub mod serve;
pub mod sim;

pub use bus::Bus;
pub use sim::{OVERHEATED, PackConfig, SimBus, TEMPERATURE_LIMIT, TEMPERATURE_RESET, XorShift};

use crate::link::auth::{Key, Signer};
use crate::link::limits::Limits;
use crate::link::protocol::{
    Command, ESTOP_LATCHED, Frame, MOTION_ENABLED, Message, PACK_ESTOP, PackState, Reply, Setpoint, Telemetry, command,
    decode, errors,
};
use crate::link::session::{Admitted, ConsoleSession, PackSession, PackView, Peer};
use crate::link::stats::LinkStats;

/// The default watchdog, s (docs/protocol.md).
pub const DEFAULT_WATCHDOG: f64 = 0.1;
/// The least time *stopping* lasts, s: one control step, so that telemetry shows it.
const LEAST_STOP: f64 = 0.001;
/// The control period, s.
const STEP: f64 = 0.001;
/// A stop no telemetry frame has shown yet lasts at most this long more, s
/// (a pack stepped without telemetry, in tests, still ends its stops).
const UNSEEN_STOP: f64 = 0.01;

#[derive(Debug, Clone)]
pub struct Pack<B: Bus = SimBus> {
    /// The motors.
    pub bus: B,
    pub state: PackState,
    /// The E-STOP is latched (a setpoint said the console's is): nothing arms
    /// until a reset stop command, whatever console asks.
    pub estop: bool,
    /// The spindle's top speed, rpm: faster setpoints are held to it.
    spindle_max_rpm: f64,
    watchdog: f64,
    /// The last setpoint or heartbeat taken (the watchdog's clock).
    last_feed: f64,
    /// The sequence of the last setpoint applied in this session (0: none).
    last_setpoint: u64,
    /// When the present stop began (pack time, s), and the control steps since.
    stop_began: f64,
    stop_steps: u32,
    /// A telemetry frame has shown the present stop.
    stop_shown: bool,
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

impl Pack<SimBus> {
    /// A pack of simulated motors.
    pub fn new(config: PackConfig) -> Self {
        Pack::with_bus(SimBus::new(&config), &config.limits)
    }

    /// Inject a fault on motor `index` (0-based): see `SimBus::inject`.
    pub fn inject(&mut self, index: usize, bits: u16) {
        self.bus.inject(index, bits);
    }

    /// The injected cause on motor `index` has gone: see `SimBus::remove_cause`.
    pub fn remove_cause(&mut self, index: usize) {
        self.bus.remove_cause(index);
    }

    /// The encoder of motor `index` stops counting: see `SimBus::stick_encoder`.
    pub fn stick_encoder(&mut self, index: usize) {
        self.bus.stick_encoder(index);
    }
}

impl<B: Bus> Pack<B> {
    /// A pack driving `bus`, enforcing `limits` (and naming them in its welcome).
    pub fn with_bus(bus: B, limits: &Limits) -> Self {
        Pack {
            bus,
            state: PackState::Idle,
            estop: false,
            spindle_max_rpm: f64::from(limits.spindle_max_rpm),
            watchdog: DEFAULT_WATCHDOG,
            last_feed: 0.0,
            last_setpoint: 0,
            stop_began: 0.0,
            stop_steps: 0,
            stop_shown: false,
            signer: Signer::unauthenticated(),
            session: PackSession::default(),
            limits: limits.digest(),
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
        if console.admit(welcome, &mut LinkStats::default()).is_err() {
            return false;
        }
        // The console's first frame of the session opens it at the pack.
        let Some(heartbeat) = console.frame(Message::Heartbeat { time_us: 0 }) else { return false };
        self.handle(heartbeat, from, now);
        self.session.id() == console.id()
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
    /// session and newer (docs/protocol.md, "Sessions"); the reply, if any,
    /// which goes back to `from`: a welcome to a hello, an acknowledgement to
    /// a command.
    pub fn handle(&mut self, frame: Frame, from: Peer, now: f64) -> Option<Frame> {
        let view = PackView {
            armed: self.state == PackState::Armed,
            quiet_after: self.watchdog,
            unauthenticated: self.signer.is_unauthenticated(),
        };
        let frame = match self.session.admit(frame, from, now, view, &mut self.stats) {
            Ok(Admitted::Take(frame)) => frame,
            Ok(Admitted::Opened(frame)) => {
                // A new session: nothing of the last one's is "applied" in it.
                self.last_setpoint = 0;
                frame
            }
            Ok(Admitted::Hello { nonce, session, sequence }) => {
                self.stats.sent += 1;
                return Some(Frame { session, sequence, message: Message::Welcome { nonce, limits: self.limits } });
            }
            Err(error) => {
                self.stats.count_error(error);
                return None;
            }
        };
        match frame.message {
            Message::Setpoint(s) => {
                self.last_feed = now;
                if s.flags & ESTOP_LATCHED != 0 && !self.estop {
                    // The console's E-STOP, known here too: a console that
                    // restarts, or a copy of an enable still on its way, cannot
                    // arm the pack until the stop is reset.
                    tracing::info!("pack: E-STOP latched by the console");
                    self.estop = true;
                    self.quick_stop(now);
                }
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
            self.bus.hold();
        } else {
            self.bus.set_targets(&s.positions);
        }
        self.bus.set_spindle(f64::from(s.spindle_rpm).min(self.spindle_max_rpm));
        self.last_setpoint = sequence;
    }

    fn command(&mut self, command: Command, argument: u16, now: f64) -> Reply {
        match command {
            Command::Enable if self.estop => Reply::StopLatched,
            Command::Enable => match self.state {
                PackState::Idle => {
                    if let Some(why) = self.bus.not_ready() {
                        tracing::warn!("pack: arming refused: {why}");
                        return Reply::NotInThisState;
                    }
                    if self.bus.needs_zero() {
                        return Reply::NotZeroed;
                    }
                    self.bus.enable();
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
                if self.bus.cause_present() || !self.bus.clear() {
                    return Reply::FaultCausePresent;
                }
                self.state = PackState::Idle;
                Reply::Accepted
            }
            Command::SetZero => {
                if self.state != PackState::Idle {
                    return Reply::NotInThisState;
                }
                if !self.bus.set_zero() {
                    return Reply::NotInThisState;
                }
                Reply::Accepted
            }
            Command::ResetStop => {
                self.estop = false;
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
        self.bus.quick_stop();
        if self.state == PackState::Armed {
            self.state = PackState::Stopping;
            self.stop_began = now.max(self.now);
            self.stop_steps = 0;
            self.stop_shown = false;
        }
    }

    /// The stop is over when every motor is at rest, and it has lasted a whole
    /// control step and `LEAST_STOP` (a stop begun at rest still shows).
    fn stopped(&self) -> bool {
        let long = self.stop_steps >= 1 && self.now - self.stop_began >= LEAST_STOP - 1e-9;
        // Shown in a telemetry frame: several steps may pass between two.
        let seen = self.stop_shown || self.now - self.stop_began >= UNSEEN_STOP - 1e-9;
        long && seen && self.bus.at_rest()
    }

    /// Torque off: a motor with a fault latched goes to *fault*, the others
    /// *disabled*; the pack to *fault* if any has one, else *idle*.
    fn release(&mut self) {
        let faulted = self.bus.faulted();
        self.bus.release();
        self.state = if faulted { PackState::Fault } else { PackState::Idle };
    }

    /// Advance the simulation to `now` in whole steps of 1 ms, as a drive's
    /// control loop runs (a remainder waits for the next call): a fraction
    /// of a step would make the speed and current, which are differences
    /// over a step, noise.
    pub fn step(&mut self, now: f64) {
        while self.now + STEP <= now + 1e-9 {
            self.now += STEP;
            self.tick();
        }
    }

    fn tick(&mut self) {
        if self.state == PackState::Armed && self.now - self.last_feed > self.watchdog {
            tracing::debug!(now = self.now, "mock pack: watchdog expired");
            self.bus.flag(errors::WATCHDOG);
            self.quick_stop(self.now);
        }
        self.bus.step(self.now);
        // One motor's fault stops them all.
        let faulted = self.bus.faulted();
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
    }

    /// The telemetry frame for now.
    pub fn telemetry(&mut self) -> Frame {
        self.stop_shown |= self.state == PackState::Stopping;
        let motors = self.bus.reports();
        let telemetry = Telemetry {
            time_us: (self.now * 1e6) as u64,
            last_setpoint: self.last_setpoint,
            state: self.state,
            flags: if self.estop { PACK_ESTOP } else { 0 },
            spindle_rpm: self.bus.spindle_rpm().round().clamp(0.0, f64::from(u16::MAX)) as u16,
            refused: u32::try_from(self.stats.error_total()).unwrap_or(u32::MAX),
            motors,
        };
        self.frame(Message::Telemetry(Box::new(telemetry)))
    }

    fn frame(&mut self, message: Message) -> Frame {
        self.stats.sent += 1;
        self.session.frame(message)
    }

    pub fn watchdog(&self) -> f64 {
        self.watchdog
    }

    pub fn spindle_rpm(&self) -> f64 {
        self.bus.spindle_rpm()
    }

    /// Torque off at once: the pack is exiting.
    pub fn shut_down(&mut self) {
        self.bus.shut_down();
        self.state = PackState::Idle;
    }
}
