//! Forward kinematics of one arm (seed section 3.1, eqs. 1-4) and its pose Jacobian.
//!
//! A section of n identical segments, each "translate d/2 along z, rotate theta/n
//! about the bending axis a = (-sin phi, cos phi, 0), translate d/2", is in closed
//! form a rotation by theta about a and a displacement
//!
//!   p = rho(theta) * Rot(a, theta/2) * z,   rho = d sin(theta/2) / tan(theta/(2n))
//!
//! (the chord from the first disk to the last, which leans by half the bend).
//! Written with x = theta/2, y = theta/(2n) and L = n d, rho = L sinc(x) / tanc(y),
//! and with the bending vector (u, v) = theta (cos phi, sin phi):
//!
//!   p = rho (sinc(x) u / 2, sinc(x) v / 2, cos x),   rotation vector w = (-v, u, 0).
//!
//! Every term is smooth in (u, v) through the straight arm, and the cost does not
//! grow with n.

use crate::math::{Point, Pose, Rotation, Vec3, sinc, sinc_slope_over_z, so3_left_jacobian, tanc, tanc_slope_over_z};
use crate::profile::Arm;
use crate::shape::{ArmShape, DOF, SECTIONS};
use nalgebra::{Quaternion, SMatrix, Translation3, Vector2};

/// The pose Jacobian: rows 0-2 the tool point's velocity (mm/rad), rows 3-5 the
/// tool's angular velocity (rad/rad), both in the robot frame; one column per
/// shape coordinate (u1, v1, u2, v2, u3, v3).
pub type PoseJacobian = SMatrix<f64, 6, DOF>;

/// Seed eqs. (1)-(3) for one section in closed form: the frame of its last disk in
/// the frame of its first. `segments` may be any count up to the section's own
/// (the frame of an intermediate disk is the same formula for j segments of the
/// same pitch and j/n of the bend).
pub fn section_pose(length: f64, segments: f64, uv: Vector2<f64>) -> Pose {
    let theta = uv.norm();
    let x = 0.5 * theta;
    let sx = sinc(x);
    let cx = x.cos();
    let rho = length * sx / tanc(x / segments);
    let half = 0.5 * sx;
    let position = Vec3::new(rho * half * uv.x, rho * half * uv.y, rho * cx);
    // Unit quaternion of the rotation by theta about a: (cos x, sin x * a), sin x * a = (sinc(x)/2) w.
    let rotation = Rotation::new_unchecked(Quaternion::new(cx, -half * uv.y, half * uv.x, 0.0));
    Pose::from_parts(Translation3::from(position), rotation)
}

/// A section's pose with the derivatives of its position and orientation with
/// respect to u and v, in the section's base frame.
struct SectionSlopes {
    pose: Pose,
    /// d(position)/du, d(position)/dv.
    dp: [Vec3; 2],
    /// Angular velocity per unit du, dv: dR/dq R^T = [omega]x.
    omega: [Vec3; 2],
}

fn section_slopes(big_l: f64, n: f64, uv: Vector2<f64>) -> SectionSlopes {
    let (u, v) = (uv.x, uv.y);
    let theta = uv.norm();
    let x = 0.5 * theta;
    let y = x / n;
    let sx = sinc(x);
    let cx = x.cos();
    let ty = tanc(y);
    // Everything below is a function of s = theta^2; ' is d/ds (dx/ds = 1/(8x), dy/ds = 1/(8 n^2 y)).
    let dsx = sinc_slope_over_z(x) / 8.0;
    let dty = tanc_slope_over_z(y) / (8.0 * n * n);
    let rho = big_l * sx / ty;
    let drho = big_l * (dsx / ty - sx * dty / (ty * ty));
    // p = (F u, F v, G)
    let f = 0.5 * rho * sx;
    let df = 0.5 * (drho * sx + rho * dsx);
    let dg = drho * cx - rho * sx / 8.0;
    let dp = [
        Vec3::new(f + 2.0 * u * u * df, 2.0 * u * v * df, 2.0 * u * dg),
        Vec3::new(2.0 * u * v * df, f + 2.0 * v * v * df, 2.0 * v * dg),
    ];
    // w = (-v, u, 0): dw/du = (0, 1, 0), dw/dv = (-1, 0, 0).
    let jl = so3_left_jacobian(&Vec3::new(-v, u, 0.0));
    let omega = [jl.column(1).into_owned(), -jl.column(0).into_owned()];
    SectionSlopes { pose: section_pose(big_l, n, uv), dp, omega }
}

/// Frames along one arm, all in the robot frame.
#[derive(Debug, Clone, Copy)]
pub struct ArmFrames {
    /// The first disk of each section (the last disk of the one below).
    pub section_base: [Pose; SECTIONS],
    /// The last disk of each section.
    pub section_end: [Pose; SECTIONS],
    /// The tool point (seed eq. 3 with the tool frame appended).
    pub tool: Pose,
}

/// Forward kinematics: base transform x section 1 x section 2 x section 3 x tool frame.
pub fn forward(arm: &Arm, shape: &ArmShape) -> ArmFrames {
    let mut section_base = [arm.t_robot_base; SECTIONS];
    let mut section_end = [arm.t_robot_base; SECTIONS];
    let mut t = arm.t_robot_base;
    for (i, section) in arm.sections.iter().enumerate() {
        section_base[i] = t;
        t *= section_pose(section.length, f64::from(section.segments), shape.uv(i));
        section_end[i] = t;
    }
    ArmFrames { section_base, section_end, tool: t * arm.t_tip_tool }
}

/// The tool pose in the robot frame.
pub fn tool_pose(arm: &Arm, shape: &ArmShape) -> Pose {
    forward(arm, shape).tool
}

/// The analytic pose Jacobian (see [`PoseJacobian`] for its layout).
pub fn pose_jacobian(arm: &Arm, shape: &ArmShape) -> PoseJacobian {
    let mut jacobian = PoseJacobian::zeros();
    let mut t = arm.t_robot_base;
    let slopes: [_; SECTIONS] = std::array::from_fn(|i| {
        let section = &arm.sections[i];
        let s = section_slopes(section.length, f64::from(section.segments), shape.uv(i));
        let base = t;
        t *= s.pose;
        (base, t.translation.vector, s)
    });
    let tool = (t * arm.t_tip_tool).translation.vector;
    for (i, (base, end, s)) in slopes.iter().enumerate() {
        for j in 0..2 {
            let omega = base.rotation * s.omega[j];
            let velocity = base.rotation * s.dp[j] + omega.cross(&(tool - end));
            let mut column = jacobian.column_mut(2 * i + j);
            column.fixed_rows_mut::<3>(0).copy_from(&velocity);
            column.fixed_rows_mut::<3>(3).copy_from(&omega);
        }
    }
    jacobian
}

/// The Jacobian of a disk centre's position (robot frame) with respect to the shape.
pub type PointJacobian = SMatrix<f64, 3, DOF>;

/// Where a disk sits: `section` (0 = base) and `segment`, the number of that
/// section's segments below it (0 is the section's first disk).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DiskIndex {
    pub section: usize,
    pub segment: u32,
}

/// d(disk centre)/d(shape), analytic. The disk j segments into section i sits at
/// the end of a section of j segments bent by j/n of section i's bend.
pub fn disk_jacobian(arm: &Arm, shape: &ArmShape, disk: DiskIndex) -> PointJacobian {
    let mut jacobian = PointJacobian::zeros();
    let mut t = arm.t_robot_base;
    let mut below = [(Pose::identity(), Vec3::zeros(), [Vec3::zeros(); 2], [Vec3::zeros(); 2]); SECTIONS];
    for (s, section) in arm.sections.iter().enumerate().take(disk.section) {
        let slopes = section_slopes(section.length, f64::from(section.segments), shape.uv(s));
        let base = t;
        t *= slopes.pose;
        below[s] = (base, t.translation.vector, slopes.dp, slopes.omega);
    }
    let section = &arm.sections[disk.section];
    let fraction = f64::from(disk.segment) / f64::from(section.segments);
    let partial = section_slopes(section.length * fraction, f64::from(disk.segment), shape.uv(disk.section) * fraction);
    let centre = (t * partial.pose).translation.vector;
    for (s, (base, end, dp, omega)) in below.iter().enumerate().take(disk.section) {
        for k in 0..2 {
            let w = base.rotation * omega[k];
            let column = base.rotation * dp[k] + w.cross(&(centre - end));
            jacobian.column_mut(2 * s + k).copy_from(&column);
        }
    }
    if disk.segment > 0 {
        for k in 0..2 {
            let column = t.rotation * partial.dp[k] * fraction;
            jacobian.column_mut(2 * disk.section + k).copy_from(&column);
        }
    }
    jacobian
}

/// One disk of the backbone, for drawing and for collision checks.
#[derive(Debug, Clone, Copy)]
pub struct Disk {
    /// The disk's centre and orientation in the robot frame.
    pub t_robot_disk: Pose,
    pub radius: f64,
    /// Where it sits along the arm.
    pub index: DiskIndex,
}

impl Disk {
    pub fn centre(&self) -> Point {
        Point::from(self.t_robot_disk.translation.vector)
    }
}

/// A point of the arm's body that the clearance between the arms watches: a disk,
/// or a point on the tool's body, `fraction` of the way from the last disk's
/// centre to the tool point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum BodyPoint {
    Disk(DiskIndex),
    Tool { fraction: f64 },
}

/// A sphere of the arm's body: a disk (as wide as the disk) or a piece of the tool.
#[derive(Debug, Clone, Copy)]
pub struct Sphere {
    pub centre: Point,
    pub radius: f64,
    pub point: BodyPoint,
    /// The section it moves with (0 = base), or SECTIONS for the tool.
    pub group: usize,
}

/// Where along the tool its spheres sit: they cover the tool's body from the
/// last disk to the tool point.
const TOOL_SPHERES: [f64; 2] = [0.5, 1.0];

/// The arm's body for collision checks: every disk, then the tool's spheres.
pub fn body(arm: &Arm, shape: &ArmShape) -> Vec<Sphere> {
    let all = disks(arm, shape);
    let last = all.last().map_or_else(|| Point::from(arm.t_robot_base.translation.vector), Disk::centre);
    let tool = Point::from(tool_pose(arm, shape).translation.vector);
    let mut out: Vec<Sphere> = all
        .iter()
        .map(|d| Sphere {
            centre: d.centre(),
            radius: d.radius,
            point: BodyPoint::Disk(d.index),
            group: d.index.section,
        })
        .collect();
    for fraction in TOOL_SPHERES {
        let centre = last + (tool - last) * fraction;
        out.push(Sphere { centre, radius: arm.tool_radius, point: BodyPoint::Tool { fraction }, group: SECTIONS });
    }
    out
}

/// d(point)/d(shape) for a point of the body. A tool point moves with the rigid
/// tip, so its velocity interpolates those of the last disk and the tool point.
pub fn body_jacobian(arm: &Arm, shape: &ArmShape, point: BodyPoint) -> PointJacobian {
    match point {
        BodyPoint::Disk(index) => disk_jacobian(arm, shape, index),
        BodyPoint::Tool { fraction } => {
            let last = SECTIONS - 1;
            let index = DiskIndex { section: last, segment: arm.sections[last].segments };
            let tool = pose_jacobian(arm, shape).fixed_rows::<3>(0).into_owned();
            disk_jacobian(arm, shape, index) * (1.0 - fraction) + tool * fraction
        }
    }
}

/// Every disk of the arm, base to tip: the base section's first disk, then each
/// section's n further disks (the last disk of a section is counted with it).
pub fn disks(arm: &Arm, shape: &ArmShape) -> Vec<Disk> {
    let total = 1 + arm.sections.iter().map(|s| s.segments as usize).sum::<usize>();
    let mut out = Vec::with_capacity(total);
    out.push(Disk {
        t_robot_disk: arm.t_robot_base,
        radius: arm.sections[0].disk_radius,
        index: DiskIndex { section: 0, segment: 0 },
    });
    let mut t = arm.t_robot_base;
    for (i, section) in arm.sections.iter().enumerate() {
        let n = f64::from(section.segments);
        let uv = shape.uv(i);
        for j in 1..=section.segments {
            let fraction = f64::from(j) / n;
            let pose = section_pose(section.length * fraction, f64::from(j), uv * fraction);
            let index = DiskIndex { section: i, segment: j };
            out.push(Disk { t_robot_disk: t * pose, radius: section.disk_radius, index });
        }
        t *= section_pose(section.length, n, uv);
    }
    out
}
