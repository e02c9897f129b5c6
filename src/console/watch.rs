//! Warnings before faults: how near each motor's temperature, current,
//! following error and cable travel, and each section's bend, are to the fault
//! or limit they approach, measured against the profile's `[warnings]`.
//!
//! Pure: readings are made from the profile, the latest telemetry, the
//! commanded counts and shapes, and the current's RMS kept here; the screen
//! only draws them.

use super::state::Console;
use crate::link::protocol::{MOTORS, MotorReport, MotorState, OVER_TEMPERATURE_DEGC, Telemetry, errors};
use crate::math::deg;
use crate::profile::{MotorId, Profile};
use crate::shape::{ArmShape, SECTION_NAMES, SECTIONS};

/// The time constant of the current's RMS, s: about a second, as a drive's
/// I^2 t protection and the winding's heating average it, so that the
/// planned accelerations' short peaks at the drive's limit do not warn.
pub const RMS_SECONDS: f64 = 1.0;

/// How serious a reading is, in order.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Level {
    Normal,
    Warning,
    /// Past the fault level or limit, or the pack reports the fault.
    Fault,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Quantity {
    Temperature,
    /// The current's RMS.
    Current,
    Following,
    Travel,
    Bend,
}

impl Quantity {
    pub fn name(self) -> &'static str {
        match self {
            Quantity::Temperature => "temperature",
            Quantity::Current => "RMS current",
            Quantity::Following => "following error",
            Quantity::Travel => "travel",
            Quantity::Bend => "bend",
        }
    }

    /// The error bit the pack sets when this quantity faults.
    fn fault_bit(self) -> u16 {
        match self {
            Quantity::Temperature => errors::OVER_TEMPERATURE,
            Quantity::Current => errors::OVER_CURRENT,
            Quantity::Following => errors::FOLLOWING,
            Quantity::Travel => errors::TRAVEL_LIMIT,
            Quantity::Bend => 0,
        }
    }
}

/// What a reading is of.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Subject {
    Motor(MotorId),
    /// Arm index in the profile, section index (0 = base).
    Section {
        arm: usize,
        section: usize,
    },
}

/// One quantity against its warning level and its limit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Reading {
    pub subject: Subject,
    pub quantity: Quantity,
    /// In the quantity's unit (degC, mA, mm, mm of cable change, deg); travel keeps its sign.
    pub value: f64,
    pub warning: f64,
    pub limit: f64,
    /// How far along to the limit, 1 at it: temperature from the cold winding
    /// (`[drives] ambient_degc`) to the fault, the others from zero.
    pub used: f64,
    pub level: Level,
}

impl Reading {
    /// A reading of `value` in the direction of `limit` (both signed alike),
    /// with `floor` where `used` is 0.
    fn new(subject: Subject, quantity: Quantity, value: f64, warning: f64, limit: f64, floor: f64) -> Reading {
        let span = limit - floor;
        let along = |x: f64| if span == 0.0 { 0.0 } else { ((x - floor) / span).max(0.0) };
        let used = along(value);
        let level = if used > 1.0 {
            Level::Fault
        } else if used >= along(warning) && used > 0.0 {
            Level::Warning
        } else {
            Level::Normal
        };
        Reading { subject, quantity, value, warning, limit, used, level }
    }

    /// The reading, or a fault if the pack reports this quantity's fault.
    fn reported(mut self, report: &MotorReport) -> Reading {
        if report.errors & self.quantity.fault_bit() != 0 {
            self.level = Level::Fault;
        }
        self
    }
}

/// Each motor's current, mean square over about `RMS_SECONDS`, mA^2.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct CurrentRms {
    mean_square: Option<[f64; MOTORS]>,
    last_us: u64,
}

impl CurrentRms {
    /// Take a telemetry frame (in the real-time path: no allocation).
    pub fn update(&mut self, t: &Telemetry) {
        let squares: [f64; MOTORS] = std::array::from_fn(|m| f64::from(t.motors[m].current_ma).powi(2));
        match &mut self.mean_square {
            // A restarted pack's clock goes back: start again.
            Some(mean) if t.time_us > self.last_us => {
                let dt = (t.time_us - self.last_us) as f64 * 1e-6;
                let weight = 1.0 - (-dt / RMS_SECONDS).exp();
                for (m, s) in mean.iter_mut().zip(squares) {
                    *m += (s - *m) * weight;
                }
            }
            Some(_) if t.time_us == self.last_us => {}
            _ => self.mean_square = Some(squares),
        }
        self.last_us = t.time_us;
    }

    /// Motor `index`'s (0-based) RMS current, mA, once there is telemetry.
    pub fn rms(&self, index: usize) -> Option<f64> {
        self.mean_square.as_ref().and_then(|m| m.get(index)).map(|s| s.sqrt())
    }
}

/// What the readings are made from.
pub struct Inputs<'a> {
    pub profile: &'a Profile,
    pub pack: Option<&'a Telemetry>,
    pub rms: &'a CurrentRms,
    /// Motor positions commanded, counts.
    pub commanded: &'a [i32; MOTORS],
    /// Each arm's commanded shape (where it is being sent).
    pub shapes: Vec<ArmShape>,
}

impl<'a> Inputs<'a> {
    pub fn of(console: &'a Console) -> Inputs<'a> {
        Inputs {
            profile: &console.profile,
            pack: console.pack.as_ref(),
            rms: &console.current_rms,
            commanded: &console.commanded,
            shapes: console.arms.iter().map(|a| a.shape).collect(),
        }
    }
}

/// Every reading: per motor its commanded travel and, with telemetry, its
/// temperature, RMS current and following error; per section its commanded
/// bend. Travel and bend are the commanded ones, which the console keeps
/// within their limits; the others are what the pack measures.
pub fn readings(inputs: &Inputs) -> Vec<Reading> {
    let profile = inputs.profile;
    let w = &profile.warnings;
    let d = &profile.drives;
    let mut out = Vec::with_capacity(4 * MOTORS + 2 * SECTIONS);
    for m in &profile.motors {
        let index = usize::from(m.id) - 1;
        let subject = Subject::Motor(m.id);
        let report = inputs.pack.and_then(|t| t.motors.get(index));
        let commanded = inputs.commanded.get(index).copied().unwrap_or(0);
        let change = m.change_mm(i64::from(commanded));
        let limit = if change < 0.0 { m.travel[0] } else { m.travel[1] };
        let travel = Reading::new(subject, Quantity::Travel, change, w.travel * limit, limit, 0.0);
        out.push(report.map_or(travel, |r| travel.reported(r)));
        let Some(r) = report else { continue };
        let degc = f64::from(r.temperature_decidegrees) / 10.0;
        let temperature = Reading::new(
            subject,
            Quantity::Temperature,
            degc,
            w.temperature_degc,
            OVER_TEMPERATURE_DEGC,
            d.ambient_degc,
        );
        out.push(temperature.reported(r));
        if let Some(rms) = inputs.rms.rms(index) {
            let current = Reading::new(subject, Quantity::Current, rms, w.current_ma, d.continuous_current_ma, 0.0);
            out.push(current.reported(r));
        }
        // A gripper holding its object stands short of the closed position on
        // purpose (the pack does not fault it): only cables follow.
        let gripper = profile.gripper.as_ref().is_some_and(|g| g.motor == m.id);
        if !gripper {
            let counts = (i64::from(commanded) - i64::from(r.position)).abs();
            let mm = m.change_mm(counts).abs();
            let following =
                Reading::new(subject, Quantity::Following, mm, w.following_error_mm, d.following_error_mm, 0.0);
            out.push(following.reported(r));
        }
    }
    for (a, (arm, shape)) in profile.arms.iter().zip(&inputs.shapes).enumerate() {
        for (s, section) in arm.sections.iter().enumerate() {
            let limit = deg(section.theta_max);
            let subject = Subject::Section { arm: a, section: s };
            out.push(Reading::new(subject, Quantity::Bend, deg(shape.theta(s)), w.bend * limit, limit, 0.0));
        }
    }
    out
}

/// The reading nearest its limit (the most serious first).
pub fn closest(readings: &[Reading]) -> Option<&Reading> {
    readings.iter().max_by(|a, b| a.level.cmp(&b.level).then(a.used.total_cmp(&b.used)))
}

/// How a motor stands: its worst reading, and a fault when the pack reports
/// one of any kind (encoder and watchdog faults have no reading).
pub fn motor_level(readings: &[Reading], id: MotorId, report: Option<&MotorReport>) -> Level {
    let reported = report.is_some_and(|r| r.state == MotorState::Fault || r.errors & errors::FAULTS != 0);
    let worst = readings.iter().filter(|r| r.subject == Subject::Motor(id)).map(|r| r.level).max();
    if reported { Level::Fault } else { worst.unwrap_or(Level::Normal) }
}

/// The level of motor `id`'s `quantity`, if it has that reading.
pub fn level_of(readings: &[Reading], id: MotorId, quantity: Quantity) -> Option<Level> {
    readings.iter().find(|r| r.subject == Subject::Motor(id) && r.quantity == quantity).map(|r| r.level)
}

/// A reading in words: `left middle bend 93%: 83.7 deg (warns 81.0, limit 90.0)`;
/// `full` adds the levels in brackets. `name` names a motor.
pub fn describe(reading: &Reading, profile: &Profile, name: impl Fn(MotorId) -> String, full: bool) -> String {
    let subject = match reading.subject {
        Subject::Motor(id) => name(id),
        Subject::Section { arm, section } => {
            let arm = profile.arms.get(arm).map_or("?", |a| a.name.as_str());
            format!("{arm} {}", SECTION_NAMES.get(section).copied().unwrap_or("?"))
        }
    };
    let (v, w, l) = (reading.value, reading.warning, reading.limit);
    let (value, levels) = match reading.quantity {
        Quantity::Temperature => (format!("{v:.1} degC"), format!("warns {w:.0}, fault {l:.0}")),
        Quantity::Current => (format!("{v:.0} mA"), format!("warns {w:.0}, limit {l:.0}")),
        Quantity::Following => (format!("{v:.2} mm"), format!("warns {w:.2}, fault {l:.2}")),
        Quantity::Travel => (format!("{v:+.1} mm"), format!("warns {w:+.1}, limit {l:+.1}")),
        Quantity::Bend => (format!("{v:.1} deg"), format!("warns {w:.1}, limit {l:.1}")),
    };
    let percent = format!("{:.0}%", 100.0 * reading.used);
    let text = format!("{subject} {} {percent}: {value}", reading.quantity.name());
    if full { format!("{text} ({levels})") } else { text }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn reading(value: f64, warning: f64, limit: f64, floor: f64) -> Reading {
        Reading::new(Subject::Motor(1), Quantity::Travel, value, warning, limit, floor)
    }

    #[test]
    fn levels_count_towards_a_limit_of_either_sign() {
        // 36 of 40 mm: 90%, at the warning.
        let r = reading(36.0, 36.0, 40.0, 0.0);
        assert_eq!((r.used, r.level), (0.9, Level::Warning));
        let r = reading(-35.9, -36.0, -40.0, 0.0);
        assert_eq!(r.level, Level::Normal);
        approx::assert_relative_eq!(r.used, 35.9 / 40.0);
        assert_eq!(reading(-40.5, -36.0, -40.0, 0.0).level, Level::Fault);
        // At the limit exactly is allowed (the IK goes there), past it is not.
        assert_eq!(reading(40.0, 36.0, 40.0, 0.0).level, Level::Warning);
    }

    #[test]
    fn temperature_counts_from_the_cold_winding() {
        // 25 degC cold, fault at 80: 52.5 degC is half way.
        let r = Reading::new(Subject::Motor(1), Quantity::Temperature, 52.5, 65.0, 80.0, 25.0);
        assert_eq!((r.used, r.level), (0.5, Level::Normal));
        // Colder than the floor counts as nothing used, and never warns.
        let r = Reading::new(Subject::Motor(1), Quantity::Temperature, 20.0, 65.0, 80.0, 25.0);
        assert_eq!((r.used, r.level), (0.0, Level::Normal));
    }

    #[test]
    fn the_rms_of_a_steady_current_is_that_current_and_a_short_peak_is_averaged_away() {
        let mut rms = CurrentRms::default();
        let mut t = Telemetry {
            time_us: 0,
            last_setpoint: 0,
            state: crate::link::protocol::PackState::Armed,
            flags: 0,
            spindle_rpm: 0,
            refused: 0,
            motors: [MotorReport::default(); MOTORS],
        };
        let mut peak: f64 = 0.0;
        for ms in 0..10_000u64 {
            t.time_us = ms * 1000;
            t.motors[0].current_ma = 1500;
            // Motor 2: 5 A for 0.1 s, from 5 s, as in a hard acceleration.
            t.motors[1].current_ma = if (5000..5100).contains(&ms) { 5000 } else { 0 };
            rms.update(&t);
            peak = peak.max(rms.rms(1).unwrap_or(0.0));
        }
        approx::assert_relative_eq!(rms.rms(0).unwrap_or(0.0), 1500.0, epsilon = 1e-6);
        // 0.1 s of 5 A fills (1 - e^-0.1) of the mean square, then 4.9 s decay it.
        approx::assert_relative_eq!(peak, 5000.0 * (1.0 - (-0.1f64).exp()).sqrt(), max_relative = 1e-6);
        let expected = (25e6 * (1.0 - (-0.1f64).exp()) * (-4.9f64).exp()).sqrt();
        approx::assert_relative_eq!(rms.rms(1).unwrap_or(0.0), expected, max_relative = 1e-6);
    }
}
