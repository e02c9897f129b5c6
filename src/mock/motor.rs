//! One simulated closed-loop axis: a reference that moves towards the target
//! under speed and acceleration limits, an actual position that follows the
//! reference with a first-order lag, an encoder that quantises it (with a little
//! noise), and current and temperature that follow the motion.

use super::XorShift;
use crate::link::protocol::{MotorReport, MotorState, errors};

/// The axis's fixed properties, in encoder counts and seconds.
#[derive(Debug, Clone, Copy)]
pub struct AxisModel {
    /// Allowed targets, counts.
    pub travel: [i32; 2],
    pub max_speed: f64,
    pub max_accel: f64,
    /// Time constant of the position loop, s.
    pub lag: f64,
    /// A following error beyond this many counts is a fault.
    pub following_limit: f64,
    /// Encoder noise, counts (peak).
    pub noise: f64,
    /// Current per count/s^2 of acceleration and per count/s of speed, mA.
    pub ma_per_accel: f64,
    pub ma_per_speed: f64,
    /// Where a closing gripper meets its object, counts; `None` for a cable axis.
    pub contact: Option<i32>,
}

#[derive(Debug, Clone)]
pub struct Axis {
    pub model: AxisModel,
    pub state: MotorState,
    pub errors: u16,
    pub target: i32,
    /// Holding (a setpoint without the motion bit): the rest point is latched.
    holding: bool,
    /// The trajectory the loop follows (counts, counts/s).
    reference: f64,
    reference_speed: f64,
    /// Where the axis really is (counts), and its speed.
    actual: f64,
    speed: f64,
    /// Subtracted from `actual` to give the reported position (set zero).
    offset: f64,
    current_ma: f64,
    temperature: f64,
    /// An injected fault still present (its error bits), and a stuck encoder.
    pub cause: u16,
    pub stuck_at: Option<i32>,
    noise: XorShift,
}

/// Ambient temperature, degrees C.
const AMBIENT: f64 = 25.0;

impl Axis {
    pub fn new(model: AxisModel, seed: u64) -> Self {
        Axis {
            model,
            state: MotorState::Disabled,
            errors: 0,
            target: 0,
            holding: false,
            reference: 0.0,
            reference_speed: 0.0,
            actual: 0.0,
            speed: 0.0,
            offset: 0.0,
            current_ma: 0.0,
            temperature: AMBIENT,
            cause: 0,
            stuck_at: None,
            noise: XorShift::new(seed),
        }
    }

    /// The measured position, in counts as the encoder reports it.
    pub fn position(&self) -> i32 {
        self.stuck_at.unwrap_or_else(|| (self.actual - self.offset).round() as i32)
    }

    /// Take a new target; one outside travel is refused and flagged.
    pub fn set_target(&mut self, target: i32) {
        self.holding = false;
        if (self.model.travel[0]..=self.model.travel[1]).contains(&target) {
            self.target = target;
            self.errors &= !errors::SETPOINT_OUT_OF_RANGE;
        } else {
            self.errors |= errors::SETPOINT_OUT_OF_RANGE;
        }
    }

    /// Enable: hold where it is.
    pub fn enable(&mut self) {
        self.state = MotorState::Enabled;
        self.holding = false;
        self.target = self.position();
        self.reference = self.actual;
        self.reference_speed = 0.0;
    }

    /// Hold: the target becomes where the axis can come to rest, braking at
    /// its acceleration limit if it is moving.
    pub fn hold(&mut self) {
        // Latched: each further hold would move the rest point on by a tick.
        if self.state == MotorState::Enabled && !self.holding {
            self.holding = true;
            let v = self.reference_speed;
            let stop = self.reference + v * v.abs() / (2.0 * self.model.max_accel.max(f64::MIN_POSITIVE));
            self.target = (stop - self.offset).round().clamp(f64::from(i32::MIN), f64::from(i32::MAX)) as i32;
        }
    }

    pub fn disable(&mut self) {
        self.state = MotorState::Disabled;
        self.reference_speed = 0.0;
    }

    pub fn set_zero(&mut self) {
        self.offset = self.actual;
        self.target = 0;
    }

    pub fn at_rest(&self) -> bool {
        self.reference_speed == 0.0 && self.speed.abs() < 1.0
    }

    /// Advance by `dt` seconds.
    pub fn step(&mut self, dt: f64) {
        let m = self.model;
        match self.state {
            MotorState::Enabled => self.plan(f64::from(self.target) + self.offset, dt),
            MotorState::QuickStop => self.brake(dt),
            // Without torque the axis stays where it is (the cables hold it).
            _ => self.reference_speed = 0.0,
        }
        let before = self.actual;
        if matches!(self.state, MotorState::Enabled | MotorState::QuickStop) {
            // The loop: first-order lag towards the reference.
            let mut next = self.actual + (self.reference - self.actual) * (1.0 - (-dt / m.lag).exp());
            if let Some(contact) = m.contact {
                // A gripper closing on its object stops there and pushes.
                next = next.min(f64::from(contact) + self.offset);
            }
            self.actual = next;
        }
        let speed = (self.actual - before) / dt;
        let accel = (speed - self.speed) / dt;
        self.speed = speed;
        let pushing = m.contact.is_some_and(|c| self.reference > f64::from(c) + self.offset + 1.0);
        self.current_ma =
            if pushing { 1500.0 } else { (m.ma_per_accel * accel.abs() + m.ma_per_speed * speed.abs()).min(5000.0) };
        // Heating with current squared, cooling towards ambient (time constant 60 s).
        let heating = (self.current_ma / 1000.0).powi(2) * 0.5;
        self.temperature += (heating - (self.temperature - AMBIENT) / 60.0) * dt;

        let following = (self.reference - self.actual).abs();
        if self.state == MotorState::Enabled && m.contact.is_none() && following > m.following_limit {
            self.errors |= errors::FOLLOWING;
        }
        self.errors |= self.cause;
        // A quick-stopping axis brakes to rest before it is in fault (below).
        if self.errors & errors::FAULTS != 0 && !matches!(self.state, MotorState::Fault | MotorState::QuickStop) {
            self.state = if self.state == MotorState::Enabled { MotorState::QuickStop } else { MotorState::Fault };
        }
        if self.state == MotorState::QuickStop && self.errors & errors::FAULTS != 0 && self.at_rest() {
            self.state = MotorState::Fault;
        }
    }

    /// Move the reference towards `goal` at no more than the speed and
    /// acceleration limits, arriving at rest.
    fn plan(&mut self, goal: f64, dt: f64) {
        let m = self.model;
        let distance = goal - self.reference;
        // The fastest speed from which the axis can still stop at the goal.
        let stopping = (2.0 * m.max_accel * distance.abs()).sqrt();
        let wanted = distance.signum() * stopping.min(m.max_speed);
        let change = (wanted - self.reference_speed).clamp(-m.max_accel * dt, m.max_accel * dt);
        self.reference_speed += change;
        let step = self.reference_speed * dt;
        if step.abs() >= distance.abs() {
            self.reference = goal;
            self.reference_speed = 0.0;
        } else {
            self.reference += step;
        }
    }

    /// Quick-stop: decelerate the reference at the acceleration limit to rest.
    fn brake(&mut self, dt: f64) {
        let v = self.reference_speed;
        let slower = (v.abs() - self.model.max_accel * dt).max(0.0) * v.signum();
        self.reference += slower * dt;
        self.reference_speed = slower;
    }

    /// The motor's record for telemetry, with the encoder's noise.
    pub fn report(&mut self) -> MotorReport {
        let noise = (self.next_noise() * self.model.noise).round() as i32;
        let position = if self.stuck_at.is_some() { self.position() } else { self.position().saturating_add(noise) };
        MotorReport {
            position,
            velocity: self.speed.round().clamp(f64::from(i32::MIN), f64::from(i32::MAX)) as i32,
            current_ma: self.current_ma.round() as i16,
            temperature_decidegrees: (self.temperature * 10.0).round() as i16,
            state: self.state,
            errors: self.errors,
        }
    }

    /// Uniform in [-1, 1), deterministic per axis.
    fn next_noise(&mut self) -> f64 {
        2.0 * self.noise.uniform() - 1.0
    }

    /// Clear the error bits whose cause has gone; whether any fault remains.
    pub fn clear(&mut self) -> bool {
        if self.cause != 0 {
            return false;
        }
        self.errors = 0;
        self.state = MotorState::Disabled;
        true
    }
}
