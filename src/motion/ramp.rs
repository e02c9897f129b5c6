//! A trapezoidal time profile: from rest to rest over `distance`, never faster
//! than `speed` nor harder than `accel` (a triangle when the distance is too short
//! to reach the speed). Units are the caller's: a fraction of a path, or counts.

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Ramp {
    pub distance: f64,
    /// The peak speed reached and the acceleration used.
    pub peak: f64,
    pub accel: f64,
    /// Time to reach the peak, and at the peak.
    ramp: f64,
    cruise: f64,
}

impl Ramp {
    /// The fastest rest-to-rest profile within `speed` and `accel`; a distance of
    /// zero, or limits that are not positive, give a profile of no time.
    pub fn new(distance: f64, speed: f64, accel: f64) -> Self {
        let distance = distance.abs();
        let still = Ramp { distance, peak: 0.0, accel: 0.0, ramp: 0.0, cruise: 0.0 };
        if distance <= 0.0 || !(speed > 0.0 && accel > 0.0) || !distance.is_finite() {
            return still;
        }
        // Reaching `speed` takes speed^2 / accel of distance (up and down).
        if speed * speed / accel >= distance {
            let ramp = (distance / accel).sqrt();
            Ramp { distance, peak: accel * ramp, accel, ramp, cruise: 0.0 }
        } else {
            let ramp = speed / accel;
            Ramp { distance, peak: speed, accel, ramp, cruise: distance / speed - ramp }
        }
    }

    pub fn duration(&self) -> f64 {
        2.0 * self.ramp + self.cruise
    }

    /// Distance covered `t` seconds after the start, in [0, distance].
    pub fn at(&self, t: f64) -> f64 {
        if self.peak <= 0.0 || t >= self.duration() {
            return self.distance;
        }
        if t <= 0.0 {
            return 0.0;
        }
        let up = 0.5 * self.accel * self.ramp * self.ramp;
        if t < self.ramp {
            0.5 * self.accel * t * t
        } else if t < self.ramp + self.cruise {
            up + self.peak * (t - self.ramp)
        } else {
            let left = self.duration() - t;
            self.distance - 0.5 * self.accel * left * left
        }
    }

    /// Speed `t` seconds after the start.
    pub fn speed(&self, t: f64) -> f64 {
        if self.peak <= 0.0 || t <= 0.0 || t >= self.duration() {
            0.0
        } else if t < self.ramp {
            self.accel * t
        } else if t < self.ramp + self.cruise {
            self.peak
        } else {
            self.accel * (self.duration() - t)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::Ramp;

    #[test]
    fn a_long_move_cruises_at_its_speed_and_a_short_one_is_a_triangle() {
        // 10 at speed 2, accel 4: up in 0.5 s covering 0.5, cruise 9 / 2 = 4.5 s.
        let r = Ramp::new(10.0, 2.0, 4.0);
        assert!((r.duration() - 5.5).abs() < 1e-12);
        assert!((r.at(0.5) - 0.5).abs() < 1e-12);
        assert!((r.at(5.0) - 9.5).abs() < 1e-12);
        assert_eq!(r.at(6.0), 10.0);
        // 1 at accel 4 (speed 2 would need 1): a triangle of 2 * sqrt(1/4) s.
        let t = Ramp::new(1.0, 2.0, 4.0);
        assert!((t.duration() - 1.0).abs() < 1e-12);
        assert!((t.at(0.5) - 0.5).abs() < 1e-12);
        assert_eq!(Ramp::new(0.0, 1.0, 1.0).duration(), 0.0);
    }

    #[test]
    fn position_is_continuous_and_speed_within_its_limit() {
        let r = Ramp::new(3.7, 1.3, 2.9);
        let steps = 10_000;
        let dt = r.duration() / f64::from(steps);
        let mut last = 0.0;
        for i in 1..=steps {
            let x = r.at(f64::from(i) * dt);
            assert!(x >= last - 1e-12);
            assert!((x - last) / dt <= 1.3 + 1e-9);
            last = x;
        }
        assert!((last - 3.7).abs() < 1e-12);
    }
}
