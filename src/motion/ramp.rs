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

/// A move over `distance` that starts at velocity `v0` (not from rest) and
/// ends at rest, within `speed` and `accel`: speeding up, cruising and slowing
/// down towards the goal; or, moving away from it or too fast to stop short
/// of it, first slowing to rest at `accel`, then a rest-to-rest ramp back.
/// Positive is towards the goal's side of the start; units are the caller's.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Glide {
    v0: f64,
    /// (duration, acceleration) of each phase, in order; `phases` of them.
    phase: [(f64, f64); 4],
    phases: usize,
    distance: f64,
}

impl Glide {
    pub fn new(distance: f64, v0: f64, speed: f64, accel: f64) -> Glide {
        let mut g = Glide { v0, phase: [(0.0, 0.0); 4], phases: 0, distance };
        if !(speed > 0.0 && accel > 0.0 && distance.is_finite() && v0.is_finite()) {
            return g;
        }
        // The direction of the goal, or of coming back to rest where the
        // goal is here.
        let s = if distance != 0.0 { distance.signum() } else { -v0.signum() };
        let (d, u0) = (distance * s, v0 * s);
        let stopping = u0 * u0 / (2.0 * accel);
        if u0 < 0.0 || stopping > d {
            // Slow to rest first (away from, or past, the goal), then back.
            let t = u0.abs() / accel;
            g.push(t, -u0.signum() * accel * s);
            let at = u0 * t - 0.5 * u0.signum() * accel * t * t;
            let rest = Ramp::new(d - at, speed, accel);
            let back = (d - at).signum() * s;
            g.push(rest.ramp, back * rest.accel);
            g.push(rest.cruise, 0.0);
            g.push(rest.ramp, -back * rest.accel);
            return g;
        }
        // Towards the goal: up to a peak from u0, cruise, down to rest:
        // (peak^2 - u0^2) / 2a + peak^2 / 2a = d.
        let peak = (accel * d + 0.5 * u0 * u0).sqrt().min(speed).max(u0);
        let up = (peak - u0) / accel;
        let down = peak / accel;
        let covered = (peak * peak - u0 * u0) / (2.0 * accel) + peak * peak / (2.0 * accel);
        let cruise = if peak > 0.0 { ((d - covered) / peak).max(0.0) } else { 0.0 };
        g.push(up, accel * s);
        g.push(cruise, 0.0);
        g.push(down, -accel * s);
        g
    }

    fn push(&mut self, duration: f64, accel: f64) {
        if duration > 0.0 && self.phases < self.phase.len() {
            self.phase[self.phases] = (duration, accel);
            self.phases += 1;
        }
    }

    pub fn duration(&self) -> f64 {
        self.phase[..self.phases].iter().map(|p| p.0).sum()
    }

    /// (distance from the start, velocity) `t` seconds after the start; at
    /// and after the end, exactly the distance at rest.
    pub fn at(&self, t: f64) -> (f64, f64) {
        if t >= self.duration() {
            return (self.distance, 0.0);
        }
        let (mut x, mut v, mut left) = (0.0, self.v0, t.max(0.0));
        for &(duration, a) in &self.phase[..self.phases] {
            let dt = left.min(duration);
            x += v * dt + 0.5 * a * dt * dt;
            v += a * dt;
            left -= dt;
            if left <= 0.0 {
                break;
            }
        }
        (x, v)
    }
}

#[cfg(test)]
mod tests {
    use super::{Glide, Ramp};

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

    /// Sampled at 1 kHz: position continuous, speed and acceleration (second
    /// differences) within the limits, ending exactly at the goal at rest.
    fn within(g: &Glide, v0: f64, distance: f64, speed: f64, accel: f64) {
        let dt = 1e-4;
        let steps = (g.duration() / dt).ceil() as usize + 10;
        let (mut last, mut last_v) = (0.0, v0);
        for i in 1..=steps {
            let (x, _) = g.at(i as f64 * dt);
            let v = (x - last) / dt;
            assert!(v.abs() <= speed.max(v0.abs()) * (1.0 + 1e-6) + 1e-6, "speed {v} at {i}");
            assert!(((v - last_v) / dt).abs() <= accel * 1.01 + 1e-3, "accel {} at {i}", (v - last_v) / dt);
            (last, last_v) = (x, v);
        }
        assert!((last - distance).abs() < 1e-12 && g.at(g.duration()).1 == 0.0);
    }

    #[test]
    fn a_glide_from_a_moving_start_keeps_to_the_limits() {
        // Towards the goal, slower than cruise; away from it (a reversal);
        // towards it too fast to stop short (overshoot and back); from rest.
        for (distance, v0) in [(10.0, 1.0), (-10.0, 1.9), (0.05, 1.9), (3.0, 0.0), (-0.2, -1.0), (0.0, 1.0)] {
            let g = Glide::new(distance, v0, 2.0, 4.0);
            within(&g, v0, distance, 2.0, 4.0);
        }
        // A reversal at speed v0 takes v0 / a to stop, then the whole way back.
        let g = Glide::new(-10.0, 2.0, 2.0, 4.0);
        let back = Ramp::new(10.0 + 0.5, 2.0, 4.0).duration();
        assert!((g.duration() - (0.5 + back)).abs() < 1e-9);
    }
}
