//! Planning a sequence before anything moves, and its preflight.
//!
//! Every waypoint is solved by the incremental IK from the shape before it
//! (across stages and arms, the other arm held where it is as an obstacle).
//! Between solved shapes the arm follows the straight line in shape space (the
//! seed's eq. 12, in the singularity-free (u, v)), sampled every `sample_mm`.
//! Interpolation is not trusted blindly: wherever a sample's tip strays from the
//! drawn segment by more than the tolerance (or, in a cut, its axis from the
//! tool axis by more than half the 0.1 degree allowed), the segment's midpoint is
//! solved too and both halves are checked again.
//!
//! Every sample is then checked against the limits: cable travel, cable speed at
//! the stage's feed, the tool axis during cuts, and the clearance between the
//! arms. The first failure stops the plan and says where and why.

use super::{Act, Motion, Sequence, StageKind};
use crate::cables::{CableLengths, cable_lengths, straight_lengths};
use crate::ik::{Mode, Obstacle, Request, Settings, Target, solve};
use crate::kinematics::{body, tool_pose};
use crate::math::{Rotation, Vec3, deg};
use crate::motors::{arm_motors, to_counts};
use crate::profile::{Profile, Tool};
use crate::shape::{ArmShape, CABLES};
use std::fmt;

/// The spindle axis may stray this far from the tool axis during cuts, degrees.
pub const CUT_AXIS_LIMIT_DEG: f64 = 0.1;

/// One planned point of one arm's motion.
#[derive(Debug, Clone)]
pub struct PlanPoint {
    /// Seconds from the start of the sequence.
    pub time: f64,
    pub arm: usize,
    /// Index into the sequence's stages.
    pub stage: usize,
    pub motion: Motion,
    /// The point of the drawn path, and the tool axis asked for there.
    pub target: Vec3,
    pub axis: Vec3,
    pub shape: ArmShape,
    /// The tool point and axis of `shape`.
    pub tip: Vec3,
    pub tip_axis: Vec3,
    /// Distance from the tip to the drawn segment, mm.
    pub error: f64,
    /// Solved by the IK (a waypoint of the file, or one the refinement added),
    /// not interpolated.
    pub solved: bool,
    /// The file's waypoint this point is (1-based within its stage).
    pub waypoint: Option<usize>,
    pub cables: CableLengths,
    pub counts: [i64; CABLES],
}

/// An action at its time in the sequence.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Event {
    pub time: f64,
    pub stage: usize,
    pub act: Act,
}

/// Why the preflight failed, and where.
#[derive(Debug, Clone, PartialEq)]
pub struct Failure {
    pub source: String,
    pub line: usize,
    /// 1-based, with its name.
    pub stage: usize,
    pub stage_name: String,
    /// 1-based within the stage; `None` for the stage as a whole or between waypoints.
    pub waypoint: Option<usize>,
    pub reason: String,
}

impl fmt::Display for Failure {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}:{}: stage {} ({})", self.source, self.line, self.stage, self.stage_name)?;
        if let Some(w) = self.waypoint {
            write!(f, ", waypoint {w}")?;
        }
        write!(f, ": {}", self.reason)
    }
}

/// The largest cable speed of the plan.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct CableSpeed {
    pub mm_s: f64,
    pub arm: usize,
    /// 0-based cable of that arm.
    pub cable: usize,
}

#[derive(Debug, Clone)]
pub struct Plan {
    pub name: String,
    pub points: Vec<PlanPoint>,
    pub events: Vec<Event>,
    /// Empty when the preflight passed; else the first failure.
    pub failures: Vec<Failure>,
    pub total_time: f64,
    pub max_cable_speed: CableSpeed,
    /// Largest angle between the tool axis and the sequence's tool axis during cuts, degrees.
    pub max_cut_axis_error: f64,
    /// Largest tip deviation from the drawn path: during cuts, elsewhere, mm.
    pub max_cut_deviation: f64,
    pub max_deviation: f64,
    /// Largest tip error at the solved points, mm.
    pub max_solved_error: f64,
    /// Smallest gap between the arms beyond the clearance margin, mm.
    pub min_clearance: f64,
    /// Waypoints of the file, and those the refinement added.
    pub waypoints: usize,
    pub inserted: usize,
    /// Where each arm ends.
    pub end_shapes: Vec<ArmShape>,
}

impl Plan {
    pub fn passed(&self) -> bool {
        self.failures.is_empty()
    }
}

/// How to plan.
#[derive(Debug, Clone)]
pub struct Planner<'a> {
    pub profile: &'a Profile,
    pub settings: Settings,
    /// Largest distance between samples along the path, mm.
    pub sample_mm: f64,
    /// How many times a segment may be halved.
    pub max_depth: usize,
}

/// A solved point the arm passes through: its shape and what it was asked.
#[derive(Debug, Clone, Copy)]
struct Node {
    shape: ArmShape,
    target: Target,
}

/// What a stage's motion is checked against.
struct Rules {
    tolerance: f64,
    /// The axis the tool must keep, in cuts.
    cut_axis: Option<Vec3>,
}

impl<'a> Planner<'a> {
    pub fn new(profile: &'a Profile) -> Self {
        Planner { profile, settings: Settings::new(profile), sample_mm: 0.5, max_depth: 12 }
    }

    /// Plan `sequence` from the arms' home shapes.
    pub fn plan(&self, sequence: &Sequence) -> Plan {
        let start: Vec<ArmShape> = self.profile.arms.iter().map(|a| a.home).collect();
        self.plan_from(sequence, &start)
    }

    /// Plan `sequence` with the arms starting at `start`.
    pub fn plan_from(&self, sequence: &Sequence, start: &[ArmShape]) -> Plan {
        let mut run = Run {
            planner: self,
            sequence,
            shapes: start.to_vec(),
            targets: self.profile.arms.iter().zip(start).map(|(a, s)| Target::from_pose(&tool_pose(a, s))).collect(),
            plan: Plan {
                name: sequence.name.clone(),
                points: Vec::new(),
                events: Vec::new(),
                failures: Vec::new(),
                total_time: 0.0,
                max_cable_speed: CableSpeed::default(),
                max_cut_axis_error: 0.0,
                max_cut_deviation: 0.0,
                max_deviation: 0.0,
                max_solved_error: 0.0,
                min_clearance: f64::INFINITY,
                waypoints: 0,
                inserted: 0,
                end_shapes: Vec::new(),
            },
            time: 0.0,
            too_fast: None,
            worst_ratio: 0.0,
        };
        for index in 0..sequence.stages.len() {
            if let Err(failure) = run.stage(index) {
                run.plan.failures.push(*failure);
                break;
            }
        }
        run.plan.total_time = run.time;
        run.plan.end_shapes = run.shapes;
        run.plan
    }
}

struct Run<'p, 'a> {
    planner: &'p Planner<'a>,
    sequence: &'p Sequence,
    shapes: Vec<ArmShape>,
    targets: Vec<Target>,
    plan: Plan,
    time: f64,
    /// The stage's first cable too fast (where, which cable), and the largest
    /// ratio of cable speed to its limit in the stage: cable speeds scale with
    /// the feed, so feed / ratio is the feed that keeps every cable within.
    too_fast: Option<(usize, Option<usize>, String)>,
    worst_ratio: f64,
}

type Outcome = Result<(), Box<Failure>>;

impl Run<'_, '_> {
    fn fail(&self, index: usize, line: usize, waypoint: Option<usize>, reason: String) -> Box<Failure> {
        Box::new(Failure {
            source: self.sequence.source.clone(),
            line,
            stage: index + 1,
            stage_name: self.sequence.stages[index].name(),
            waypoint,
            reason,
        })
    }

    fn stage(&mut self, index: usize) -> Outcome {
        let stage = &self.sequence.stages[index];
        let profile = self.planner.profile;
        match &stage.kind {
            StageKind::Action(act) => {
                let duration = match *act {
                    Act::GripperOpen | Act::GripperClose => {
                        let Some(g) = &profile.gripper else {
                            return Err(self.fail(index, stage.line, None, "the profile has no gripper".into()));
                        };
                        // The gripper's cable travels between open and closed at its speed limit.
                        profile.motor(g.motor).map_or(1.0, |m| (g.closed - g.open).abs() / m.speed_limit)
                    }
                    Act::SpindleOn { rpm } => {
                        let Some(s) = &profile.spindle else {
                            return Err(self.fail(index, stage.line, None, "the profile has no spindle".into()));
                        };
                        if rpm > s.max_rpm {
                            let reason = format!("{rpm:.0} rpm is above the spindle's {:.0} rpm; lower it", s.max_rpm);
                            return Err(self.fail(index, stage.line, None, reason));
                        }
                        0.0
                    }
                    Act::SpindleOff => 0.0,
                    Act::Dwell { seconds } => seconds,
                };
                self.plan.events.push(Event { time: self.time, stage: index, act: *act });
                self.time += duration;
                Ok(())
            }
            StageKind::Motion { motion, arm, feed, waypoints, home } => {
                let Some(a) = profile.arms.iter().position(|x| &x.name == arm) else {
                    let reason = format!("unknown arm \"{arm}\"; the profile has {}", profile.arm_names().join(", "));
                    return Err(self.fail(index, stage.line, None, reason));
                };
                let cut = *motion == Motion::Cut;
                let cut_axis = if cut { self.sequence.tool_axis } else { None };
                let rules = Rules {
                    tolerance: if cut { self.sequence.cut_tolerance } else { self.sequence.tolerance },
                    cut_axis,
                };
                let depth = if cut { self.sequence.cut_depth } else { 0.0 };
                for (k, w) in waypoints.iter().enumerate() {
                    let previous = self.targets[a];
                    let axis = w.axis.or(cut_axis);
                    if let (Some(asked), Some(keep)) = (w.axis, cut_axis)
                        && deg(asked.angle(&keep)) > CUT_AXIS_LIMIT_DEG
                    {
                        let reason = format!(
                            "its tool axis is {:.2} degrees from the sequence's tool_axis; a cut keeps within {CUT_AXIS_LIMIT_DEG}",
                            deg(asked.angle(&keep))
                        );
                        return Err(self.fail(index, w.line, Some(k + 1), reason));
                    }
                    let rotation = match axis {
                        // The least turn from the present axis: the roll the arm has is kept.
                        Some(axis) => least_turn(previous.axis(), axis) * previous.rotation,
                        None => previous.rotation,
                    };
                    // Cuts are drawn on the surface; the tool goes the cut depth into it.
                    let position = w.position + axis.unwrap_or(previous.axis()) * depth;
                    let target = Target { position, rotation };
                    self.segment(index, a, *motion, *feed, target, None, Some((k + 1, w.line)), &rules)?;
                    self.plan.waypoints += 1;
                }
                if *home {
                    let arm = &profile.arms[a];
                    let target = Target::from_pose(&tool_pose(arm, &arm.home));
                    self.segment(index, a, *motion, *feed, target, Some(arm.home), None, &rules)?;
                }
                if let Some((line, waypoint, cable)) = self.too_fast.take() {
                    let ratio = std::mem::take(&mut self.worst_ratio);
                    let reason = format!(
                        "{cable} at a feed of {feed} mm/s; lower the feed to {:.1} mm/s or less",
                        (feed / ratio * 10.0).floor() / 10.0
                    );
                    return Err(self.fail(index, line, waypoint, reason));
                }
                self.worst_ratio = 0.0;
                Ok(())
            }
        }
    }

    fn mode(&self, a: usize) -> Mode {
        if self.planner.profile.arms[a].tool == Tool::Grinder { Mode::Axis } else { Mode::Pose }
    }

    /// Solve `target` from `start` for arm `a`, the other arm held where it is.
    fn solve(&self, a: usize, start: ArmShape, target: Target) -> Result<ArmShape, String> {
        let profile = self.planner.profile;
        let arm = &profile.arms[a];
        let motors = arm_motors(profile, arm).ok_or("an arm without motors")?;
        let other =
            (0..self.shapes.len()).find(|&i| i != a).map(|i| Obstacle { arm: &profile.arms[i], shape: self.shapes[i] });
        let request = Request { arm, motors, start, target, mode: self.mode(a) };
        let solution = solve(&request, other.as_ref(), &self.planner.settings);
        if solution.reached {
            Ok(solution.shape)
        } else {
            Err(solution.limit.map_or_else(|| "not reached".into(), |l| l.to_string()))
        }
    }

    /// Move arm `a` from where it is to `target` (to `shape` exactly, if given),
    /// refining and sampling the way, and check every sample.
    #[allow(clippy::too_many_arguments)]
    fn segment(
        &mut self,
        index: usize,
        a: usize,
        motion: Motion,
        feed: f64,
        target: Target,
        shape: Option<ArmShape>,
        waypoint: Option<(usize, usize)>,
        rules: &Rules,
    ) -> Outcome {
        let line = waypoint.map_or(self.sequence.stages[index].line, |(_, l)| l);
        let start = Node { shape: self.shapes[a], target: self.targets[a] };
        let end_shape = match shape {
            Some(s) => s,
            None => self.solve(a, start.shape, target).map_err(|r| self.fail(index, line, waypoint.map(|w| w.0), r))?,
        };
        let end = Node { shape: end_shape, target };
        let mut nodes = vec![start];
        self.refine(a, start, end, rules, 0, &mut nodes)
            .map_err(|r| self.fail(index, line, waypoint.map(|w| w.0), format!("on the way there: {r}")))?;
        nodes.push(end);
        let (from, to) = (start.target.position, target.position);
        for (n, pair) in nodes.windows(2).enumerate() {
            let last = n + 2 == nodes.len();
            let at = (waypoint.map(|w| w.0), last);
            self.sample(index, a, motion, feed, pair[0], pair[1], (from, to), at, line, rules)?;
            if !last {
                self.plan.inserted += 1;
            }
        }
        self.shapes[a] = end.shape;
        self.targets[a] = target;
        Ok(())
    }

    /// Samples along the straight line in shape space from `a` to `b`.
    fn samples(&self, a: &Node, b: &Node) -> usize {
        let length = (b.target.position - a.target.position).norm();
        ((length / self.planner.sample_mm).ceil() as usize).max(1)
    }

    /// Insert solved midpoints until every sample keeps to the path.
    fn refine(
        &self,
        arm: usize,
        a: Node,
        b: Node,
        rules: &Rules,
        depth: usize,
        out: &mut Vec<Node>,
    ) -> Result<(), String> {
        let profile_arm = &self.planner.profile.arms[arm];
        let n = self.samples(&a, &b);
        let strays = (1..n).any(|j| {
            let f = j as f64 / n as f64;
            let pose = tool_pose(profile_arm, &lerp(&a.shape, &b.shape, f));
            let off = distance_to_segment(pose.translation.vector, a.target.position, b.target.position);
            let axis_off = rules.cut_axis.map_or(0.0, |keep| deg((pose.rotation * Vec3::z()).angle(&keep)));
            off > rules.tolerance || axis_off > 0.5 * CUT_AXIS_LIMIT_DEG
        });
        if !strays || depth >= self.planner.max_depth {
            return Ok(());
        }
        let middle = Target {
            position: 0.5 * (a.target.position + b.target.position),
            rotation: a.target.rotation.slerp(&b.target.rotation, 0.5),
        };
        let shape = self.solve(arm, lerp(&a.shape, &b.shape, 0.5), middle)?;
        let mid = Node { shape, target: middle };
        self.refine(arm, a, mid, rules, depth + 1, out)?;
        out.push(mid);
        self.refine(arm, mid, b, rules, depth + 1, out)
    }

    /// Sample the shape-space line from `a` to `b` at the feed, check each
    /// sample, and add them to the plan.
    #[allow(clippy::too_many_arguments)]
    fn sample(
        &mut self,
        index: usize,
        arm_index: usize,
        motion: Motion,
        feed: f64,
        a: Node,
        b: Node,
        drawn: (Vec3, Vec3),
        (waypoint, reaches): (Option<usize>, bool),
        line: usize,
        rules: &Rules,
    ) -> Outcome {
        let profile = self.planner.profile;
        let arm = &profile.arms[arm_index];
        let Some(motors) = arm_motors(profile, arm) else { return Ok(()) };
        let straight = straight_lengths(arm);
        let other = (0..self.shapes.len())
            .find(|&i| i != arm_index)
            .map(|i| (profile.arms[i].name.clone(), body(&profile.arms[i], &self.shapes[i])));
        let n = self.samples(&a, &b);
        let length = (b.target.position - a.target.position).norm();
        let mut before = cable_lengths(arm, &a.shape);
        // A pure turn has no length to feed along: it goes at the cables' limits.
        let end = cable_lengths(arm, &b.shape);
        let cable_time = (0..CABLES).map(|c| (end[c] - before[c]).abs() / motors[c].speed_limit).fold(0.0, f64::max);
        let duration = if length > 1e-9 { length / feed } else { cable_time };
        let dt = duration / n as f64;
        for j in 1..=n {
            let f = j as f64 / n as f64;
            let shape = lerp(&a.shape, &b.shape, f);
            let pose = tool_pose(arm, &shape);
            let tip = pose.translation.vector;
            let tip_axis = pose.rotation * Vec3::z();
            let target = a.target.position + (b.target.position - a.target.position) * f;
            let axis = a.target.rotation.slerp(&b.target.rotation, f) * Vec3::z();
            let cables = cable_lengths(arm, &shape);
            let solved = j == n;
            let is_waypoint = solved && reaches;
            let error =
                if solved { (tip - b.target.position).norm() } else { distance_to_segment(tip, drawn.0, drawn.1) };
            let fail = |s: &Self, why: String| s.fail(index, line, waypoint, why);
            let change = cables - straight;
            for c in 0..CABLES {
                let m = motors[c];
                if !m.within_travel(change[c]) {
                    let why =
                        format!("cable {} (motor {}) would pass its travel limit ({:+.1} mm)", c + 1, m.id, change[c]);
                    return Err(fail(self, why));
                }
                let speed = if dt > 0.0 { (cables[c] - before[c]).abs() / dt } else { 0.0 };
                if speed > self.plan.max_cable_speed.mm_s {
                    self.plan.max_cable_speed = CableSpeed { mm_s: speed, arm: arm_index, cable: c };
                }
                let ratio = speed / m.speed_limit;
                if ratio > 1.0 + 1e-9 && length > 1e-9 {
                    self.worst_ratio = self.worst_ratio.max(ratio);
                    if self.too_fast.is_none() {
                        let why = format!(
                            "cable {} (motor {}) would run at {speed:.1} mm/s, above its limit of {} mm/s,",
                            c + 1,
                            m.id,
                            m.speed_limit
                        );
                        self.too_fast = Some((line, waypoint, why));
                    }
                }
            }
            if let Some(keep) = rules.cut_axis {
                let off = deg(tip_axis.angle(&keep));
                self.plan.max_cut_axis_error = self.plan.max_cut_axis_error.max(off);
                if off > CUT_AXIS_LIMIT_DEG {
                    let why = format!(
                        "the spindle axis strays {off:.3} degrees from the tool axis (limit {CUT_AXIS_LIMIT_DEG})"
                    );
                    return Err(fail(self, why));
                }
            }
            if let Some((name, other)) = &other {
                let margin = profile.clearance_margin;
                let gap = body(arm, &shape)
                    .iter()
                    .flat_map(|s| {
                        other.iter().map(move |o| (s.centre - o.centre).norm() - s.radius - o.radius - margin)
                    })
                    .fold(f64::INFINITY, f64::min);
                self.plan.min_clearance = self.plan.min_clearance.min(gap);
                if gap < -1e-6 {
                    let why = format!("the arm comes {:.1} mm inside the clearance margin to the {name} arm", -gap);
                    return Err(fail(self, why));
                }
            }
            if solved {
                self.plan.max_solved_error = self.plan.max_solved_error.max(error);
            } else if motion == Motion::Cut {
                self.plan.max_cut_deviation = self.plan.max_cut_deviation.max(error);
            } else {
                self.plan.max_deviation = self.plan.max_deviation.max(error);
            }
            // The refinement halves a segment only so often: what it could not
            // straighten fails here.
            if !solved && error > rules.tolerance + 1e-9 {
                let why = format!(
                    "the tip strays {error:.3} mm from the drawn path on the way there (tolerance {} mm); add waypoints or \
                     loosen the tolerance",
                    rules.tolerance
                );
                return Err(fail(self, why));
            }
            self.time += dt;
            self.plan.points.push(PlanPoint {
                time: self.time,
                arm: arm_index,
                stage: index,
                motion,
                target,
                axis,
                shape,
                tip,
                tip_axis,
                error,
                solved,
                waypoint: if is_waypoint { waypoint } else { None },
                cables,
                counts: to_counts(&motors, &change),
            });
            before = cables;
        }
        Ok(())
    }
}

/// The smallest rotation taking unit `from` to unit `to`; half a turn about a
/// perpendicular when they are opposite (where `rotation_between` has none).
fn least_turn(from: Vec3, to: Vec3) -> Rotation {
    Rotation::rotation_between(&from, &to).unwrap_or_else(|| {
        let side = if from.x.abs() < 0.9 { Vec3::x() } else { Vec3::y() };
        let axis = nalgebra::Unit::new_normalize(from.cross(&side));
        Rotation::from_axis_angle(&axis, std::f64::consts::PI)
    })
}

/// The straight line in shape space (seed eq. 12, in (u, v)).
pub fn lerp(a: &ArmShape, b: &ArmShape, f: f64) -> ArmShape {
    ArmShape(a.0 + (b.0 - a.0) * f)
}

/// Distance from `p` to the segment from `a` to `b`.
pub fn distance_to_segment(p: Vec3, a: Vec3, b: Vec3) -> f64 {
    let ab = b - a;
    let length2 = ab.norm_squared();
    let t = if length2 > 0.0 { ((p - a).dot(&ab) / length2).clamp(0.0, 1.0) } else { 0.0 };
    (p - (a + ab * t)).norm()
}
