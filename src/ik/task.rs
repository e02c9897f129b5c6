//! What the tool must do in each task mode: the error rows and their Jacobian.
//!
//! Rotation rows are scaled by a length (mm per rad) so that one weighted least
//! squares mixes millimetres and radians sensibly.

use super::{Mode, Target};
use crate::kinematics::{forward, pose_jacobian};
use crate::math::{Rotation, Vec3};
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

pub(super) fn task(mode: Mode, arm: &Arm, shape: &ArmShape, target: &Target, scale: f64) -> Task {
    let tool = forward(arm, shape).tool;
    let full = pose_jacobian(arm, shape);
    let position_error = target.position - tool.translation.vector;
    let j_position = full.fixed_rows::<3>(0);
    let j_rotation = full.fixed_rows::<3>(3);
    let mut jacobian = Rows::zeros();
    let mut error = SVector::<f64, 6>::zeros();
    let mut out_of_plane = 0.0;
    let mut out_of_plane_position = 0.0;
    let mut out_of_plane_angle = 0.0;
    let rotation_angle;
    match mode {
        Mode::Position => {
            jacobian.fixed_rows_mut::<3>(0).copy_from(&j_position);
            error.fixed_rows_mut::<3>(0).copy_from(&position_error);
            rotation_angle = 0.0;
        }
        Mode::Pose => {
            let w = rotation_error(&tool.rotation, &target.rotation);
            jacobian.fixed_rows_mut::<3>(0).copy_from(&j_position);
            jacobian.fixed_rows_mut::<3>(3).copy_from(&(j_rotation * scale));
            error.fixed_rows_mut::<3>(0).copy_from(&position_error);
            error.fixed_rows_mut::<3>(3).copy_from(&(w * scale));
            rotation_angle = w.norm();
        }
        Mode::Axis => {
            // Only the two rotations that tilt the tool axis; its roll is free.
            let axis = tool.rotation * Vec3::z();
            let wanted = target.axis();
            let w = crate::math::tilt_between(&axis, &wanted)
                .unwrap_or_else(|| tool.rotation * Vec3::x() * std::f64::consts::PI);
            jacobian.fixed_rows_mut::<3>(0).copy_from(&j_position);
            error.fixed_rows_mut::<3>(0).copy_from(&position_error);
            for (row, basis) in [(3, tool.rotation * Vec3::x()), (4, tool.rotation * Vec3::y())] {
                jacobian.row_mut(row).copy_from(&(basis.transpose() * j_rotation * scale));
                error[row] = basis.dot(&w) * scale;
            }
            rotation_angle = w.norm();
        }
        Mode::Planar => {
            // In the base frame's xz plane: x, z and the rotation about y.
            let to_base = arm.t_robot_base.rotation.inverse();
            let w = to_base * rotation_error(&tool.rotation, &target.rotation);
            let e = to_base * position_error;
            let jp = to_base.to_rotation_matrix().matrix() * j_position;
            let jr = to_base.to_rotation_matrix().matrix() * j_rotation;
            for (row, source, value) in [(0, jp.row(0), e.x), (1, jp.row(2), e.z)] {
                jacobian.row_mut(row).copy_from(&source);
                error[row] = value;
            }
            jacobian.row_mut(2).copy_from(&(jr.row(1) * scale));
            error[2] = w.y * scale;
            // The phase angles stay at 0 or 180 degrees: v never moves.
            for i in 0..SECTIONS {
                jacobian.column_mut(2 * i + 1).fill(0.0);
            }
            out_of_plane_position = e.y.abs();
            out_of_plane_angle = w.x.hypot(w.z);
            out_of_plane = out_of_plane_position.hypot(scale * out_of_plane_angle);
            rotation_angle = w.norm();
        }
    }
    Task {
        jacobian,
        error,
        position_error: position_error.norm(),
        rotation_error: rotation_angle,
        out_of_plane,
        out_of_plane_position,
        out_of_plane_angle,
    }
}
