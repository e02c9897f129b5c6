//! The pure side of driving DYNAMIXEL servos: which servo is which motor, with
//! what settings; what a cycle's read block says; hardware errors as the
//! protocol's error bits; setpoints interpolated between the console's
//! frames; a multi-turn count recovered after a reboot.

use crate::dynamixel::models::Model;
use crate::dynamixel::table::hardware_error;
use crate::link::limits::Limits;
use crate::link::protocol::{MOTORS, errors};
use crate::profile::Profile;

/// The block read from every servo every cycle: Moving (address 122) to
/// Present Temperature (146), 25 bytes.
pub const READ_FROM: u16 = 122;
pub const READ_LENGTH: u16 = 25;

/// One winch (or the gripper) as the pack drives it.
#[derive(Debug, Clone, PartialEq)]
pub struct Winch {
    /// The motor's place in the wire's arrays (motor id - 1).
    pub index: usize,
    pub id: u8,
    pub model: &'static Model,
    /// Allowed targets, wire counts.
    pub travel: [i32; 2],
    /// A following error beyond this many counts is a fault (not the gripper's:
    /// closed on its object it is held off its goal on purpose).
    pub following_limit: Option<f64>,
    /// Profile Velocity and Profile Acceleration, the servo's units.
    pub profile_velocity: u32,
    pub profile_acceleration: u32,
    /// The same acceleration, counts/s^2: what a stop brakes at.
    pub accel: f64,
}

/// The spindle as a servo in velocity mode.
#[derive(Debug, Clone, PartialEq)]
pub struct SpindleDrive {
    pub id: u8,
    pub model: &'static Model,
    pub gear_ratio: f64,
    pub max_rpm: f64,
    pub profile_acceleration: u32,
}

/// Everything the bus is set to.
#[derive(Debug, Clone, PartialEq)]
pub struct Servos {
    pub winches: Vec<Winch>,
    pub spindle: Option<SpindleDrive>,
    /// Return Delay Time (2 us units) and Bus Watchdog (20 ms units).
    pub return_delay: u8,
    pub bus_watchdog: u8,
}

impl Servos {
    /// From the profile's `[dynamixel]` map, or why the profile cannot drive a bus.
    pub fn from_profile(profile: &Profile, limits: &Limits) -> Result<Servos, String> {
        let Some(d) = &profile.dynamixel else {
            return Err(format!(
                "profile {} has no [dynamixel] section: name each motor's servo there (see profiles/ma2023-dynamixel.toml)",
                profile.source
            ));
        };
        let gripper = profile.gripper.as_ref().map(|g| g.motor);
        let mut winches = Vec::new();
        for s in &d.servos {
            let Some(motor) = profile.motor(s.motor) else { continue };
            let index = usize::from(s.motor) - 1;
            let per_mm = motor.counts_per_mm().abs();
            let speed = motor.speed_limit * per_mm;
            let accel = motor.accel_limit * per_mm;
            let profile_acceleration = s.model.accel_units(accel);
            winches.push(Winch {
                index,
                id: s.id,
                model: s.model,
                travel: limits.motors.get(index).map_or([0, 0], |m| m.travel),
                following_limit: (gripper != Some(s.motor)).then_some(profile.drives.following_error_mm * per_mm),
                profile_velocity: s.model.velocity_units(speed),
                profile_acceleration,
                accel: s.model.counts_per_s2(f64::from(profile_acceleration)),
            });
        }
        let spindle = match (&d.spindle, &profile.spindle) {
            (Some(s), Some(p)) => {
                // The ramp at the servo: spindle rpm/s over the gear, in rev/min^2.
                let rev_per_min2 = p.accel_rpm_s / s.gear_ratio * 60.0;
                let units = (rev_per_min2 / s.model.rev_per_min2_per_accel_unit).floor().max(1.0) as u32;
                Some(SpindleDrive {
                    id: s.id,
                    model: s.model,
                    gear_ratio: s.gear_ratio,
                    max_rpm: p.max_rpm,
                    profile_acceleration: units,
                })
            }
            _ => None,
        };
        Ok(Servos {
            winches,
            spindle,
            return_delay: u8::try_from(d.return_delay_us / 2).unwrap_or(u8::MAX),
            bus_watchdog: u8::try_from(d.bus_watchdog_ms / 20).unwrap_or(u8::MAX),
        })
    }

    /// Every servo id on the bus, the winches' first (in motor order).
    pub fn ids(&self) -> Vec<u8> {
        self.winches.iter().map(|w| w.id).chain(self.spindle.as_ref().map(|s| s.id)).collect()
    }

    /// How a servo is named in messages: its id and what it drives.
    pub fn name(&self, id: u8) -> String {
        match self.winches.iter().find(|w| w.id == id) {
            Some(w) => format!("servo {id} (motor {})", w.index + 1),
            None => format!("servo {id} (spindle)"),
        }
    }
}

/// What one servo's read block says, in its own units.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Reading {
    pub moving: bool,
    /// Present Current (or Present Load on an XL430), raw.
    pub current: i16,
    /// Present Velocity, velocity units.
    pub velocity: i32,
    /// Present Position, counts (multi-turn).
    pub position: i32,
    /// Present Input Voltage, 0.1 V.
    pub voltage: u16,
    /// Present Temperature, degC.
    pub temperature: u8,
}

impl Reading {
    /// The block from address `READ_FROM`, or `None` if it is short.
    pub fn decode(block: &[u8]) -> Option<Reading> {
        let at = |address: u16| usize::from(address - READ_FROM);
        let i16_at = |a: u16| Some(i16::from_le_bytes(block.get(at(a)..at(a) + 2)?.try_into().ok()?));
        let i32_at = |a: u16| Some(i32::from_le_bytes(block.get(at(a)..at(a) + 4)?.try_into().ok()?));
        Some(Reading {
            moving: *block.get(at(122))? != 0,
            current: i16_at(126)?,
            velocity: i32_at(128)?,
            position: i32_at(132)?,
            voltage: u16::from_le_bytes(block.get(at(144)..at(144) + 2)?.try_into().ok()?),
            temperature: *block.get(at(146))?,
        })
    }
}

/// A servo's Hardware Error Status as the protocol's error bits.
pub fn motor_errors(hardware: u8) -> u16 {
    let mut bits = 0;
    if hardware & hardware_error::OVERHEATING != 0 {
        bits |= errors::OVER_TEMPERATURE;
    }
    if hardware & hardware_error::OVERLOAD != 0 {
        bits |= errors::OVER_CURRENT;
    }
    if hardware & hardware_error::MOTOR_ENCODER != 0 {
        bits |= errors::ENCODER;
    }
    if hardware & (hardware_error::INPUT_VOLTAGE | hardware_error::ELECTRICAL_SHOCK) != 0 {
        bits |= errors::SUPPLY;
    }
    bits
}

/// The hardware error bits by the manual's names, for messages.
pub fn hardware_names(hardware: u8) -> String {
    let names = [
        (hardware_error::INPUT_VOLTAGE, "input voltage"),
        (hardware_error::OVERHEATING, "overheating"),
        (hardware_error::MOTOR_ENCODER, "motor encoder"),
        (hardware_error::ELECTRICAL_SHOCK, "electrical shock"),
        (hardware_error::OVERLOAD, "overload"),
    ];
    let set: Vec<&str> = names.iter().filter(|(b, _)| hardware & b != 0).map(|(_, n)| *n).collect();
    if set.is_empty() { "none".into() } else { set.join(", ") }
}

/// Setpoints a few milliseconds apart as goals every bus cycle: each new
/// target is reached, on a straight line from where the goal was, one
/// setpoint period after it came (the interval between the last two).
#[derive(Debug, Clone)]
pub struct Interpolator {
    from: [f64; MOTORS],
    to: [f64; MOTORS],
    /// When the present line began, and how long it lasts, s.
    began: f64,
    period: f64,
    /// When the last target came, s.
    last: Option<f64>,
}

/// The interval taken as a setpoint period lies within these, s: a first
/// setpoint, or one after a pause, is not stretched over the pause.
const LEAST_PERIOD: f64 = 0.001;
const LONGEST_PERIOD: f64 = 0.05;

impl Interpolator {
    /// At rest at `at`.
    pub fn at(at: [f64; MOTORS]) -> Self {
        Interpolator { from: at, to: at, began: 0.0, period: LEAST_PERIOD, last: None }
    }

    /// A new target at time `now` (s).
    pub fn target(&mut self, target: [f64; MOTORS], now: f64) {
        self.from = self.goal(now);
        self.to = target;
        self.period = self.last.map_or(LEAST_PERIOD, |t| (now - t).clamp(LEAST_PERIOD, LONGEST_PERIOD));
        self.began = now;
        self.last = Some(now);
    }

    /// Stop here: the goal is `at` from now on.
    pub fn hold(&mut self, at: [f64; MOTORS]) {
        *self = Interpolator { last: self.last, ..Interpolator::at(at) };
    }

    /// The goal at time `now`.
    pub fn goal(&self, now: f64) -> [f64; MOTORS] {
        let f = ((now - self.began) / self.period).clamp(0.0, 1.0);
        std::array::from_fn(|i| self.from[i] + (self.to[i] - self.from[i]) * f)
    }
}

/// Where a servo's count is after a reboot, which keeps only the position
/// within one turn (the X-series manual, Operating Mode: extended position
/// mode's multi-turn count resets on reboot): the count nearest `before` with
/// the same place in the turn as `after`. The cables hold the drum still
/// while the torque is off, so the drum has not turned half a turn meanwhile.
pub fn recover_turns(before: i32, after: i32, counts_per_rev: u32) -> i32 {
    let turn = i64::from(counts_per_rev.max(1));
    let (before, after) = (i64::from(before), i64::from(after));
    let turns = ((before - after) as f64 / turn as f64).round() as i64;
    (after + turns * turn).clamp(i64::from(i32::MIN), i64::from(i32::MAX)) as i32
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_read_block_decodes_at_the_manuals_addresses() {
        let mut block = [0u8; READ_LENGTH as usize];
        block[0] = 1; // Moving
        block[4..6].copy_from_slice(&(-120i16).to_le_bytes()); // 126 Present Current
        block[6..10].copy_from_slice(&(-35i32).to_le_bytes()); // 128 Present Velocity
        block[10..14].copy_from_slice(&(-70_000i32).to_le_bytes()); // 132 Present Position
        block[22..24].copy_from_slice(&121u16.to_le_bytes()); // 144 Present Input Voltage
        block[24] = 41; // 146 Present Temperature
        let r = Reading::decode(&block).expect("a whole block");
        assert_eq!(
            r,
            Reading { moving: true, current: -120, velocity: -35, position: -70_000, voltage: 121, temperature: 41 }
        );
        assert_eq!(Reading::decode(&block[..24]), None, "a short block is refused");
    }

    #[test]
    fn hardware_errors_are_the_protocols_faults() {
        assert_eq!(motor_errors(0), 0);
        assert_eq!(motor_errors(hardware_error::OVERHEATING), errors::OVER_TEMPERATURE);
        assert_eq!(motor_errors(hardware_error::OVERLOAD), errors::OVER_CURRENT);
        assert_eq!(motor_errors(hardware_error::MOTOR_ENCODER), errors::ENCODER);
        assert_eq!(motor_errors(hardware_error::INPUT_VOLTAGE), errors::SUPPLY);
        assert_eq!(motor_errors(hardware_error::ELECTRICAL_SHOCK), errors::SUPPLY);
        // Every one is a fault.
        for bit in 0..8 {
            let m = motor_errors(1 << bit);
            assert!(m == 0 || m & errors::FAULTS == m);
        }
        assert_eq!(hardware_names(hardware_error::OVERLOAD | hardware_error::OVERHEATING), "overheating, overload");
    }

    #[test]
    fn setpoints_are_reached_a_period_after_they_come_on_a_line() {
        let mut i = Interpolator::at([0.0; MOTORS]);
        let mut t = [0.0; MOTORS];
        t[0] = 100.0;
        // The first target has no period yet: it is reached within 1 ms.
        i.target(t, 1.0);
        let close = |a: f64, b: f64| (a - b).abs() < 1e-6;
        assert!(close(i.goal(1.0011)[0], 100.0));
        // Every 10 ms, 10 counts on: half-way at 5 ms, there at 10 ms.
        t[0] = 110.0;
        i.target(t, 1.010);
        assert!((i.goal(1.015)[0] - 105.0).abs() < 1e-9);
        assert!(close(i.goal(1.0201)[0], 110.0));
        assert_eq!(i.goal(2.0)[0], 110.0, "and no further");
        // After a pause, a target is not stretched over it.
        t[0] = 120.0;
        i.target(t, 5.0);
        assert!(close(i.goal(5.0501)[0], 120.0));
        i.hold([7.0; MOTORS]);
        assert_eq!(i.goal(5.0)[3], 7.0);
    }

    #[test]
    fn a_reboot_keeps_the_turns_the_drum_made() {
        // Two turns and 100 counts on; the reboot reads 100.
        assert_eq!(recover_turns(2 * 4096 + 100, 100, 4096), 2 * 4096 + 100);
        // Minus one turn and a bit; the drum crept 3 counts.
        assert_eq!(recover_turns(-4096 - 10, 4096 - 13, 4096), -4096 - 13);
        assert_eq!(recover_turns(5, 4090, 4096), -6);
    }
}
