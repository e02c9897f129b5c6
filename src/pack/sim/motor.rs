//! One simulated closed-loop axis: a reference that moves towards the target
//! under speed and acceleration limits, an actual position that follows the
//! reference with a first-order lag, an encoder that quantises it (with a little
//! noise), and current and temperature that follow the motion.
//!
//! Sign convention: positive is towards increasing counts, for velocity and for
//! current (the drive's torque).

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
    /// Where a closing gripper meets its object; `None` for a cable axis.
    pub contact: Option<Contact>,
    /// The winding's over-temperature: present above the limit, gone once it
    /// has cooled below the reset level (degrees C).
    pub temperature_limit: f64,
    pub temperature_reset: f64,
    /// The cold winding's temperature, degrees C, and the continuous current
    /// (mA) at which the winding settles at its limit.
    pub ambient: f64,
    pub rated_current: f64,
}

/// A gripper's object.
#[derive(Debug, Clone, Copy)]
pub struct Contact {
    /// Where the closing jaws meet it, counts.
    pub at: i32,
    /// +1 when closing raises the count, -1 when it lowers it.
    pub closing: f64,
}

impl Contact {
    /// `position` (counts, the loop's frame) kept short of the object.
    fn stop(&self, position: f64, offset: f64) -> f64 {
        let at = f64::from(self.at) + offset;
        if self.closing > 0.0 { position.min(at) } else { position.max(at) }
    }

    /// Whether the loop's reference lies beyond the object, so the jaws push on it.
    fn pushed(&self, reference: f64, offset: f64) -> bool {
        self.closing * (reference - (f64::from(self.at) + offset)) > 1.0
    }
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
    /// Over-temperature latched between the limit and the reset level.
    hot: bool,
    /// An injected fault still present (its error bits), and a stuck encoder.
    pub cause: u16,
    pub stuck_at: Option<i32>,
    noise: XorShift,
}

/// The winding's thermal time constant, s.
const COOLING: f64 = 60.0;
/// The drive's current limit, and the gripper's push on its object, mA.
const MAX_CURRENT: f64 = 5000.0;
const PUSH: f64 = 1500.0;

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
            temperature: model.ambient,
            hot: false,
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

    /// Decelerate to rest at the acceleration limit, if enabled.
    pub fn quick_stop(&mut self) {
        if self.state == MotorState::Enabled {
            self.state = MotorState::QuickStop;
        }
    }

    /// In fault: no torque, like disabled, until cleared.
    pub fn fault(&mut self) {
        self.state = MotorState::Fault;
        self.reference_speed = 0.0;
    }

    /// Whether any fault bit is latched.
    pub fn faulted(&self) -> bool {
        self.errors & errors::FAULTS != 0
    }

    /// The fault causes present now: the injected ones, and a hot winding.
    pub fn causes(&self) -> u16 {
        self.cause | if self.hot { errors::OVER_TEMPERATURE } else { 0 }
    }

    /// The winding's temperature, degrees C.
    pub fn temperature(&self) -> f64 {
        self.temperature
    }

    /// Heat (or cool) the winding to `degrees` at once: an injected overheating.
    pub fn heat_to(&mut self, degrees: f64) {
        self.temperature = degrees;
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
        let torque = matches!(self.state, MotorState::Enabled | MotorState::QuickStop);
        let before = self.actual;
        if torque {
            // The loop: first-order lag towards the reference.
            let next = self.actual + (self.reference - self.actual) * (1.0 - (-dt / m.lag).exp());
            // A gripper closing on its object stops there and pushes.
            self.actual = m.contact.map_or(next, |c| c.stop(next, self.offset));
        }
        let speed = (self.actual - before) / dt;
        let accel = (speed - self.speed) / dt;
        self.speed = speed;
        // The torque accelerates the load and overcomes friction: both signed.
        self.current_ma = match m.contact {
            _ if !torque => 0.0,
            Some(c) if c.pushed(self.reference, self.offset) => c.closing * PUSH,
            _ => (m.ma_per_accel * accel + m.ma_per_speed * speed).clamp(-MAX_CURRENT, MAX_CURRENT),
        };
        // Heating goes as the current squared: at the rated continuous current
        // (2.5 A in the shipped profile, half the drive's peak) the winding
        // settles at its over-temperature limit. A gripper holding its object
        // (1.5 A) settles at 45 degC; only a long run near the peak overheats.
        let rated = (m.rated_current / 1000.0).max(f64::MIN_POSITIVE);
        let heating = (m.temperature_limit - m.ambient) / (COOLING * rated * rated);
        let amps = self.current_ma / 1000.0;
        self.temperature += (heating * amps * amps - (self.temperature - m.ambient) / COOLING) * dt;
        if self.temperature > m.temperature_limit {
            self.hot = true;
        } else if self.temperature < m.temperature_reset {
            self.hot = false;
        }

        let following = (self.reference - self.actual).abs();
        if self.state == MotorState::Enabled && m.contact.is_none() && following > m.following_limit {
            self.errors |= errors::FOLLOWING;
        }
        self.errors |= self.causes();
        if self.faulted() {
            match self.state {
                // A moving motor brakes first: stopping dead would be a jolt.
                MotorState::Enabled => self.state = MotorState::QuickStop,
                MotorState::QuickStop if self.at_rest() => self.fault(),
                MotorState::Disabled | MotorState::Ready => self.fault(),
                MotorState::QuickStop | MotorState::Fault => {}
            }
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
        if self.causes() != 0 {
            return false;
        }
        self.errors = 0;
        self.state = MotorState::Disabled;
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// 1000 counts/s, 10,000 counts/s^2 (full speed in 0.1 s), no noise.
    fn model(contact: Option<Contact>) -> AxisModel {
        AxisModel {
            travel: [-100_000, 100_000],
            max_speed: 1000.0,
            max_accel: 10_000.0,
            lag: 0.005,
            following_limit: 500.0,
            noise: 0.0,
            ma_per_accel: 0.1,
            ma_per_speed: 0.1,
            contact,
            temperature_limit: 80.0,
            temperature_reset: 70.0,
            ambient: 25.0,
            rated_current: 2500.0,
        }
    }

    fn enabled(contact: Option<Contact>) -> Axis {
        let mut axis = Axis::new(model(contact), 1);
        axis.enable();
        axis
    }

    #[test]
    fn a_fault_at_speed_brakes_at_the_limit_before_the_motor_faults() {
        let mut axis = enabled(None);
        axis.set_target(50_000);
        for _ in 0..500 {
            axis.step(0.001);
        }
        assert!((axis.report().velocity - 1000).abs() <= 1);
        axis.cause = errors::OVER_CURRENT;
        let mut speeds = vec![axis.speed];
        while axis.state != MotorState::Fault && speeds.len() < 1000 {
            axis.step(0.001);
            assert!(matches!(axis.state, MotorState::QuickStop | MotorState::Fault), "{:?}", axis.state);
            speeds.push(axis.speed);
        }
        // 1000 counts/s at 10,000 counts/s^2: 0.1 s at least.
        assert!(speeds.len() > 100, "at rest after {} ms", speeds.len());
        for w in speeds.windows(2) {
            assert!(w[1] <= w[0] + 1e-9 && w[0] - w[1] <= 10_000.0 * 0.001 + 1e-9, "{w:?}");
        }
        assert!(axis.at_rest());
    }

    #[test]
    fn a_gripper_closing_towards_fewer_counts_stops_at_its_object_and_pushes_that_way() {
        let mut axis = enabled(Some(Contact { at: -300, closing: -1.0 }));
        axis.set_target(-1000);
        for _ in 0..2000 {
            axis.step(0.001);
        }
        assert_eq!(axis.position(), -300);
        assert_eq!(axis.report().current_ma, -1500);
        // Opening leaves the object: no push, and back where it started.
        axis.set_target(0);
        for _ in 0..2000 {
            axis.step(0.001);
        }
        assert_eq!((axis.position(), axis.report().current_ma), (0, 0));
    }

    #[test]
    fn over_temperature_is_present_above_the_limit_until_cooled_below_the_reset() {
        let mut axis = Axis::new(model(None), 1);
        for (degrees, present) in
            [(79.0, false), (81.0, true), (75.0, true), (71.0, true), (69.0, false), (75.0, false)]
        {
            axis.heat_to(degrees);
            axis.step(0.001);
            assert_eq!(axis.causes() & errors::OVER_TEMPERATURE != 0, present, "at {degrees} degC");
        }
    }

    #[test]
    fn a_gripper_holding_its_object_settles_well_below_the_limit() {
        // Rated 2.5 A continuous at the 80 degC limit, the rise goes as the
        // current squared: holding at 1.5 A, 55 K x (1.5 / 2.5)^2 over 25 degC.
        let mut axis = enabled(Some(Contact { at: 300, closing: 1.0 }));
        axis.set_target(1000);
        // Ten thermal time constants.
        for _ in 0..600_000 {
            axis.step(0.001);
        }
        assert_eq!(axis.report().current_ma, 1500);
        approx::assert_relative_eq!(axis.temperature(), 25.0 + 55.0 * (1.5f64 / 2.5).powi(2), epsilon = 0.05);
        assert_eq!(axis.errors, 0);
    }
}
