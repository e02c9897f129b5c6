//! What differs between the X-series models the project knows: the units of
//! their control tables and how fast they can turn. From the ROBOTIS e-manual
//! (emanual.robotis.com, docs/en/dxl/x/*.md: "Specifications" and the
//! control table's units) for each model.

/// One model's constants.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Model {
    /// The model number a ping answers with.
    pub number: u16,
    pub name: &'static str,
    /// Present Position counts per output revolution.
    pub counts_per_rev: u32,
    /// rpm per unit of Profile Velocity, Velocity Limit and Present Velocity.
    pub rpm_per_velocity_unit: f64,
    /// rev/min^2 per unit of Profile Acceleration.
    pub rev_per_min2_per_accel_unit: f64,
    /// mA per unit of Present Current; `None` where address 126 is Present
    /// Load (XL430), which is not a current.
    pub ma_per_current_unit: Option<f64>,
    /// No-load speed at the rated voltage, rpm: no profile may ask for more.
    pub no_load_rpm: f64,
}

/// The X-series' units, shared by every model here (and the simulated servo).
pub const X_SERIES_COUNTS_PER_REV: u32 = 4096;
/// rpm per velocity unit, rev/min^2 per acceleration unit.
pub const X_SERIES_VELOCITY: f64 = 0.229;
pub const X_SERIES_ACCEL: f64 = 214.577;

pub const MODELS: [Model; 4] = [
    Model {
        number: 1020,
        name: "XM430-W350",
        counts_per_rev: X_SERIES_COUNTS_PER_REV,
        rpm_per_velocity_unit: X_SERIES_VELOCITY,
        rev_per_min2_per_accel_unit: X_SERIES_ACCEL,
        ma_per_current_unit: Some(2.69),
        no_load_rpm: 46.0,
    },
    Model {
        number: 1030,
        name: "XM430-W210",
        counts_per_rev: X_SERIES_COUNTS_PER_REV,
        rpm_per_velocity_unit: X_SERIES_VELOCITY,
        rev_per_min2_per_accel_unit: X_SERIES_ACCEL,
        ma_per_current_unit: Some(2.69),
        no_load_rpm: 77.0,
    },
    Model {
        number: 1060,
        name: "XL430-W250",
        counts_per_rev: X_SERIES_COUNTS_PER_REV,
        rpm_per_velocity_unit: X_SERIES_VELOCITY,
        rev_per_min2_per_accel_unit: X_SERIES_ACCEL,
        ma_per_current_unit: None,
        no_load_rpm: 57.0,
    },
    Model {
        number: 1120,
        name: "XM540-W270",
        counts_per_rev: X_SERIES_COUNTS_PER_REV,
        rpm_per_velocity_unit: X_SERIES_VELOCITY,
        rev_per_min2_per_accel_unit: X_SERIES_ACCEL,
        ma_per_current_unit: Some(2.69),
        no_load_rpm: 30.0,
    },
];

/// The model with this name (as the profile writes it), or number.
pub fn by_name(name: &str) -> Option<&'static Model> {
    MODELS.iter().find(|m| m.name.eq_ignore_ascii_case(name.trim()))
}

pub fn by_number(number: u16) -> Option<&'static Model> {
    MODELS.iter().find(|m| m.number == number)
}

impl Model {
    /// Counts/s in whole velocity units, rounded down: a servo held to it
    /// never turns faster than `counts_per_s`.
    pub fn velocity_units(&self, counts_per_s: f64) -> u32 {
        let rpm = counts_per_s / f64::from(self.counts_per_rev) * 60.0;
        units_down(rpm / self.rpm_per_velocity_unit)
    }

    /// Counts/s^2 in whole acceleration units, rounded down.
    pub fn accel_units(&self, counts_per_s2: f64) -> u32 {
        let rev_per_min2 = counts_per_s2 / f64::from(self.counts_per_rev) * 3600.0;
        units_down(rev_per_min2 / self.rev_per_min2_per_accel_unit)
    }

    /// Velocity units back to counts/s.
    pub fn counts_per_s(&self, units: f64) -> f64 {
        units * self.rpm_per_velocity_unit / 60.0 * f64::from(self.counts_per_rev)
    }

    /// Acceleration units back to counts/s^2.
    pub fn counts_per_s2(&self, units: f64) -> f64 {
        units * self.rev_per_min2_per_accel_unit / 3600.0 * f64::from(self.counts_per_rev)
    }
}

fn units_down(value: f64) -> u32 {
    if value.is_finite() && value > 0.0 { value.floor().min(f64::from(u32::MAX)) as u32 } else { 0 }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn units_are_the_manuals() {
        let m = by_name("xm430-w350").expect("known");
        // 1 velocity unit = 0.229 rpm = 0.229 * 4096 / 60 counts/s = 15.633 counts/s.
        assert!((m.counts_per_s(1.0) - 15.633).abs() < 1e-3);
        // 1 acceleration unit = 214.577 rev/min^2 = 214.577 * 4096 / 3600 counts/s^2 = 244.14.
        assert!((m.counts_per_s2(1.0) - 244.14).abs() < 1e-2);
        // Rounded down: 1000 counts/s is 63.97 units, held to 63.
        assert_eq!(m.velocity_units(1000.0), 63);
        assert!(m.counts_per_s(63.0) <= 1000.0);
        assert_eq!(by_number(1060).map(|m| m.name), Some("XL430-W250"));
        assert_eq!(by_name("XM999"), None);
    }
}
