//! The one motion layer: every movement of an arm that is not a planned
//! sequence (a jog, home, the return to a plan) is a `Move`, the straight line
//! in (u, v) shape space between two shapes, timed so that every cable arrives
//! together and none exceeds its speed or acceleration limit, and checked at
//! every sample before it starts (bending, travel, clearance to the other arm).
//!
//! Motor positions are carried in fractional counts and rounded only on the wire.

pub mod check;
pub mod guard;
pub mod job;
pub mod ramp;
pub mod shortfall;

use crate::cables::{CableLengths, cable_lengths, shape_from_lengths, straight_lengths};
use crate::kinematics::tool_pose;
use crate::path::plan::lerp;
use crate::profile::{Arm, Motor};
use crate::shape::{ArmShape, CABLES};
use ramp::Ramp;

/// Every move is planned this far inside the limits, so that the sampling of
/// the cable lengths and the rounding to counts stay within them.
pub const MARGIN: f64 = 0.97;

/// Motor counts (fractional) of an arm's nine cables.
pub type Counts = [f64; CABLES];

/// The motor counts of `shape`'s cables.
pub fn counts_of(arm: &Arm, motors: &[&Motor; CABLES], straight: &CableLengths, shape: &ArmShape) -> Counts {
    let lengths = cable_lengths(arm, shape);
    std::array::from_fn(|c| (lengths[c] - straight[c]) * motors[c].counts_per_mm())
}

/// One arm's move from `from` to `to`.
#[derive(Debug, Clone, PartialEq)]
pub struct Move {
    pub from: ArmShape,
    pub to: ArmShape,
    /// Stream time at which it starts, s.
    pub start: f64,
    /// The path fraction over time.
    pub ramp: Ramp,
    /// Counts at the start less the counts of `from` (what a fit of measured
    /// cables leaves over), faded out along the move so that it starts exactly
    /// where the motors are and ends exactly on `to`.
    pub offset: Counts,
    /// The arm's straight cable lengths, kept for the stream.
    straight: CableLengths,
}

impl Move {
    /// The fastest move from `from` (where the motors are at `start_counts`) to
    /// `to` within every cable's speed limit times `speed_scale` and its
    /// acceleration limit.
    pub fn plan(
        arm: &Arm,
        motors: &[&Motor; CABLES],
        from: ArmShape,
        to: ArmShape,
        start_counts: Counts,
        speed_scale: f64,
    ) -> Move {
        let straight = straight_lengths(arm);
        let c0 = counts_of(arm, motors, &straight, &from);
        let offset: Counts = std::array::from_fn(|c| start_counts[c] - c0[c]);
        let n = samples(arm, &from, &to);
        let h = 1.0 / n as f64;
        // g(s), mm: each cable's commanded length change along the path, the
        // offset's fade included.
        let g = |s: f64| -> [f64; CABLES] {
            let l = cable_lengths(arm, &lerp(&from, &to, s));
            std::array::from_fn(|c| l[c] - straight[c] + (1.0 - s) * offset[c] / motors[c].counts_per_mm())
        };
        let values: Vec<[f64; CABLES]> = (0..=n).map(|j| g(j as f64 * h)).collect();
        let mut first = [0.0f64; CABLES];
        let mut second = [0.0f64; CABLES];
        for j in 0..n {
            for c in 0..CABLES {
                first[c] = first[c].max((values[j + 1][c] - values[j][c]).abs() / h);
                if j + 1 < n {
                    let d2 = values[j + 2][c] - 2.0 * values[j + 1][c] + values[j][c];
                    second[c] = second[c].max(d2.abs() / (h * h));
                }
            }
        }
        // Peak path speed V and acceleration A (path fractions per s, s^2):
        // |g'| V <= v and |g'| A + |g''| V^2 <= a for every cable.
        let mut speed = f64::INFINITY;
        for c in 0..CABLES {
            let (v, a) = (MARGIN * motors[c].speed_limit * speed_scale, MARGIN * motors[c].accel_limit);
            if first[c] > 1e-12 {
                speed = speed.min(v / first[c]);
            }
            if second[c] > 1e-12 {
                speed = speed.min((a / (2.0 * second[c])).sqrt());
            }
        }
        let mut accel = f64::INFINITY;
        for c in 0..CABLES {
            let a = MARGIN * motors[c].accel_limit;
            if first[c] > 1e-12 {
                accel = accel.min((a - second[c] * speed * speed).max(0.0) / first[c]);
            }
        }
        let moves = first.iter().any(|&f| f > 1e-12) && speed.is_finite() && accel.is_finite();
        let ramp = if moves { Ramp::new(1.0, speed, accel) } else { Ramp::new(0.0, 0.0, 0.0) };
        Move { from, to, start: 0.0, ramp, offset, straight }
    }

    pub fn duration(&self) -> f64 {
        self.ramp.duration()
    }

    pub fn end(&self) -> f64 {
        self.start + self.duration()
    }

    /// The path fraction at stream time `t`.
    pub fn fraction(&self, t: f64) -> f64 {
        if self.duration() <= 0.0 { 1.0 } else { self.ramp.at(t - self.start) }
    }

    pub fn shape_at(&self, t: f64) -> ArmShape {
        lerp(&self.from, &self.to, self.fraction(t))
    }

    /// The nine motors' commanded counts at stream time `t`.
    pub fn counts_at(&self, arm: &Arm, motors: &[&Motor; CABLES], t: f64) -> Counts {
        let s = self.fraction(t);
        let on_line = counts_of(arm, motors, &self.straight, &lerp(&self.from, &self.to, s));
        std::array::from_fn(|c| on_line[c] + (1.0 - s) * self.offset[c])
    }

    /// Where the move commands the arm, at most `spacing_mm` of tip or cable
    /// travel apart, both ends included: each sample's commanded cable
    /// changes from straight (mm, the offset's fade included), and the shape
    /// they make. While an offset is left, that is the shape fitted to the
    /// commanded cables, not the line's: the first move after arming starts
    /// where the motors are, which a stale or loose fit may put elsewhere.
    pub fn commanded(&self, arm: &Arm, motors: &[&Motor; CABLES], spacing_mm: f64) -> Vec<(ArmShape, CableLengths)> {
        let offset_mm: Counts = std::array::from_fn(|c| self.offset[c] / motors[c].counts_per_mm());
        let offset = offset_mm.iter().fold(0.0f64, |m, o| m.max(o.abs()));
        let n = along(arm, &self.from, &self.to, spacing_mm).max((offset / spacing_mm).ceil() as usize);
        let mut guess = self.from;
        (0..=n)
            .map(|j| {
                let s = j as f64 / n as f64;
                let line = lerp(&self.from, &self.to, s);
                let lengths = cable_lengths(arm, &line) + CableLengths::from_fn(|c, _| (1.0 - s) * offset_mm[c]);
                let shape = if (1.0 - s) * offset > 1e-9 {
                    // Warm-started from the last sample's fit, or the line.
                    let fit = shape_from_lengths(arm, &lengths, if j == 0 { &line } else { &guess }).0;
                    guess = fit;
                    fit
                } else {
                    line
                };
                (shape, lengths - self.straight)
            })
            .collect()
    }

    /// The shapes of `commanded`.
    pub fn shapes(&self, arm: &Arm, motors: &[&Motor; CABLES], spacing_mm: f64) -> Vec<ArmShape> {
        self.commanded(arm, motors, spacing_mm).into_iter().map(|(shape, _)| shape).collect()
    }
}

/// Samples of the path for its derivatives: enough that the chord slopes of the
/// cable lengths are their slopes.
fn samples(arm: &Arm, from: &ArmShape, to: &ArmShape) -> usize {
    along(arm, from, to, 0.1).clamp(16, 4000)
}

/// Intervals along the straight line from `from` to `to` so that neither the
/// tip nor any cable moves more than `spacing_mm` in one.
pub fn along(arm: &Arm, from: &ArmShape, to: &ArmShape, spacing_mm: f64) -> usize {
    let tip = (tool_pose(arm, to).translation.vector - tool_pose(arm, from).translation.vector).norm();
    let cables = (cable_lengths(arm, to) - cable_lengths(arm, from)).amax();
    // The tip of a curving path can travel further than its chord: the arm's
    // reach times the largest change of bend bounds it.
    let reach: f64 = arm.sections.iter().map(|s| s.length).sum::<f64>() + arm.t_tip_tool.translation.vector.norm();
    let arc = reach * (to.0 - from.0).amax();
    let longest = tip.max(cables).max(arc);
    ((longest / spacing_mm).ceil() as usize).clamp(1, 100_000)
}
