//! The last guard at the wire. Every motion-enabled setpoint, whatever made it
//! (a move, a run's plan, the gripper, a defect), is checked for every motor
//! against the profile's travel, speed and acceleration before it is sent; on
//! any violation the console halts (it never clamps: a clamped position is a
//! velocity step of its own).
//!
//! It reads the unrounded positions the motion layer carries: rounded to
//! counts, one count in a millisecond would read as a speed, and a count's
//! turn in two milliseconds as an acceleration of tens of m/s^2. Time is the
//! stream's own, tick by tick (its `dt` varies, and is capped at 10 ms by the
//! stream).
//!
//! - Travel: every position within the motor's travel, to half a count.
//! - Speed: every tick's change of position over its `dt`.
//! - Acceleration: the change of the mean velocity over the latest `WINDOW_S`
//!   of stream time from the mean over the `WINDOW_S` before it, over
//!   `WINDOW_S`. A run's plan is followed linearly between its points, so its
//!   velocity changes in steps at each point, at most 20 ms apart while it
//!   speeds up or slows down (`path::timing::RAMP_STEP_S`): the planner bounds
//!   those steps by the limit over the time between points, and a window
//!   longer than that spacing reads them as the planner does. A stop dead from
//!   a cable's speed v reads v / `WINDOW_S` (10 mm/s: 333 mm/s^2).
//!
//! Speed and acceleration may exceed their limits by `TOLERANCE` (every
//! move and plan is made 3 % inside them: `motion::MARGIN`).
//!
//! Motion starts from rest: the first setpoint after a hold is checked for
//! travel only, and the motors are taken to have rested there before it (the
//! console starts motion where the pack holds the motors).

use crate::link::protocol::MOTORS;
use crate::profile::Profile;

/// How far past its speed or acceleration limit a motor may be commanded
/// before the guard halts, as a fraction of the limit.
pub const TOLERANCE: f64 = 0.10;
/// The span of stream time over which a mean velocity is taken, s.
pub const WINDOW_S: f64 = 0.03;
/// Setpoints kept: more than two windows' worth at 1 kHz, and a stream
/// twice as fast.
const HISTORY: usize = 128;

/// Which of a motor's limits a setpoint would break.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Limit {
    Travel,
    Speed,
    Acceleration,
}

/// A setpoint the guard stopped: the motor, the limit, and the commanded value
/// against the limit (travel in mm of cable from straight, speed in mm/s,
/// acceleration in mm/s^2; `allowed` is the limit itself, the travel's end
/// that was passed).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Violation {
    pub motor: u8,
    pub limit: Limit,
    pub value: f64,
    pub allowed: f64,
}

impl Violation {
    /// "motor 7 (left middle 1) was to accelerate at 2310 mm/s2, over its
    /// limit of 2000 mm/s2", with the motor's name given as `label`.
    pub fn words(&self, label: &str) -> String {
        let motor = format!("motor {} ({label})", self.motor);
        match self.limit {
            Limit::Travel => format!(
                "{motor} was to go to {:+.2} mm of cable, past the end of its travel at {:+.1} mm",
                self.value, self.allowed
            ),
            Limit::Speed => {
                format!("{motor} was to run at {:.1} mm/s, over its limit of {:.0} mm/s", self.value, self.allowed)
            }
            Limit::Acceleration => format!(
                "{motor} was to accelerate at {:.0} mm/s2, over its limit of {:.0} mm/s2",
                self.value, self.allowed
            ),
        }
    }
}

/// One motor's limits, in counts.
#[derive(Debug, Clone, Copy)]
struct Guarded {
    index: usize,
    id: u8,
    /// Counts per mm of cable (signed, as the motor counts).
    per_mm: f64,
    /// Travel's ends, counts, and in mm.
    low: f64,
    high: f64,
    travel: [f64; 2],
    speed: f64,
    accel: f64,
}

#[derive(Debug, Clone)]
pub struct WireGuard {
    motors: Vec<Guarded>,
    /// (stream time, positions) of the setpoints checked since motion started,
    /// a ring: `len` of them, the newest at `head`.
    history: Box<[(f64, [f64; MOTORS]); HISTORY]>,
    len: usize,
    head: usize,
    time: f64,
}

impl WireGuard {
    pub fn new(profile: &Profile) -> WireGuard {
        let motors = profile
            .motors
            .iter()
            .filter(|m| (1..=MOTORS).contains(&usize::from(m.id)))
            .map(|m| {
                let (low, high) = m.travel_counts();
                Guarded {
                    index: usize::from(m.id) - 1,
                    id: m.id,
                    per_mm: m.counts_per_mm(),
                    low: low as f64 - 0.5,
                    high: high as f64 + 0.5,
                    travel: m.travel,
                    speed: m.speed_limit,
                    accel: m.accel_limit,
                }
            })
            .collect();
        WireGuard { motors, history: Box::new([(0.0, [0.0; MOTORS]); HISTORY]), len: 0, head: 0, time: 0.0 }
    }

    /// The stream holds (nothing moves): the next motion starts from rest.
    pub fn hold(&mut self) {
        self.len = 0;
    }

    /// Check a motion-enabled setpoint `dt` seconds after the last; it is
    /// taken as sent only if it passes.
    pub fn check(&mut self, dt: f64, positions: &[f64; MOTORS]) -> Result<(), Violation> {
        for m in &self.motors {
            let p = positions[m.index];
            if !(p >= m.low && p <= m.high) {
                let mm = p / m.per_mm;
                let end = if (mm - m.travel[0]).abs() < (mm - m.travel[1]).abs() { m.travel[0] } else { m.travel[1] };
                return Err(Violation { motor: m.id, limit: Limit::Travel, value: mm, allowed: end });
            }
        }
        if self.len == 0 {
            self.time = 0.0;
            self.push(positions);
            return Ok(());
        }
        let time = self.time + dt.max(0.0);
        let (last_time, last) = self.history[self.head];
        let tick = time - last_time;
        for m in &self.motors {
            let step = (positions[m.index] - last[m.index]) / m.per_mm;
            let speed = if tick > 0.0 {
                step.abs() / tick
            } else if step == 0.0 {
                0.0
            } else {
                f64::INFINITY
            };
            if speed > m.speed * (1.0 + TOLERANCE) {
                return Err(Violation { motor: m.id, limit: Limit::Speed, value: speed, allowed: m.speed });
            }
        }
        // The windows reach back as far as the history does (all of it, for a
        // stream faster than it holds).
        let oldest = self.history[(self.head + HISTORY + 1 - self.len) % HISTORY].0;
        let window = if self.len == HISTORY { WINDOW_S.min(0.5 * (time - oldest)) } else { WINDOW_S };
        if window > 0.0 {
            for m in &self.motors {
                let now = positions[m.index];
                let at = |t: f64| self.at(t, m.index, (time, now));
                let (middle, first) = (at(time - window), at(time - 2.0 * window));
                let accel = ((now - middle) - (middle - first)) / (window * window) / m.per_mm;
                if accel.abs() > m.accel * (1.0 + TOLERANCE) {
                    return Err(Violation {
                        motor: m.id,
                        limit: Limit::Acceleration,
                        value: accel.abs(),
                        allowed: m.accel,
                    });
                }
            }
        }
        self.time = time;
        self.push(positions);
        Ok(())
    }

    fn push(&mut self, positions: &[f64; MOTORS]) {
        self.head = (self.head + 1) % HISTORY;
        self.history[self.head] = (self.time, *positions);
        self.len = (self.len + 1).min(HISTORY);
    }

    /// Motor `index`'s position at stream time `t`, between the setpoints
    /// kept and `newest` (time, position); before the first, where the first
    /// was (motion starts from rest).
    fn at(&self, t: f64, index: usize, newest: (f64, f64)) -> f64 {
        let head = self.history[self.head];
        if t >= head.0 {
            let span = newest.0 - head.0;
            let f = if span > 0.0 { (t - head.0) / span } else { 1.0 };
            return head.1[index] + f * (newest.1 - head.1[index]);
        }
        let mut later = head;
        for k in 1..self.len {
            let earlier = self.history[(self.head + HISTORY - k) % HISTORY];
            if earlier.0 <= t {
                let span = later.0 - earlier.0;
                let f = if span > 0.0 { (t - earlier.0) / span } else { 1.0 };
                return earlier.1[index] + f * (later.1[index] - earlier.1[index]);
            }
            later = earlier;
        }
        later.1[index]
    }
}

#[cfg(test)]
mod tests {
    use super::{Limit, TOLERANCE, WINDOW_S, WireGuard};
    use crate::link::protocol::MOTORS;
    use crate::profile::Profile;

    fn profile() -> Profile {
        Profile::builtin().expect("valid")
    }

    /// Counts per mm of motor 1 from the profile's drum and encoder, not the
    /// guard's own conversion.
    fn per_mm(p: &Profile) -> f64 {
        let m = p.motor(1).expect("motor 1");
        m.direction * f64::from(m.counts_per_rev) / (std::f64::consts::TAU * m.drum_radius)
    }

    /// Drive motor 1 along `x(t)` (mm) at `dt`, returning the first violation.
    fn drive(p: &Profile, dt: impl Fn(usize) -> f64, x: impl Fn(f64) -> f64, ticks: usize) -> Option<super::Violation> {
        let mut guard = WireGuard::new(p);
        let k = per_mm(p);
        let mut t = 0.0;
        let mut positions = [0.0; MOTORS];
        for i in 0..ticks {
            if i > 0 {
                t += dt(i);
            }
            positions[0] = x(t) * k;
            if let Err(v) = guard.check(if i > 0 { dt(i) } else { 0.0 }, &positions) {
                return Some(v);
            }
        }
        None
    }

    #[test]
    fn a_ramp_at_the_limits_passes_at_a_steady_or_a_ragged_tick() {
        let p = profile();
        let m = *p.motor(1).expect("motor 1");
        // Up at the acceleration limit to the speed limit, then cruise.
        let (v, a) = (m.speed_limit, m.accel_limit);
        let x = |t: f64| if t < v / a { 0.5 * a * t * t } else { 0.5 * v * v / a + v * (t - v / a) };
        assert_eq!(drive(&p, |_| 0.001, x, 1000), None);
        // A stream whose ticks come 0.3 to 9 ms apart.
        assert_eq!(drive(&p, |i| [0.0003, 0.001, 0.009, 0.002][i % 4], x, 400), None);
    }

    #[test]
    fn a_stop_dead_from_speed_is_an_acceleration_over_the_limit() {
        let p = profile();
        let m = *p.motor(1).expect("motor 1");
        // Half the speed limit, then nothing: a step of v / 2 in velocity.
        let v = 0.5 * m.speed_limit;
        let stop = 0.2;
        let v = drive(&p, |_| 0.001, |t| v * t.min(stop), 400).expect("the stop is caught");
        assert_eq!((v.motor, v.limit), (1, Limit::Acceleration));
        // Seen over one window: v / 2 over it (the allowed limit is the profile's).
        assert!(v.value > m.accel_limit * (1.0 + TOLERANCE), "{v:?}");
        assert_eq!(v.allowed, m.accel_limit);
        assert!(v.value <= 0.5 * m.speed_limit / WINDOW_S + 1e-6, "{v:?}");
    }

    #[test]
    fn a_jump_is_over_the_speed_limit_and_a_position_past_travel_is_refused() {
        let p = profile();
        let m = *p.motor(1).expect("motor 1");
        // One tick of twice the speed limit.
        let v =
            drive(&p, |_| 0.001, |t| if t > 0.05 { 2.0 * m.speed_limit * 0.001 } else { 0.0 }, 100).expect("caught");
        assert_eq!(v.limit, Limit::Speed);
        assert!((v.value - 2.0 * m.speed_limit).abs() < 1e-6, "{v:?}");
        // Already past the end of travel on the first setpoint.
        let past = m.travel[1] + 0.1;
        let v = drive(&p, |_| 0.001, |_| past, 2).expect("caught");
        assert_eq!((v.limit, v.allowed), (Limit::Travel, m.travel[1]));
        assert!((v.value - past).abs() < 1e-9);
        let words = v.words("left base 1");
        assert!(words.starts_with("motor 1 (left base 1) was to go to"), "{words}");
    }

    #[test]
    fn motion_starts_from_rest_after_a_hold() {
        let p = profile();
        let k = per_mm(&p);
        let mut guard = WireGuard::new(&p);
        let mut at = [0.0; MOTORS];
        assert!(guard.check(0.001, &at).is_ok());
        // Held, then resumed 5 mm away (where the pack holds the motors now).
        guard.hold();
        at[0] = 5.0 * k;
        assert!(guard.check(0.001, &at).is_ok());
        assert!(guard.check(0.001, &at).is_ok());
        // A step from there at once is a speed from rest.
        at[0] += 0.1 * k;
        assert_eq!(guard.check(0.001, &at).map_err(|v| v.limit), Err(Limit::Speed));
    }
}
