//! From cable length changes to motor positions in encoder counts, and back,
//! through the profile's motor map:
//!
//!   counts = direction * change * counts_per_rev / (2 pi drum_radius)
//!
//! where change is the cable's length minus its straight length, mm.

use crate::cables::CableLengths;
use crate::profile::{Arm, Motor, Profile};
use crate::shape::CABLES;
use std::f64::consts::TAU;

impl Motor {
    /// Encoder counts per mm of cable.
    pub fn counts_per_mm(&self) -> f64 {
        self.direction * f64::from(self.counts_per_rev) / (TAU * self.drum_radius)
    }

    /// The motor position for a cable length change, rounded to the nearest count.
    pub fn counts(&self, change_mm: f64) -> i64 {
        (change_mm * self.counts_per_mm()).round() as i64
    }

    /// The cable length change for a motor position.
    pub fn change_mm(&self, counts: i64) -> f64 {
        counts as f64 / self.counts_per_mm()
    }

    /// The motor positions at the ends of its travel, (lowest, highest), each
    /// rounded towards zero so that it is itself within travel.
    pub fn travel_counts(&self) -> (i64, i64) {
        let inside = |mm: f64| (mm * self.counts_per_mm()).trunc() as i64;
        let (a, b) = (inside(self.travel[0]), inside(self.travel[1]));
        (a.min(b), a.max(b))
    }

    /// The motor position for a cable length change, held within travel.
    pub fn counts_within(&self, change_mm: f64) -> i64 {
        let (low, high) = self.travel_counts();
        self.counts(change_mm).clamp(low, high)
    }

    /// Whether a cable length change lies within the motor's travel.
    pub fn within_travel(&self, change_mm: f64) -> bool {
        (self.travel[0]..=self.travel[1]).contains(&change_mm)
    }
}

/// The motors of an arm's nine cables, in cable order. `None` only for an arm
/// that does not belong to `profile` (validation resolves every cable's motor).
pub fn arm_motors<'a>(profile: &'a Profile, arm: &Arm) -> Option<[&'a Motor; CABLES]> {
    let motors: Vec<&Motor> = arm.cables.iter().filter_map(|c| profile.motor(c.motor)).collect();
    motors.try_into().ok()
}

/// Motor positions for the arm's cable length changes.
pub fn to_counts(motors: &[&Motor; CABLES], changes: &CableLengths) -> [i64; CABLES] {
    std::array::from_fn(|c| motors[c].counts(changes[c]))
}

/// Cable length changes for the arm's motor positions.
pub fn from_counts(motors: &[&Motor; CABLES], counts: &[i64; CABLES]) -> CableLengths {
    CableLengths::from_fn(|c, _| motors[c].change_mm(counts[c]))
}
