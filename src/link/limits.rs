//! The limits a pack enforces, in the wire's units, and their digest: the
//! pack names it in its welcome so that the console can tell when the two
//! ends were given different profiles (docs/protocol.md, "Limits digest").

use super::protocol::MOTORS;
use crate::profile::Profile;
use sha2::{Digest, Sha256};

/// One position motor's limits: travel (counts, rounded towards zero so that
/// each end is itself inside the travel in mm), speed (counts/s) and
/// acceleration (counts/s^2), each rounded down.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct MotorLimits {
    pub travel: [i32; 2],
    pub speed: u32,
    pub accel: u32,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Limits {
    /// Motors 1 to 19; a motor the profile does not have is all zeros.
    pub motors: [MotorLimits; MOTORS],
    pub spindle_max_rpm: u16,
    /// The spindle's ramp, rpm/s.
    pub spindle_accel: u32,
}

/// A non-negative limit, rounded down into a u32 (saturating).
fn down(value: f64) -> u32 {
    if value.is_finite() && value > 0.0 { value.floor().min(f64::from(u32::MAX)) as u32 } else { 0 }
}

impl Limits {
    pub fn from_profile(profile: &Profile) -> Limits {
        let motors = std::array::from_fn(|i| {
            let Some(m) = u8::try_from(i + 1).ok().and_then(|id| profile.motor(id)) else {
                return MotorLimits::default();
            };
            let per_mm = m.counts_per_mm().abs();
            // The profile refuses travel beyond i32 counts; saturate regardless.
            let (low, high) = m.travel_counts();
            let fit = |c: i64| c.clamp(i64::from(i32::MIN), i64::from(i32::MAX)) as i32;
            MotorLimits {
                travel: [fit(low), fit(high)],
                speed: down(m.speed_limit * per_mm),
                accel: down(m.accel_limit * per_mm),
            }
        });
        let spindle_max_rpm = profile.spindle.as_ref().map_or(0, |s| down(s.max_rpm).min(u32::from(u16::MAX)) as u16);
        let spindle_accel = profile.spindle.as_ref().map_or(0, |s| down(s.accel_rpm_s));
        Limits { motors, spindle_max_rpm, spindle_accel }
    }

    /// The 310 bytes the digest is taken over: per motor, 1 to 19, travel
    /// low and high (i32), speed and acceleration (u32), little-endian; then
    /// the spindle's maximum (u16) and ramp (u32).
    pub fn bytes(&self) -> Vec<u8> {
        let mut out = Vec::with_capacity(16 * MOTORS + 6);
        for m in &self.motors {
            out.extend_from_slice(&m.travel[0].to_le_bytes());
            out.extend_from_slice(&m.travel[1].to_le_bytes());
            out.extend_from_slice(&m.speed.to_le_bytes());
            out.extend_from_slice(&m.accel.to_le_bytes());
        }
        out.extend_from_slice(&self.spindle_max_rpm.to_le_bytes());
        out.extend_from_slice(&self.spindle_accel.to_le_bytes());
        out
    }

    /// The first 8 bytes of SHA-256 of `bytes`.
    pub fn digest(&self) -> [u8; 8] {
        let full = Sha256::digest(self.bytes());
        let mut out = [0u8; 8];
        out.copy_from_slice(&full[..8]);
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_builtin_profile_in_counts() {
        let limits = Limits::from_profile(&Profile::builtin().expect("valid"));
        // Motor 1: 16384 counts per turn of a 10 mm drum, travel +-40 mm,
        // 20 mm/s, 200 mm/s^2: 40 * 16384 / (2 pi 10) = 10430.38.
        assert_eq!(limits.motors[0], MotorLimits { travel: [-10430, 10430], speed: 5215, accel: 52151 });
        assert_eq!(limits.bytes().len(), 310);
        assert_eq!((limits.spindle_max_rpm, limits.spindle_accel), (12000, 3000));
        let mut other = limits;
        other.motors[3].speed -= 1;
        assert_ne!(other.digest(), limits.digest());
    }
}
