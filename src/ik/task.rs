//! What the tool must do in each task mode: the error rows and their Jacobian.
//!
//! Rotation rows are scaled by a length (mm per rad) so that one weighted least
//! squares mixes millimetres and radians sensibly.

use super::{Mode, Target};
use crate::kinematics::{forward, pose_jacobian};
use crate::math::{Pose, Rotation, Vec3};
use crate::profile::Arm;
use crate::shape::{ArmShape, DOF, SECTIONS};
use nalgebra::{SMatrix, SVector};

/// Up to six task rows; modes with fewer leave the rest zero, which changes
/// nothing in a least-squares problem.
pub(super) type Rows = SMatrix<f64, 6, DOF>;

pub(super) struct Task {
    pub jacobian: Rows,
    pub error: SVector<f64, 6>,
    /// |target - tool| in mm.
    pub position_error: f64,
    /// The angle the mode constrains, rad: the whole rotation (pose, planar), the
    /// tool axis (axis), nothing (position).
    pub rotation_error: f64,
    /// Planar mode only: the part of the error no planar shape can remove, as the
    /// weighted sum (mm) and as its position (mm) and rotation (rad) parts.
    pub out_of_plane: f64,
    pub out_of_plane_position: f64,
    pub out_of_plane_angle: f64,
}

/// The rotation that takes `from` onto `to`, as a rotation vector in the robot frame.
fn rotation_error(from: &Rotation, to: &Rotation) -> Vec3 {
    (to * from.inverse()).scaled_axis()
}

/// The task's error rows at the shape whose tool is at `tool`, and the
/// directions the rotation rows measure along (as rows of a 3 x 3 matrix, the
/// rows a mode leaves out zero): a Task without its Jacobian.
struct Residual {
    error: SVector<f64, 6>,
    /// The position rows in the robot frame, as the rotation rows below.
    position_rows: SMatrix<f64, 3, 3>,
    rotation_rows: SMatrix<f64, 3, 3>,
    rotation_angle: f64,
    out_of_plane_position: f64,
    out_of_plane_angle: f64,
}

fn residual(mode: Mode, arm: &Arm, tool: &Pose, target: &Target, scale: f64) -> Residual {
    let position_error = target.position - tool.translation.vector;
    let mut error = SVector::<f64, 6>::zeros();
    let mut position_rows = SMatrix::<f64, 3, 3>::identity();
    let mut rotation_rows = SMatrix::<f64, 3, 3>::zeros();
    let (mut out_of_plane_position, mut out_of_plane_angle) = (0.0, 0.0);
    let rotation_angle;
    match mode {
        Mode::Position => {
            error.fixed_rows_mut::<3>(0).copy_from(&position_error);
            rotation_angle = 0.0;
        }
        Mode::Pose => {
            let w = rotation_error(&tool.rotation, &target.rotation);
            error.fixed_rows_mut::<3>(0).copy_from(&position_error);
            error.fixed_rows_mut::<3>(3).copy_from(&(w * scale));
            rotation_rows = SMatrix::identity();
            rotation_angle = w.norm();
        }
        Mode::Axis => {
            // Only the two rotations that tilt the tool axis; its roll is free.
            let axis = tool.rotation * Vec3::z();
            let wanted = target.axis();
            let w = crate::math::tilt_between(&axis, &wanted)
                .unwrap_or_else(|| tool.rotation * Vec3::x() * std::f64::consts::PI);
            error.fixed_rows_mut::<3>(0).copy_from(&position_error);
            for (row, basis) in [(0, tool.rotation * Vec3::x()), (1, tool.rotation * Vec3::y())] {
                rotation_rows.row_mut(row).copy_from(&basis.transpose());
                error[3 + row] = basis.dot(&w) * scale;
            }
            rotation_angle = w.norm();
        }
        Mode::Planar => {
            // In the base frame's xz plane: x, z and the rotation about y.
            let to_base = arm.t_robot_base.rotation.inverse();
            let w = to_base * rotation_error(&tool.rotation, &target.rotation);
            let e = to_base * position_error;
            let m = to_base.to_rotation_matrix().into_inner();
            position_rows = SMatrix::zeros();
            position_rows.row_mut(0).copy_from(&m.row(0));
            position_rows.row_mut(1).copy_from(&m.row(2));
            rotation_rows.row_mut(0).copy_from(&m.row(1));
            error[0] = e.x;
            error[1] = e.z;
            // The rotation row sits third, right after the two position rows.
            error[2] = w.y * scale;
            out_of_plane_position = e.y.abs();
            out_of_plane_angle = w.x.hypot(w.z);
            rotation_angle = w.norm();
        }
    }
    Residual { error, position_rows, rotation_rows, rotation_angle, out_of_plane_position, out_of_plane_angle }
}

/// The task's error rows alone, as in `task` (forward kinematics only, no Jacobian).
pub(super) fn error(mode: Mode, arm: &Arm, shape: &ArmShape, target: &Target, scale: f64) -> SVector<f64, 6> {
    residual(mode, arm, &forward(arm, shape).tool, target, scale).error
}

pub(super) fn task(mode: Mode, arm: &Arm, shape: &ArmShape, target: &Target, scale: f64) -> Task {
    let tool = forward(arm, shape).tool;
    let r = residual(mode, arm, &tool, target, scale);
    let full = pose_jacobian(arm, shape);
    let j_position = r.position_rows * full.fixed_rows::<3>(0);
    let j_rotation = r.rotation_rows * full.fixed_rows::<3>(3) * scale;
    let mut jacobian = Rows::zeros();
    if mode == Mode::Planar {
        jacobian.fixed_rows_mut::<2>(0).copy_from(&j_position.fixed_rows::<2>(0));
        jacobian.fixed_rows_mut::<1>(2).copy_from(&j_rotation.fixed_rows::<1>(0));
        // The phase angles stay at 0 or 180 degrees: v never moves.
        for i in 0..SECTIONS {
            jacobian.column_mut(2 * i + 1).fill(0.0);
        }
    } else {
        jacobian.fixed_rows_mut::<3>(0).copy_from(&j_position);
        jacobian.fixed_rows_mut::<3>(3).copy_from(&j_rotation);
    }
    Task {
        jacobian,
        error: r.error,
        position_error: (target.position - tool.translation.vector).norm(),
        rotation_error: r.rotation_angle,
        out_of_plane: r.out_of_plane_position.hypot(scale * r.out_of_plane_angle),
        out_of_plane_position: r.out_of_plane_position,
        out_of_plane_angle: r.out_of_plane_angle,
    }
}
