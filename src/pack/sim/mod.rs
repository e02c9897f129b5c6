//! The simulated motors: 19 closed-loop axes (`motor`) and a spindle that
//! ramps, behind the pack's `Bus`. What `tendon mock` and the tests drive.

pub mod motor;

use super::bus::Bus;
use crate::link::limits::Limits;
use crate::link::protocol::{MOTORS, MotorReport, MotorState, errors};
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

/// A winding's over-temperature limit and the level below which it counts as
/// cooled, degrees C.
pub const TEMPERATURE_LIMIT: f64 = crate::link::protocol::OVER_TEMPERATURE_DEGC;
pub const TEMPERATURE_RESET: f64 = 70.0;
/// Where an injected over-temperature leaves the winding, degrees C.
pub const OVERHEATED: f64 = 85.0;

#[derive(Debug, Clone)]
pub struct PackConfig {
    pub axes: [AxisModel; MOTORS],
    pub spindle_max_rpm: f64,
    /// The spindle's ramp up and down, rpm/s.
    pub spindle_accel: f64,
    /// The profile's limits in the wire's units, which the pack enforces and
    /// its welcome names.
    pub limits: Limits,
}

impl PackConfig {
    /// Axes from the profile's motor map: travel, speed and acceleration exactly
    /// the profile's (the console plans within 97% of them), a 5 ms loop, a
    /// following limit and the windings' rating and cold temperature from the
    /// profile's `[drives]`, 1 count of encoder noise.
    pub fn from_profile(profile: &Profile) -> Self {
        let limits = Limits::from_profile(profile);
        let drives = profile.drives;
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
                    ambient: drives.ambient_degc,
                    rated_current: drives.continuous_current_ma,
                };
            };
            let per_mm = m.counts_per_mm().abs();
            let contact = profile.gripper.as_ref().filter(|g| g.motor == id).map(|g| Contact {
                // The object sits 80% of the way from open to closed.
                at: m.counts(g.open + 0.8 * (g.closed - g.open)) as i32,
                closing: (m.counts(g.closed) - m.counts(g.open)).signum() as f64,
            });
            AxisModel {
                // In the wire's units, rounded towards zero: the travel the pack enforces.
                travel: limits.motors[i].travel,
                max_speed: m.speed_limit * per_mm,
                max_accel: m.accel_limit * per_mm,
                lag: 0.005,
                following_limit: drives.following_error_mm * per_mm,
                noise: 1.0,
                ma_per_accel: 0.02 * 1000.0 / per_mm.max(1.0),
                ma_per_speed: 20.0 / per_mm.max(1.0),
                contact,
                temperature_limit: TEMPERATURE_LIMIT,
                temperature_reset: TEMPERATURE_RESET,
                ambient: drives.ambient_degc,
                rated_current: drives.continuous_current_ma,
            }
        });
        let (spindle_max_rpm, spindle_accel) =
            profile.spindle.as_ref().map_or((0.0, 0.0), |s| (s.max_rpm, s.accel_rpm_s));
        PackConfig { axes, spindle_max_rpm, spindle_accel, limits }
    }
}

/// The simulated motors and spindle.
#[derive(Debug, Clone)]
pub struct SimBus {
    pub axes: Vec<Axis>,
    spindle_max_rpm: f64,
    spindle_accel: f64,
    spindle_rpm: f64,
    spindle_target: f64,
    /// The simulation's own clock, s: it steps in whole control periods.
    now: f64,
}

/// The simulation's control period, s.
const STEP: f64 = 0.001;

impl SimBus {
    pub fn new(config: &PackConfig) -> Self {
        let axes = config.axes.iter().enumerate().map(|(i, m)| Axis::new(*m, i as u64 + 1)).collect();
        SimBus {
            axes,
            spindle_max_rpm: config.spindle_max_rpm,
            spindle_accel: config.spindle_accel,
            spindle_rpm: 0.0,
            spindle_target: 0.0,
            now: 0.0,
        }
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
}

impl Bus for SimBus {
    /// Advance in whole steps of 1 ms, as a drive's control loop runs (a
    /// remainder waits for the next call): a fraction of a step would make the
    /// speed and current, which are differences over a step, noise.
    fn step(&mut self, now: f64) {
        while self.now + STEP <= now + 1e-9 {
            self.now += STEP;
            for a in &mut self.axes {
                a.step(STEP);
            }
            let ramp = self.spindle_accel * STEP;
            self.spindle_rpm += (self.spindle_target - self.spindle_rpm).clamp(-ramp, ramp);
        }
    }

    fn not_ready(&self) -> Option<String> {
        None
    }

    fn enable(&mut self) {
        self.axes.iter_mut().for_each(|a| {
            a.state = MotorState::Ready;
            a.enable();
        });
    }

    fn set_targets(&mut self, targets: &[i32; MOTORS]) {
        for (axis, &target) in self.axes.iter_mut().zip(targets) {
            axis.set_target(target);
        }
    }

    fn hold(&mut self) {
        self.axes.iter_mut().for_each(Axis::hold);
    }

    fn quick_stop(&mut self) {
        self.axes.iter_mut().for_each(Axis::quick_stop);
        self.spindle_target = 0.0;
    }

    fn release(&mut self) {
        for a in &mut self.axes {
            if a.faulted() {
                a.fault();
            } else {
                a.disable();
            }
        }
        self.spindle_target = 0.0;
    }

    fn flag(&mut self, bits: u16) {
        self.axes.iter_mut().for_each(|a| a.errors |= bits);
    }

    fn faulted(&self) -> bool {
        self.axes.iter().any(Axis::faulted)
    }

    fn cause_present(&self) -> bool {
        self.axes.iter().any(|a| a.causes() != 0)
    }

    fn clear(&mut self) -> bool {
        // Every axis tries, whatever the others do.
        let mut all = true;
        for a in &mut self.axes {
            all &= a.clear();
        }
        all
    }

    fn set_zero(&mut self) -> bool {
        self.axes.iter_mut().for_each(Axis::set_zero);
        true
    }

    fn at_rest(&self) -> bool {
        self.axes.iter().all(Axis::at_rest)
    }

    fn set_spindle(&mut self, rpm: f64) {
        self.spindle_target = rpm.clamp(0.0, self.spindle_max_rpm);
    }

    fn spindle_rpm(&self) -> f64 {
        self.spindle_rpm
    }

    fn reports(&mut self) -> [MotorReport; MOTORS] {
        std::array::from_fn(|i| self.axes[i].report())
    }
}
