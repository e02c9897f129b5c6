//! The time profile of one motion segment: from rest, at a constant
//! acceleration up to a cruising rate, and at the same deceleration back to
//! rest at its end (a trapezoid in rate; a triangle when the segment is too
//! short to reach the cruising rate).
//!
//! It runs along a path parameter s in [0, S] (drawn mm at a feed, or
//! shape-space radians in a turn), with rate v and acceleration a:
//!
//!   s(t) = a t^2 / 2                       for t <= T_a = v / a,
//!   s(t) = S_a + v (t - T_a)               while cruising (S_a = v^2 / (2a)),
//!
//! and the mirror image of the first phase at the end.

/// Largest time between samples while speeding up or slowing down, s: the
/// console interpolates linearly between plan points, so its acceleration is
/// what these samples' second differences are.
pub const RAMP_STEP_S: f64 = 0.02;

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Trapezoid {
    /// Length of the path, in its parameter's unit.
    pub length: f64,
    /// The cruising rate reached (below the one asked for if the segment is short).
    pub rate: f64,
    pub accel: f64,
}

impl Trapezoid {
    /// The fastest profile over `length` within `rate` and `accel` (both above 0).
    pub fn new(length: f64, rate: f64, accel: f64) -> Self {
        let length = length.max(0.0);
        // Too short to reach `rate`: accelerate over half, decelerate over the other.
        let rate = rate.min((length * accel).sqrt());
        Trapezoid { length, rate, accel }
    }

    /// Time spent speeding up (and again slowing down), s.
    pub fn ramp_time(&self) -> f64 {
        if self.rate > 0.0 { self.rate / self.accel } else { 0.0 }
    }

    /// Path covered while speeding up.
    pub fn ramp_length(&self) -> f64 {
        (0.5 * self.rate * self.ramp_time()).min(0.5 * self.length)
    }

    pub fn duration(&self) -> f64 {
        if self.rate <= 0.0 {
            return 0.0;
        }
        2.0 * self.ramp_time() + (self.length - 2.0 * self.ramp_length()).max(0.0) / self.rate
    }

    /// Time at which the path parameter reaches `s`.
    pub fn time_at(&self, s: f64) -> f64 {
        if self.rate <= 0.0 {
            return 0.0;
        }
        let s = s.clamp(0.0, self.length);
        let ramp = self.ramp_length();
        if s <= ramp {
            (2.0 * s / self.accel).sqrt()
        } else if s >= self.length - ramp {
            self.duration() - (2.0 * (self.length - s) / self.accel).sqrt()
        } else {
            self.ramp_time() + (s - ramp) / self.rate
        }
    }

    /// Whether `t` lies in the cruising phase (not speeding up or slowing down).
    pub fn cruising(&self, t: f64) -> bool {
        let ramp = self.ramp_time();
        let tolerance = 1e-9 * self.duration().max(1e-9);
        t >= ramp - tolerance && t <= self.duration() - ramp + tolerance
    }

    /// Path parameters to sample in both ramps (their ends included), at most
    /// `RAMP_STEP_S` apart in time, ascending.
    pub fn ramp_samples(&self) -> Vec<f64> {
        let ramp = self.ramp_time();
        if ramp <= 0.0 || self.length <= 0.0 {
            return Vec::new();
        }
        let steps = (ramp / RAMP_STEP_S).ceil().max(1.0) as usize;
        let up: Vec<f64> = (1..=steps)
            .map(|i| {
                let t = ramp * i as f64 / steps as f64;
                (0.5 * self.accel * t * t).min(0.5 * self.length)
            })
            .collect();
        let down = up.iter().rev().map(|s| self.length - s);
        up.iter().copied().chain(down).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    #[test]
    fn a_long_segment_cruises_and_a_short_one_does_not() {
        // 100 mm at 10 mm/s, 100 mm/s^2: 0.1 s up (0.5 mm), 9.9 s cruising, 0.1 s down.
        let p = Trapezoid::new(100.0, 10.0, 100.0);
        assert_relative_eq!(p.duration(), 10.1, epsilon = 1e-12);
        assert_relative_eq!(p.time_at(0.5), 0.1, epsilon = 1e-12);
        assert_relative_eq!(p.time_at(50.0), 5.05, epsilon = 1e-12);
        assert_relative_eq!(p.time_at(100.0), 10.1, epsilon = 1e-12);
        // 0.25 mm cannot reach 10 mm/s: up for sqrt(0.25 / 100) s, down as long.
        let q = Trapezoid::new(0.25, 10.0, 100.0);
        assert_relative_eq!(q.duration(), 2.0 * (0.25f64 / 100.0).sqrt(), epsilon = 1e-12);
        assert_relative_eq!(q.time_at(0.125), q.duration() / 2.0, epsilon = 1e-12);
    }

    #[test]
    fn ramp_samples_are_close_enough_in_time() {
        // 0.5 s up (2.5 mm), 9.5 s cruising, 0.5 s down.
        let p = Trapezoid::new(100.0, 10.0, 20.0);
        let mut s = p.ramp_samples();
        assert!(s.contains(&2.5) && s.contains(&97.5), "{s:?}");
        s.insert(0, 0.0);
        s.push(100.0);
        let times: Vec<f64> = s.iter().map(|&s| p.time_at(s)).collect();
        for w in times.windows(2) {
            let cruise = w[0] >= 0.5 - 1e-12 && w[1] <= 10.0 + 1e-12;
            assert!(cruise || w[1] - w[0] <= RAMP_STEP_S + 1e-12, "{w:?}");
        }
        assert_relative_eq!(times[times.len() - 1], 10.5, epsilon = 1e-12);
    }
}
