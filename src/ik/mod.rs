//! Incremental inverse kinematics: from the shape an arm has now to the shape that
//! puts its tool on a new target, in a few Gauss-Newton/SQP steps (see `step`),
//! each free step bent to follow the error's curvature (the geodesic
//! acceleration, `Solver::acceleration`).
//!
//! Continuity comes from starting at the current shape and damping every step:
//! among the shapes that reach the target, the solver walks to a near one, and the
//! (u, v) coordinates carry it smoothly through straight sections, where phi
//! leaps. The reference design solves each point from scratch with fmincon, and its
//! phase angles jump between quadrants (seed section 4.3, Fig. 9).
//!
//! A target that cannot be reached is never "solved" with a wrong shape: the
//! result is the best feasible shape found, the remaining error, and the limit
//! that stopped it.

mod clearance;
mod rest;
mod step;
mod task;

use crate::cables::{CableJacobian, CableLengths, cable_jacobian, cable_lengths, straight_lengths};
use crate::kinematics::{Sphere, body, body_jacobian};
use crate::math::{Pose, Rotation, Vec3};
use crate::profile::{Arm, Motor, MotorId, Profile};
use crate::shape::{ArmShape, CABLES, DOF, SECTION_NAMES, SECTIONS};
use clearance::{Pair, closest_pairs, tightest};
use nalgebra::{DVector, Vector2};
use std::fmt;
use std::str::FromStr;
use std::time::{Duration, Instant};
use step::{ArmBlock, FILLED, Program, Row};

/// What the tool must do.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    /// Position and orientation: 6 constraints.
    Pose,
    /// Position and the direction of the tool axis (its z axis): 5 constraints; the
    /// roll about the axis is free, as for the spinning grinder.
    Axis,
    /// Position only: 3 constraints.
    Position,
    /// Every section's phi held at 0 or 180 degrees (v = 0), the seed's constrained
    /// case: x, z and the rotation about y in the base frame's xz plane.
    Planar,
}

impl Mode {
    pub const NAMES: [&str; 4] = ["pose", "axis", "position", "planar"];

    pub fn name(self) -> &'static str {
        match self {
            Mode::Pose => "pose",
            Mode::Axis => "axis",
            Mode::Position => "position",
            Mode::Planar => "planar",
        }
    }
}

impl FromStr for Mode {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "pose" => Ok(Mode::Pose),
            "axis" => Ok(Mode::Axis),
            "position" => Ok(Mode::Position),
            "planar" => Ok(Mode::Planar),
            other => Err(format!("unknown mode \"{other}\"; use one of {}", Mode::NAMES.join(", "))),
        }
    }
}

/// A tool target in the robot frame. In axis mode only the direction of
/// `rotation * z` counts.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Target {
    pub position: Vec3,
    pub rotation: Rotation,
}

impl Target {
    pub fn from_pose(pose: &Pose) -> Self {
        Target { position: pose.translation.vector, rotation: pose.rotation }
    }

    /// A target whose tool axis points along `axis` (any length but zero).
    pub fn with_axis(position: Vec3, axis: Vec3) -> Option<Self> {
        // Scaled first, so that a huge axis does not overflow its norm.
        let largest = axis.amax();
        if !(largest.is_finite() && largest > 0.0) {
            return None;
        }
        let axis = axis / largest;
        let rotation = crate::math::rotation_between(&Vec3::z(), &(axis / axis.norm()))
            .unwrap_or_else(|| Rotation::from_axis_angle(&Vec3::x_axis(), std::f64::consts::PI));
        Some(Target { position, rotation })
    }

    /// The tool axis asked for, unit length.
    pub fn axis(&self) -> Vec3 {
        self.rotation * Vec3::z()
    }
}

/// How the solver works; `Settings::new` takes the profile's clearance margin.
#[derive(Debug, Clone, Copy)]
pub struct Settings {
    pub max_iterations: usize,
    /// Converged when the tool is this close, mm ...
    pub position_tolerance: f64,
    /// ... and this close in the angle the mode constrains, rad.
    pub rotation_tolerance: f64,
    /// lambda, mm^2 per rad^2: damping of the change of shape, in full while the
    /// error is 1 mm or more, in proportion below.
    pub damping: f64,
    /// mm per rad: the weight of rotation errors against position errors.
    pub rotation_scale: f64,
    /// Largest change of any shape coordinate in one step, rad (a free step is
    /// shortened to it, a convex program bounded by it; it shrinks while steps
    /// mislead and grows back).
    pub trust_region: f64,
    /// Least gap between the bodies (disks and tools) of the two arms beyond
    /// their radii, mm.
    pub clearance_margin: f64,
    /// Sphere pairs closer than this to the margin are linearised in a step, mm.
    pub clearance_activation: f64,
    /// If set, no cable may change by more than its speed limit times this, s.
    pub step_time: Option<f64>,
    /// Where the task leaves the shape free (axis and position modes), each step
    /// also descends the sum of the squared bend shares (theta / theta_max) by
    /// this much of its gradient in the task's null space, in full while the
    /// error is 1 mm or more, in proportion below; 0 turns it off (see `rest`).
    pub rest_gain: f64,
}

impl Settings {
    pub fn new(profile: &Profile) -> Self {
        Settings {
            max_iterations: 100,
            position_tolerance: 1e-6,
            rotation_tolerance: 1e-8,
            damping: 1e-2,
            rotation_scale: 100.0,
            trust_region: 0.15,
            clearance_margin: profile.clearance_margin,
            clearance_activation: 25.0,
            step_time: None,
            rest_gain: 0.02,
        }
    }
}

/// One arm to solve.
#[derive(Debug, Clone, Copy)]
pub struct Request<'a> {
    pub arm: &'a Arm,
    /// The motors of its nine cables, in cable order (for travel and speed limits).
    pub motors: [&'a Motor; CABLES],
    pub start: ArmShape,
    pub target: Target,
    pub mode: Mode,
}

/// The other arm, held where it is.
#[derive(Debug, Clone, Copy)]
pub struct Obstacle<'a> {
    pub arm: &'a Arm,
    pub shape: ArmShape,
}

/// What stopped the solver short of the target.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub enum Limit {
    Bending {
        section: usize,
    },
    CableTravel {
        cable: usize,
        motor: MotorId,
    },
    CableSpeed {
        cable: usize,
        motor: MotorId,
    },
    /// `distance_mm` is the surface distance d - r1 - r2 between the closest spheres (disks or tool).
    Clearance {
        distance_mm: f64,
        other: String,
    },
    /// Planar mode: the target lies off the arm's bending plane, by so much
    /// position and so much rotation.
    OutOfPlane {
        mm: f64,
        degrees: f64,
    },
    /// Planar mode from a shape that is not planar: the first section out of
    /// the plane, and its phi.
    StartNotPlanar {
        section: usize,
        phi_degrees: f64,
    },
    /// Nothing binds, yet the error does not shrink: outside the workspace, or a
    /// direction the arm cannot move in from here.
    OutOfReach,
    NotConverged {
        iterations: usize,
    },
}

impl fmt::Display for Limit {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Limit::Bending { section } => write!(f, "{} section at bending limit", SECTION_NAMES[*section]),
            Limit::CableTravel { cable, motor } => write!(f, "cable {} (motor {motor}) at its travel limit", cable + 1),
            Limit::CableSpeed { cable, motor } => write!(f, "cable {} (motor {motor}) at its speed limit", cable + 1),
            Limit::Clearance { distance_mm, other } if *distance_mm < 0.0 => {
                write!(f, "overlaps the {other} arm by {:.1} mm already; move it clear first", -distance_mm)
            }
            Limit::Clearance { distance_mm, other } => write!(f, "{distance_mm:.1} mm from {other} arm"),
            Limit::OutOfPlane { mm, degrees } => {
                write!(f, "target lies {mm:.2} mm and {degrees:.2} degrees off the arm's bending plane")
            }
            Limit::StartNotPlanar { section, phi_degrees } => write!(
                f,
                "planar mode needs every bent section's phi at 0 or +-180 degrees; the {} section's is {phi_degrees:.3}: home the arm or use another mode",
                SECTION_NAMES[*section]
            ),
            Limit::OutOfReach => write!(f, "target out of reach from this shape"),
            Limit::NotConverged { iterations } => write!(f, "not converged in {iterations} iterations"),
        }
    }
}

/// The solver's answer for one arm.
#[derive(Debug, Clone)]
pub struct Solution {
    /// The best feasible shape found: on the target when `reached`.
    pub shape: ArmShape,
    pub reached: bool,
    pub position_error: f64,
    pub rotation_error: f64,
    /// Why it stopped short; `None` when reached.
    pub limit: Option<Limit>,
    pub iterations: usize,
    /// Steps that needed the convex program (the rest were direct solves).
    pub convex_steps: usize,
    pub elapsed: Duration,
}

/// Solve one arm, keeping clear of `other` if given.
pub fn solve(request: &Request, other: Option<&Obstacle>, settings: &Settings) -> Solution {
    let mut out = run(&[*request], other, settings);
    out.swap_remove(0)
}

/// Solve both arms together, each keeping clear of the other as both move.
///
/// While the arms are far apart (no sphere pair within the clearance activation)
/// each is solved alone with the other held at its start, which is faster and
/// lets one arm reach its target while the other is stopped; if the two answers
/// then come too close, they are solved again together.
pub fn solve_pair(first: &Request, second: &Request, settings: &Settings) -> [Solution; 2] {
    let apart = |a: &ArmShape, b: &ArmShape, beyond: f64| {
        let (gap, _) = tightest(&body(first.arm, a), &body(second.arm, b), settings.clearance_margin, beyond);
        gap >= beyond
    };
    if apart(&first.start, &second.start, settings.clearance_activation) {
        let a = solve(first, Some(&Obstacle { arm: second.arm, shape: second.start }), settings);
        let b = solve(second, Some(&Obstacle { arm: first.arm, shape: first.start }), settings);
        if apart(&a.shape, &b.shape, 0.0) {
            return [a, b];
        }
    }
    let mut out = run(&[*first, *second], None, settings);
    let second = out.swap_remove(1);
    [out.swap_remove(0), second]
}

/// The state of one solved arm at one iterate.
struct Iterate {
    task: task::Task,
    lengths: CableLengths,
    cables: CableJacobian,
    body: Vec<Sphere>,
}

struct Solver<'a> {
    requests: &'a [Request<'a>],
    obstacle: Option<(Obstacle<'a>, Vec<Sphere>)>,
    settings: &'a Settings,
    straight: Vec<CableLengths>,
    start_lengths: Vec<CableLengths>,
    clearance: bool,
    /// The tightest gap at the start shapes (beyond the margin, mm).
    start_gap: f64,
}

impl Solver<'_> {
    fn evaluate(&self, shapes: &[ArmShape]) -> Vec<Iterate> {
        self.requests
            .iter()
            .zip(shapes)
            .map(|(r, shape)| Iterate {
                task: task::task(r.mode, r.arm, shape, &r.target, self.settings.rotation_scale),
                lengths: cable_lengths(r.arm, shape),
                cables: cable_jacobian(r.arm, shape),
                body: if self.clearance { body(r.arm, shape) } else { Vec::new() },
            })
            .collect()
    }

    fn converged(&self, r: &Request, it: &Iterate) -> bool {
        let t = &it.task;
        t.position_error <= self.settings.position_tolerance
            && t.rotation_error <= self.settings.rotation_tolerance
            && (r.mode != Mode::Planar || t.out_of_plane <= self.settings.position_tolerance)
    }

    fn speed_bound(&self, motor: &Motor) -> Option<f64> {
        self.settings.step_time.map(|dt| motor.speed_limit * dt)
    }

    /// The closest sphere pairs between the solved arms, or with the obstacle.
    fn pairs(&self, iterates: &[Iterate]) -> Vec<Pair> {
        if !self.clearance {
            return Vec::new();
        }
        let s = self.settings;
        let other: (Option<usize>, &[Sphere]) = match &self.obstacle {
            Some((_, d)) => (None, d),
            None => (Some(1), &iterates[1].body),
        };
        closest_pairs((0, &iterates[0].body), other, s.clearance_margin, s.clearance_activation, 12)
    }

    fn program(&self, shapes: &[ArmShape], iterates: &[Iterate], delta: f64) -> Program {
        let s = self.settings;
        let n = DOF * self.requests.len();
        let mut blocks = Vec::new();
        let mut rows = Vec::new();
        for (k, ((r, shape), it)) in self.requests.iter().zip(shapes).zip(iterates).enumerate() {
            let j = &it.task.jacobian;
            // Levenberg-Marquardt in the manner of Fan and Yuan: the damping shrinks
            // with the error (weighted, mm), so a near-singular shape still
            // converges fast, while a jog's first step is damped in full.
            let damping = s.damping * it.task.error.norm().min(1.0);
            let mut cones = Vec::new();
            for (i, section) in r.arm.sections.iter().enumerate() {
                cones.push((shape.uv(i), section.theta_max));
            }
            let fixed = if r.mode == Mode::Planar { (0..SECTIONS).map(|i| 2 * i + 1).collect() } else { Vec::new() };
            // The damping pulls the step towards the null-space step rather than
            // towards no change (a small share of the trust region at most, so
            // the task's own step keeps the room).
            // (Below a micro-gain it moves nothing worth the solve.)
            let gain = s.rest_gain * it.task.error.norm().min(1.0);
            let gain = if gain < 1e-6 { 0.0 } else { gain };
            let mut preferred = rest::null_step(r.mode, r.arm, shape, j, gain);
            if preferred.amax() > 0.25 * delta {
                preferred *= 0.25 * delta / preferred.amax();
            }
            let damping = damping.max(1e-14);
            blocks.push(ArmBlock {
                hessian: j.transpose() * j + nalgebra::SMatrix::<f64, DOF, DOF>::identity() * damping,
                gradient: j.transpose() * it.task.error + preferred * damping,
                preferred,
                cones,
                fixed,
            });
            // Cable rows that can bind within the trust region.
            let change = it.lengths - self.straight[k];
            let moved = it.lengths - self.start_lengths[k];
            for c in 0..CABLES {
                let jc = it.cables.row(c);
                let reach = jc.abs().sum() * delta;
                let motor = r.motors[c];
                let mut bounds = vec![(motor.travel[1] - change[c], motor.travel[0] - change[c])];
                if let Some(v) = self.speed_bound(motor) {
                    bounds.push((v - moved[c], -v - moved[c]));
                }
                for (upper, lower) in bounds {
                    // jc d <= upper and jc d >= lower.
                    if upper <= reach {
                        rows.push(Row { a: spread(n, k, &jc.transpose()), b: upper.max(0.0) });
                    }
                    if -lower <= reach {
                        rows.push(Row { a: -spread(n, k, &jc.transpose()), b: (-lower).max(0.0) });
                    }
                }
            }
        }
        for pair in self.pairs(iterates) {
            // gap + n^T (dc_a - dc_b) >= buffer, so a step cannot cut the corner.
            let buffer = (0.5 * pair.gap).clamp(0.0, 0.01);
            let ja = body_jacobian(self.requests[pair.a].arm, &shapes[pair.a], pair.point_a);
            let mut a = -spread(n, pair.a, &(ja.transpose() * pair.normal));
            if let Some(b) = pair.b {
                let jb = body_jacobian(self.requests[b].arm, &shapes[b], pair.point_b);
                a += spread(n, b, &(jb.transpose() * pair.normal));
            }
            rows.push(Row { a, b: (pair.gap - buffer).max(0.0) });
        }
        Program { blocks, rows, trust_region: delta }
    }

    /// The limit the shapes violate, if any; every returned shape passes this.
    fn violation(&self, shapes: &[ArmShape], iterates: &[Iterate]) -> Option<(usize, Limit)> {
        for (k, ((r, shape), it)) in self.requests.iter().zip(shapes).zip(iterates).enumerate() {
            for (i, section) in r.arm.sections.iter().enumerate() {
                if shape.theta(i) > section.theta_max * (1.0 + 1e-12) {
                    return Some((k, Limit::Bending { section: i }));
                }
            }
            let change = it.lengths - self.straight[k];
            let moved = it.lengths - self.start_lengths[k];
            for c in 0..CABLES {
                let motor = r.motors[c];
                if !motor.within_travel(change[c]) {
                    return Some((k, Limit::CableTravel { cable: c, motor: motor.id }));
                }
                if self.speed_bound(motor).is_some_and(|v| moved[c].abs() > v + 1e-9) {
                    return Some((k, Limit::CableSpeed { cable: c, motor: motor.id }));
                }
            }
        }
        // A start that already overlaps may only move to overlap less.
        let (gap, distance) = self.tightest(iterates)?;
        (gap < self.start_gap.min(0.0) - 1e-9)
            .then(|| (0, Limit::Clearance { distance_mm: distance, other: self.other_name(0) }))
    }

    fn tightest(&self, iterates: &[Iterate]) -> Option<(f64, f64)> {
        if !self.clearance {
            return None;
        }
        let other = match &self.obstacle {
            Some((_, d)) => d.as_slice(),
            None => iterates[1].body.as_slice(),
        };
        Some(tightest(&iterates[0].body, other, self.settings.clearance_margin, self.settings.clearance_activation))
    }

    fn other_name(&self, k: usize) -> String {
        match (&self.obstacle, k) {
            (Some((o, _)), _) => o.arm.name.clone(),
            (None, 0) => self.requests.get(1).map_or_else(String::new, |r| r.arm.name.clone()),
            (None, _) => self.requests[0].arm.name.clone(),
        }
    }

    /// The bend of one straight section's coordinate that leaves the least error,
    /// sized for the error (pulling in by e needs a bend of about sqrt(2 e / L)).
    fn escape(&self, shapes: &[ArmShape], iterates: &[Iterate]) -> Option<DVector<f64>> {
        let n = DOF * self.requests.len();
        let mut best: Option<(f64, DVector<f64>)> = None;
        for (k, (r, it)) in self.requests.iter().zip(iterates).enumerate() {
            let reach: f64 = r.arm.sections.iter().map(|s| s.length).sum();
            let size = (2.0 * it.task.position_error / reach).sqrt().clamp(1e-6, self.settings.trust_region);
            for j in 0..DOF {
                let planar_v = r.mode == Mode::Planar && j % 2 == 1;
                if planar_v || shapes[k].theta(j / 2) > size {
                    continue;
                }
                for sign in [1.0, -1.0] {
                    let mut step = DVector::zeros(n);
                    step[DOF * k + j] = sign * size;
                    let trial: Vec<ArmShape> =
                        shapes.iter().enumerate().map(|(a, q)| ArmShape(q.0 + step.rows(DOF * a, DOF))).collect();
                    let c = cost(&self.evaluate(&trial));
                    if best.as_ref().is_none_or(|(b, _)| c < *b) {
                        best = Some((c, step));
                    }
                }
            }
        }
        best.map(|(_, step)| step)
    }

    /// The geodesic acceleration of a free step d (Transtrum and Sethna 2012,
    /// "Improvements to the Levenberg-Marquardt algorithm for nonlinear
    /// least-squares minimization", eqs. (14)-(16)): the second-order term a of
    /// the path q + t d + t^2 a / 2 along which the linearised error keeps
    /// falling as the straight step predicts, from the error's second
    /// directional derivative by a finite difference,
    ///
    ///   f_dd = 2 / h (-(e(q + h d) - e(q)) / h - J d),   a = -(H + mu I)^-1 J^T f_dd
    ///
    /// (e = target - tool, so the tool moves by -(e(q + h d) - e(q))). Near a
    /// straight arm, sideways and axial motion at a fixed orientation are
    /// second order in the bends: there the shapes that nearly reach a target
    /// lie along a curved valley, a straight step leaves it at once, and the
    /// trust region shrank to a fraction of a milliradian and crawled along it.
    /// `None` where the term is not small beside the step (2 |a| / |d| above
    /// 0.75, their alpha): the second-order model does not hold there either.
    fn acceleration(
        &self,
        shapes: &[ArmShape],
        iterates: &[Iterate],
        program: &Program,
        step: &DVector<f64>,
        extra: f64,
    ) -> Option<DVector<f64>> {
        const H: f64 = 0.1;
        let n = DOF * self.requests.len();
        let mut rhs = DVector::zeros(n);
        for (k, ((r, shape), it)) in self.requests.iter().zip(shapes).zip(iterates).enumerate() {
            let d = step.fixed_rows::<DOF>(DOF * k).into_owned();
            let probe = ArmShape(shape.0 + d * H);
            let moved = it.task.error - task::error(r.mode, r.arm, &probe, &r.target, self.settings.rotation_scale);
            let j = &it.task.jacobian;
            let second = (moved / H - j * d) * (2.0 / H);
            rhs.fixed_rows_mut::<DOF>(DOF * k).copy_from(&(-(j.transpose() * second)));
        }
        let a = program.solve_with(extra, &rhs);
        let fine = a.iter().all(|v| v.is_finite()) && 2.0 * a.norm() <= 0.75 * step.norm();
        fine.then_some(a)
    }

    /// Why arm `k` stopped short at this iterate: the constraint that is tight.
    fn diagnose(&self, k: usize, shape: &ArmShape, iterates: &[Iterate], stalled: bool, iterations: usize) -> Limit {
        let r = &self.requests[k];
        let it = &iterates[k];
        if r.mode == Mode::Planar && it.task.out_of_plane > self.settings.position_tolerance {
            let in_plane = it.task.error.norm();
            if in_plane <= self.settings.position_tolerance * 10.0 {
                let (mm, degrees) = (it.task.out_of_plane_position, it.task.out_of_plane_angle.to_degrees());
                return Limit::OutOfPlane { mm, degrees };
            }
        }
        if let Some((gap, distance)) = self.tightest(iterates)
            && gap < 0.25
        {
            return Limit::Clearance { distance_mm: distance, other: self.other_name(k) };
        }
        for i in (0..SECTIONS).rev() {
            if shape.theta(i) >= r.arm.sections[i].theta_max - 1e-6 {
                return Limit::Bending { section: i };
            }
        }
        let change = it.lengths - self.straight[k];
        let moved = it.lengths - self.start_lengths[k];
        for c in 0..CABLES {
            let motor = r.motors[c];
            if change[c] <= motor.travel[0] + 1e-4 || change[c] >= motor.travel[1] - 1e-4 {
                return Limit::CableTravel { cable: c, motor: motor.id };
            }
            if self.speed_bound(motor).is_some_and(|v| moved[c].abs() >= v - 1e-4) {
                return Limit::CableSpeed { cable: c, motor: motor.id };
            }
        }
        if stalled { Limit::OutOfReach } else { Limit::NotConverged { iterations } }
    }
}

/// The first section of `shape` out of the plane of phi = 0 or 180 degrees
/// (v = 0), if any. A measured planar shape carries rounding, so within a
/// microradian is planar; so is a section bent by less than 1e-5 rad whatever
/// its phi (the console keeps showing the phi it had when it was bent, and its
/// v moves the tool by a few micrometres at most).
fn off_plane(shape: &ArmShape) -> Option<usize> {
    (0..SECTIONS).find(|&i| shape.0[2 * i + 1].abs() > 1e-6 && shape.theta(i) > 1e-5)
}

/// A shape with every section's bend brought back inside its limit.
fn clamp_bending(arm: &Arm, mut q: nalgebra::Vector6<f64>) -> ArmShape {
    for (i, section) in arm.sections.iter().enumerate() {
        let uv = Vector2::new(q[2 * i], q[2 * i + 1]);
        if uv.norm() > section.theta_max {
            let clamped = uv * (section.theta_max / uv.norm());
            q[2 * i] = clamped.x;
            q[2 * i + 1] = clamped.y;
        }
    }
    ArmShape(q)
}

/// `v` placed in arm `k`'s block of a vector over all solved arms.
fn spread(n: usize, k: usize, v: &nalgebra::SVector<f64, DOF>) -> DVector<f64> {
    let mut out = DVector::zeros(n);
    out.rows_mut(DOF * k, DOF).copy_from(v);
    out
}

/// Whether the costs are settling on a value above zero: the target cannot be
/// reached from here. Towards a reachable target the error falls fast
/// (quadratically at the end), or, where the arm must change its shape a long
/// way to roll its tool, slowly but at an undiminished pace; against a limit or
/// the workspace boundary it falls ever more slowly. So: three steps together
/// gained less than a tenth, less than the three before, and the gains, were
/// they to go on shrinking at that ratio, would not remove half of what is left.
/// (A fixed "less than a tenth" alone gave up on targets a few micrometres
/// away that were converging at 2 % a step.)
fn settling_short(history: &[f64]) -> bool {
    let n = history.len();
    if n < 7 {
        return false;
    }
    let (now, before, earlier) = (history[n - 1], history[n - 4], history[n - 7]);
    let gain = before - now;
    let previous = earlier - before;
    if gain >= 0.1 * before || previous <= 0.0 {
        return false;
    }
    let ratio = gain / previous;
    ratio < 1.0 && gain * ratio / (1.0 - ratio) < 0.5 * now
}

fn cost(iterates: &[Iterate]) -> f64 {
    iterates.iter().map(|it| it.task.error.norm_squared()).sum()
}

fn run(requests: &[Request], obstacle: Option<&Obstacle>, settings: &Settings) -> Vec<Solution> {
    let started = Instant::now();
    let mut solver = Solver {
        requests,
        obstacle: obstacle.map(|o| (*o, body(o.arm, &o.shape))),
        settings,
        straight: requests.iter().map(|r| straight_lengths(r.arm)).collect(),
        start_lengths: requests.iter().map(|r| cable_lengths(r.arm, &r.start)).collect(),
        clearance: obstacle.is_some() || requests.len() > 1,
        start_gap: f64::INFINITY,
    };
    let mut shapes: Vec<ArmShape> = requests
        .iter()
        .map(|r| {
            let mut q = r.start;
            if r.mode == Mode::Planar && off_plane(&r.start).is_none() {
                (0..SECTIONS).for_each(|i| q.0[2 * i + 1] = 0.0);
            }
            q
        })
        .collect();
    let mut iterates = solver.evaluate(&shapes);
    solver.start_gap = solver.tightest(&iterates).map_or(f64::INFINITY, |(gap, _)| gap);
    let finish = |shapes: &[ArmShape], iterates: &[Iterate], limits: Vec<Option<Limit>>, n: usize, convex: usize| {
        shapes
            .iter()
            .zip(iterates)
            .zip(limits)
            .map(|((shape, it), limit)| Solution {
                shape: *shape,
                reached: limit.is_none(),
                position_error: it.task.position_error,
                rotation_error: it.task.rotation_error,
                limit,
                iterations: n,
                convex_steps: convex,
                elapsed: started.elapsed(),
            })
            .collect::<Vec<_>>()
    };
    let not_planar = |r: &Request| {
        (r.mode == Mode::Planar)
            .then(|| off_plane(&r.start))
            .flatten()
            .map(|section| Limit::StartNotPlanar { section, phi_degrees: r.start.phi(section).to_degrees() })
    };
    if requests.iter().any(|r| not_planar(r).is_some()) {
        let limits = requests.iter().map(not_planar).collect();
        return finish(&shapes, &iterates, limits, 0, 0);
    }

    let mut iterations = 0;
    let mut convex_steps = 0;
    // The best shapes seen: an escape from a saddle may lead nowhere better.
    let mut best = (cost(&iterates), shapes.clone());
    let mut best_at = 0;
    let mut history = vec![cost(&iterates)];
    let mut escapes = 0;
    let mut stalled = false;
    // The trust region shrinks when the linearisation misled a step and grows
    // back when a full step was taken.
    let mut trust = settings.trust_region;
    let mut blocked: Option<(usize, Limit)> = None;
    loop {
        if requests.iter().zip(&iterates).all(|(r, it)| solver.converged(r, it)) {
            break;
        }
        if iterations == settings.max_iterations || stalled || blocked.is_some() {
            break;
        }
        iterations += 1;
        let before = cost(&iterates);
        let program = solver.program(&shapes, &iterates, trust);
        let (step, constrained, extra) = match program.step() {
            Ok((step, convex, extra)) => {
                convex_steps += usize::from(convex);
                (step, convex, extra)
            }
            Err(error) => {
                tracing::debug!(iterations, ?error, "ik: no step");
                stalled = true;
                continue;
            }
        };
        // A zero step from the convex program is a constrained optimum: done.
        if constrained && step.amax() < 1e-12 {
            stalled = true;
            continue;
        }
        // A zero free step short of the target is a saddle, such as pulling a
        // straight arm's tip in along its axis: bend out of it. The escape may
        // raise the error for a step; the next steps bring it down.
        // (The free step is the task's plus the preferred null-space one.)
        let saddle = !constrained && (&step - program.preferred()).amax() < 1e-12;
        let escape = if saddle && escapes < 2 { solver.escape(&shapes, &iterates) } else { None };
        let escaping = escape.is_some();
        escapes += usize::from(escaping);
        let step = escape.unwrap_or(step);
        let bend = if constrained || escaping {
            None
        } else {
            solver.acceleration(&shapes, &iterates, &program, &step, extra)
        };
        // The true (not linearised) limits must hold: where the full step crosses
        // one, bisect for the longest step that does not, so that the next step
        // starts at the limit. Where the error grows instead, the linearisation
        // misled: halve, and shrink the trust region.
        let take = |alpha: f64| {
            let candidate: Vec<ArmShape> = shapes
                .iter()
                .zip(requests)
                .enumerate()
                .map(|(k, (shape, r))| {
                    let mut d = step.rows(DOF * k, DOF) * alpha;
                    if let Some(a) = &bend {
                        d += a.rows(DOF * k, DOF) * (0.5 * alpha * alpha);
                    }
                    clamp_bending(r.arm, shape.0 + d)
                })
                .collect();
            let next = solver.evaluate(&candidate);
            let violation = solver.violation(&candidate, &next);
            (candidate, next, violation)
        };
        let mut alpha = 1.0;
        let mut accepted = None;
        let mut misled = false;
        for _ in 0..10 {
            let (candidate, next, violation) = take(alpha);
            if let Some(v) = violation {
                blocked = Some(v);
                let (mut feasible, mut infeasible) = (0.0, alpha);
                for _ in 0..12 {
                    let mid = 0.5 * (feasible + infeasible);
                    if take(mid).2.is_none() { feasible = mid } else { infeasible = mid }
                }
                if feasible == 0.0 {
                    break;
                }
                alpha = feasible;
                continue;
            }
            if escaping || cost(&next) <= before * (1.0 + 1e-12) {
                accepted = Some((candidate, next));
                break;
            }
            misled = true;
            alpha *= 0.5;
        }
        let trust_used = trust;
        trust = if misled {
            (trust * alpha).max(1e-6)
        } else if alpha == 1.0 && step.amax() >= FILLED * trust {
            (2.0 * trust).min(settings.trust_region)
        } else {
            trust
        };
        match accepted {
            Some((candidate, next)) => {
                blocked = None;
                let gain = if escaping { before } else { before - cost(&next) };
                shapes = candidate;
                iterates = next;
                if cost(&iterates) < best.0 {
                    if cost(&iterates) < best.0 * (1.0 - 1e-6) {
                        best_at = iterations;
                    }
                    best = (cost(&iterates), shapes.clone());
                }
                // An escape, or a useful step that the trust region cut short (the
                // arm is still travelling), starts the history afresh.
                // (A fitted step fills the region to `FILLED` only: at 0.99 here,
                // many of them neither counted as cut short nor let the region grow.)
                let travelling = !misled && alpha == 1.0 && step.amax() >= FILLED * trust_used && gain > 1e-3 * before;
                if escaping || travelling {
                    history.clear();
                }
                history.push(cost(&iterates));
                stalled = (!escaping && gain <= 0.0) || settling_short(&history);
                // Eight steps without a new best: an escape that leads back to
                // where it started (a target straight past a straight arm's reach).
                stalled |= iterations - best_at >= 8;
            }
            None => stalled = true,
        }
    }
    if best.0 < cost(&iterates) {
        shapes = best.1;
        iterates = solver.evaluate(&shapes);
    }
    let limits = requests
        .iter()
        .zip(&iterates)
        .enumerate()
        .map(|(k, (r, it))| {
            (!solver.converged(r, it)).then(|| {
                let found = solver.diagnose(k, &shapes[k], &iterates, stalled, iterations);
                // A limit the last step ran into explains better than "out of reach".
                match (&found, &blocked) {
                    (Limit::OutOfReach | Limit::NotConverged { .. }, Some((arm, limit))) if *arm == k => limit.clone(),
                    _ => found,
                }
            })
        })
        .collect();
    let out = finish(&shapes, &iterates, limits, iterations, convex_steps);
    for (r, s) in requests.iter().zip(&out) {
        tracing::debug!(
            arm = %r.arm.name,
            mode = r.mode.name(),
            reached = s.reached,
            limit = ?s.limit,
            iterations,
            convex_steps,
            position_error = s.position_error,
            elapsed_us = s.elapsed.as_secs_f64() * 1e6,
            "ik solved"
        );
    }
    out
}
