//! The tools as the operator needs to see them at a glance: whether the
//! spindle turns, whether the gripper is open, closed or holding something
//! (and how hard), and how fast each tip moves. Pure: made from telemetry
//! and what the console commands; the screen draws them.

use crate::link::protocol::MotorReport;
use crate::math::Vec3;
use crate::profile::Profile;

/// The tip speed is the slope of a straight line fitted (least squares) to
/// the measured tip positions of this long, s: the fitted tip jitters by about
/// 0.1 mm from one count of encoder noise on each cable (through the arm's
/// lever), which differences between successive fits would make 1 to 5 mm/s.
pub const TIP_WINDOW: f64 = 0.5;
/// Below this the tip counts as still, mm/s: above what the jitter leaves in
/// the slope over the window at rest (fits every 0.1 s, 5 of them).
pub const TIP_STILL: f64 = 0.5;
/// The least time the positions must span for a speed, s.
const TIP_SPAN: f64 = 0.25;
/// Positions kept: the window at the console's busiest fit rate (one per 20 ms).
const TIP_SAMPLES: usize = 32;
/// Within this of its open or closed position the gripper is there, mm of cable.
pub const GRIPPER_AT: f64 = 0.25;
/// A gripper cable moving slower than this is at rest, mm/s.
const GRIPPER_REST: f64 = 0.5;
/// A current in the closing direction above this is a push on an object, not
/// the loop holding the jaws, mA.
pub const GRIP_MA: f64 = 200.0;

/// A tip's speed from its measured positions over the last `TIP_WINDOW`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TipSpeed {
    /// (time s, position mm), a ring: `next` is the oldest once full.
    samples: [(f64, Vec3); TIP_SAMPLES],
    len: usize,
    next: usize,
}

impl Default for TipSpeed {
    fn default() -> Self {
        TipSpeed { samples: [(0.0, Vec3::zeros()); TIP_SAMPLES], len: 0, next: 0 }
    }
}

impl TipSpeed {
    /// A new measured tip position at `now`, s (a second one at the same time is ignored).
    pub fn update(&mut self, now: f64, tip: Vec3) {
        if self.len > 0 && self.latest().0 >= now {
            return;
        }
        self.samples[self.next] = (now, tip);
        self.next = (self.next + 1) % TIP_SAMPLES;
        self.len = (self.len + 1).min(TIP_SAMPLES);
    }

    fn latest(&self) -> (f64, Vec3) {
        self.samples[(self.next + TIP_SAMPLES - 1) % TIP_SAMPLES]
    }

    /// mm/s, once the positions in the window span `TIP_SPAN`; 0 below `TIP_STILL`.
    pub fn mm_s(&self) -> Option<f64> {
        let (now, _) = self.latest();
        let recent = || self.samples.iter().take(self.len).filter(move |(t, _)| now - t <= TIP_WINDOW + 1e-9);
        let n = recent().count();
        let first = recent().map(|(t, _)| *t).fold(now, f64::min);
        // Over a shorter time the jitter is no speed at all.
        if n < 2 || now - first < TIP_SPAN {
            return None;
        }
        let mean_t = recent().map(|(t, _)| t).sum::<f64>() / n as f64;
        let mean_p = recent().map(|(_, p)| p).sum::<Vec3>() / n as f64;
        let spread: f64 = recent().map(|(t, _)| (t - mean_t).powi(2)).sum();
        let slope: Vec3 = recent().map(|(t, p)| (p - mean_p) * (t - mean_t)).sum::<Vec3>() / spread;
        let speed = slope.norm();
        Some(if speed < TIP_STILL { 0.0 } else { speed })
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub enum GripperState {
    /// No telemetry: nothing is known of it.
    Unknown,
    Open,
    Closed,
    /// Commanded closed, stopped short of closed and pushing: holding something.
    Gripping,
    Opening,
    Closing,
    /// At rest between open and closed, not pushing (e.g. without torque); mm of cable.
    Between(f64),
}

/// The gripper as the pack measures it, and its current (mA).
pub fn gripper_state(profile: &Profile, closed: bool, report: Option<&MotorReport>) -> Option<(GripperState, i16)> {
    let g = profile.gripper.as_ref()?;
    let Some(r) = report else { return Some((GripperState::Unknown, 0)) };
    let m = profile.motor(g.motor)?;
    let at = m.change_mm(i64::from(r.position));
    let speed = m.change_mm(i64::from(r.velocity));
    // +1 when closing pays cable out; the drive's current is signed in counts.
    let closing = (g.closed - g.open).signum() * m.direction;
    let pushing = closing * f64::from(r.current_ma) > GRIP_MA;
    let goal = if closed { g.closed } else { g.open };
    let state = if (at - g.closed).abs() <= GRIPPER_AT {
        GripperState::Closed
    } else if (at - g.open).abs() <= GRIPPER_AT {
        GripperState::Open
    } else if closed && pushing && speed.abs() < GRIPPER_REST {
        GripperState::Gripping
    } else if speed.abs() >= GRIPPER_REST && (goal - at) * speed > 0.0 {
        if closed { GripperState::Closing } else { GripperState::Opening }
    } else {
        GripperState::Between(at)
    };
    Some((state, r.current_ma))
}

impl GripperState {
    pub fn name(self) -> String {
        match self {
            GripperState::Unknown => "unknown (no telemetry)".into(),
            GripperState::Open => "open".into(),
            GripperState::Closed => "closed".into(),
            GripperState::Gripping => "GRIPPING".into(),
            GripperState::Opening => "opening".into(),
            GripperState::Closing => "closing".into(),
            GripperState::Between(mm) => format!("at {mm:.1} mm"),
        }
    }
}

/// The spindle as commanded and measured.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum SpindleState {
    Unknown,
    Off,
    /// Commanded off, still turning (spinning down), rpm.
    SpinningDown(u16),
    /// Commanded on: measured, commanded rpm.
    On(u16, f64),
}

/// `commanded`: the rpm the console sends (0 when off).
pub fn spindle_state(profile: &Profile, commanded: f64, measured: Option<u16>) -> Option<SpindleState> {
    profile.spindle.as_ref()?;
    Some(match measured {
        None => SpindleState::Unknown,
        Some(rpm) if commanded > 0.0 => SpindleState::On(rpm, commanded),
        Some(0) => SpindleState::Off,
        Some(rpm) => SpindleState::SpinningDown(rpm),
    })
}

impl SpindleState {
    pub fn text(self) -> String {
        match self {
            SpindleState::Unknown => "spindle unknown".into(),
            SpindleState::Off => "spindle off".into(),
            SpindleState::SpinningDown(rpm) => format!("spindle OFF, still {rpm} rpm"),
            SpindleState::On(rpm, set) => format!("spindle ON {rpm}/{set:.0} rpm"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_steady_tip_speed_is_measured_and_stillness_reads_zero() {
        let mut speed = TipSpeed::default();
        assert_eq!(speed.mm_s(), None);
        speed.update(0.0, Vec3::zeros());
        speed.update(0.1, Vec3::new(1.0, 0.0, 0.0));
        assert_eq!(speed.mm_s(), None, "0.1 s is too short to tell");
        let mut speed = TipSpeed::default();
        // 12 mm/s along a diagonal, a position every 20 ms for 2 s.
        let direction = Vec3::new(3.0, 4.0, 12.0) / 13.0;
        for k in 0..=100 {
            let t = f64::from(k) * 0.02;
            speed.update(t, Vec3::new(0.0, 0.0, 500.0) + direction * 12.0 * t);
        }
        approx::assert_relative_eq!(speed.mm_s().unwrap_or(0.0), 12.0, max_relative = 1e-9);
        // Stopped: once the window holds only the rest, zero.
        let rest = Vec3::new(0.0, 0.0, 500.0) + direction * 24.0;
        for k in 101..=130 {
            speed.update(f64::from(k) * 0.02, rest);
        }
        assert_eq!(speed.mm_s(), Some(0.0));
        // A second look at the same time changes nothing.
        let before = speed;
        speed.update(f64::from(130) * 0.02, Vec3::new(99.0, 0.0, 0.0));
        assert_eq!(speed, before);
    }

    #[test]
    fn the_speed_of_a_jittering_tip_at_rest_reads_zero() {
        // Fits every 0.1 s at rest, each off by up to 0.1 mm on every axis.
        let mut speed = TipSpeed::default();
        let mut noise = crate::pack::XorShift::new(7);
        for k in 0..200 {
            let jitter = Vec3::from_fn(|_, _| 0.2 * noise.uniform() - 0.1);
            speed.update(f64::from(k) * 0.1, Vec3::new(-80.0, 0.0, 578.0) + jitter);
            if k >= 3 {
                assert_eq!(speed.mm_s(), Some(0.0), "at {k}");
            }
        }
    }
}
