//! The checks every sample of a move passes before the move starts, along the
//! path it commands (its offset from where the motors are included): each
//! section within its bending limit, each cable within its travel, the arm
//! clear of every place the other arm will be while it moves, and, from the
//! timed counts themselves, every cable within its speed and acceleration.

use super::Move;
use crate::cables::{CableLengths, cable_lengths, straight_lengths};
use crate::kinematics::{Sphere, body};
use crate::math::deg;
use crate::profile::{Arm, Motor};
use crate::shape::{ArmShape, CABLES, SECTION_NAMES};

/// Samples of a move's geometry, mm of tip or cable travel apart.
pub const SPACING_MM: f64 = 0.5;
/// At most this many shapes stand for the other arm's path.
const OTHER_SHAPES: usize = 64;

/// Where the other arm will be while this one moves: its bodies along its
/// remaining path (only its rest shape when it is still), and how far any of
/// its spheres may be from the nearest kept one.
#[derive(Debug, Clone)]
pub struct Swept {
    pub name: String,
    pub bodies: Vec<Vec<Sphere>>,
    pub slack: f64,
}

impl Swept {
    /// The other arm at `shapes` (in order along its path).
    pub fn new(arm: &Arm, shapes: &[ArmShape]) -> Swept {
        let step = shapes.len().div_ceil(OTHER_SHAPES).max(1);
        let kept: Vec<&ArmShape> = shapes.iter().step_by(step).chain(shapes.last()).collect();
        let bodies: Vec<Vec<Sphere>> = kept.iter().map(|s| body(arm, s)).collect();
        // Between two kept shapes a sphere moves at most as far as it does
        // between them; half of that is the most it is from either.
        let mut slack = 0.0f64;
        for pair in bodies.windows(2) {
            for (a, b) in pair[0].iter().zip(&pair[1]) {
                slack = slack.max(0.5 * (a.centre - b.centre).norm());
            }
        }
        Swept { name: arm.name.clone(), bodies, slack }
    }
}

/// Why `shape` may not be passed through, if it may not.
pub fn check_shape(
    arm: &Arm,
    motors: &[&Motor; CABLES],
    shape: &ArmShape,
    other: Option<&Swept>,
    margin: f64,
) -> Result<(), String> {
    check_commanded(arm, motors, shape, &(cable_lengths(arm, shape) - straight_lengths(arm)), other, margin)
}

/// Why the arm may not be commanded the cable changes `change` (mm from
/// straight), which make `shape`, if it may not.
pub fn check_commanded(
    arm: &Arm,
    motors: &[&Motor; CABLES],
    shape: &ArmShape,
    change: &CableLengths,
    other: Option<&Swept>,
    margin: f64,
) -> Result<(), String> {
    bending(arm, shape)?;
    travel(motors, change)?;
    if let Some(other) = other {
        let mine = body(arm, shape);
        let least = other.bodies.iter().map(|b| gap(&mine, b)).fold(f64::INFINITY, f64::min);
        let inside = least - margin - other.slack;
        if inside < -1e-6 {
            return Err(format!(
                "on the way the arm would come {:.1} mm inside the clearance margin to the {} arm",
                -inside, other.name
            ));
        }
    }
    Ok(())
}

/// Every section within its bending limit.
pub fn bending(arm: &Arm, shape: &ArmShape) -> Result<(), String> {
    for (i, (section, name)) in arm.sections.iter().zip(SECTION_NAMES).enumerate() {
        let limit = section.theta_max;
        if shape.theta(i) > limit * (1.0 + 1e-9) {
            return Err(format!(
                "the {name} section would bend to {:.1} degrees, past its limit of {:.1}",
                deg(shape.theta(i)),
                deg(limit)
            ));
        }
    }
    Ok(())
}

/// Every cable's change from straight (mm) within its motor's travel.
pub fn travel(motors: &[&Motor; CABLES], change: &CableLengths) -> Result<(), String> {
    for c in 0..CABLES {
        if !motors[c].within_travel(change[c]) {
            return Err(format!(
                "cable {} (motor {}) would pass its travel limit ({:+.1} mm of {:+.0} to {:+.0})",
                c + 1,
                motors[c].id,
                change[c],
                motors[c].travel[0],
                motors[c].travel[1]
            ));
        }
    }
    Ok(())
}

/// The least distance between two bodies' spheres beyond their radii, mm.
pub fn gap(a: &[Sphere], b: &[Sphere]) -> f64 {
    a.iter()
        .flat_map(|s| b.iter().map(move |o| (s.centre - o.centre).norm() - s.radius - o.radius))
        .fold(f64::INFINITY, f64::min)
}

/// Check every sample of `mv`: its shapes, then its timed counts against each
/// cable's speed and acceleration (a rounding allowance of one count per tick
/// is left to the wire).
pub fn check_move(
    arm: &Arm,
    motors: &[&Motor; CABLES],
    mv: &Move,
    other: Option<&Swept>,
    margin: f64,
) -> Result<(), String> {
    // Along the path commanded: the offset from where the motors are to the
    // move's first shape included.
    for (shape, change) in mv.commanded(arm, motors, SPACING_MM) {
        check_commanded(arm, motors, &shape, &change, other, margin)?;
    }
    let duration = mv.duration();
    if duration <= 0.0 {
        return Ok(());
    }
    // Time samples: a millisecond apart, like the stream, or finer for a
    // long move's sake at most 20000 of them.
    let n = ((duration / 0.001).ceil() as usize).clamp(2, 20_000);
    let dt = duration / n as f64;
    let at = |j: usize| mv.counts_at(arm, motors, mv.start + j as f64 * dt);
    let (mut before, mut now) = (at(0), at(1));
    let mut speed_before = [0.0f64; CABLES];
    for j in 1..=n {
        for c in 0..CABLES {
            let per_mm = motors[c].counts_per_mm().abs();
            let speed = (now[c] - before[c]) / dt / per_mm;
            let accel = (speed - speed_before[c]) / dt;
            if speed.abs() > motors[c].speed_limit * (1.0 + 1e-6) {
                return Err(format!(
                    "cable {} (motor {}) would run at {:.2} mm/s, above its limit of {} mm/s",
                    c + 1,
                    motors[c].id,
                    speed.abs(),
                    motors[c].speed_limit
                ));
            }
            if accel.abs() > motors[c].accel_limit * (1.0 + 1e-6) {
                return Err(format!(
                    "cable {} (motor {}) would accelerate at {:.0} mm/s^2, above its limit of {} mm/s^2",
                    c + 1,
                    motors[c].id,
                    accel.abs(),
                    motors[c].accel_limit
                ));
            }
            speed_before[c] = speed;
        }
        if j < n {
            before = now;
            now = at(j + 1);
        }
    }
    Ok(())
}
