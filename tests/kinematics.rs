//! The robot model against its definitions: the literal product of n segment
//! transforms (seed eqs. 2-3), the literal chord sum (seed eq. 5), the continuous
//! arc, and finite differences. None of these references uses the closed forms.

use approx::assert_relative_eq;
use nalgebra::{Unit, Vector2, Vector6};
use proptest::prelude::*;
use std::f64::consts::PI;
use tendon::cables::{cable_jacobian, cable_lengths, section_crossing, shape_from_lengths, straight_lengths};
use tendon::kinematics::{
    BodyPoint, body, body_jacobian, disk_jacobian, disks, forward, pose_jacobian, section_pose, tool_pose,
};
use tendon::math::{Pose, Rotation, Vec3};
use tendon::motors::{arm_motors, from_counts, to_counts};
use tendon::profile::{Arm, Cable, Profile, Section};
use tendon::shape::{ArmShape, CABLES, DOF, SECTIONS};

fn profile() -> Profile {
    Profile::builtin().expect("the built-in profile is valid")
}

fn left(profile: &Profile) -> &Arm {
    profile.arm("left").expect("the built-in profile has a left arm")
}

/// One segment as the seed defines it: translate d/2 along z, rotate theta/n about
/// (-sin phi, cos phi, 0), translate d/2 along z.
fn segment(d: f64, theta: f64, phi: f64, n: u32) -> Pose {
    let axis = Unit::new_normalize(Vec3::new(-phi.sin(), phi.cos(), 0.0));
    let half = Pose::translation(0.0, 0.0, d / 2.0);
    half * Pose::from_parts(Default::default(), Rotation::from_axis_angle(&axis, theta / f64::from(n))) * half
}

/// Seed eq. (3): the literal product of every segment of every section.
fn reference_tool(arm: &Arm, shape: &ArmShape) -> Pose {
    let mut t = arm.t_robot_base;
    for (i, s) in arm.sections.iter().enumerate() {
        let one = segment(s.pitch(), shape.theta(i), shape.phi(i), s.segments);
        for _ in 0..s.segments {
            t *= one;
        }
    }
    t * arm.t_tip_tool
}

/// Seed eq. (5) summed over every segment each cable threads.
fn reference_cables(arm: &Arm, shape: &ArmShape) -> [f64; CABLES] {
    std::array::from_fn(|c| {
        let cable = &arm.cables[c];
        let hole = Vec3::new(cable.radius * cable.angle.cos(), cable.radius * cable.angle.sin(), 0.0);
        (0..=cable.section)
            .map(|i| {
                let s = &arm.sections[i];
                let d = s.pitch();
                let axis = Unit::new_normalize(Vec3::new(-shape.phi(i).sin(), shape.phi(i).cos(), 0.0));
                let r = Rotation::from_axis_angle(&axis, shape.theta(i) / f64::from(s.segments));
                let half = Vec3::new(0.0, 0.0, d / 2.0);
                let chord = half + r * (half + hole) - hole;
                chord.norm() * f64::from(s.segments)
            })
            .sum()
    })
}

fn shape_strategy() -> impl Strategy<Value = ArmShape> {
    let section = (0.0..(PI / 2.0), -PI..PI);
    [section.clone(), section.clone(), section].prop_map(|a| ArmShape::from_theta_phi([a[0], a[1], a[2]]))
}

fn assert_poses_close(a: &Pose, b: &Pose, mm: f64, rad: f64) {
    assert_relative_eq!(a.translation.vector, b.translation.vector, epsilon = mm);
    assert!(a.rotation.angle_to(&b.rotation) < rad, "rotations differ by {}", a.rotation.angle_to(&b.rotation));
}

proptest! {
    #[test]
    fn closed_form_equals_the_product_of_segments(shape in shape_strategy()) {
        let profile = profile();
        for arm in &profile.arms {
            assert_poses_close(&tool_pose(arm, &shape), &reference_tool(arm, &shape), 1e-9, 1e-12);
        }
    }

    #[test]
    fn closed_form_cables_equal_the_sum_of_chords(shape in shape_strategy()) {
        let profile = profile();
        let arm = left(&profile);
        let lengths = cable_lengths(arm, &shape);
        for (c, expected) in reference_cables(arm, &shape).into_iter().enumerate() {
            assert_relative_eq!(lengths[c], expected, epsilon = 1e-9);
        }
    }

    #[test]
    fn pose_jacobian_matches_central_differences(shape in shape_strategy()) {
        let profile = profile();
        let arm = left(&profile);
        let analytic = pose_jacobian(arm, &shape);
        let numeric = numeric_pose_jacobian(arm, &shape);
        assert_relative_eq!(analytic, numeric, epsilon = 1e-6);
    }

    #[test]
    fn cable_jacobian_matches_central_differences(shape in shape_strategy()) {
        let profile = profile();
        let arm = left(&profile);
        // Cable lengths are ~500 mm: h = 1e-5 keeps round-off (~1e-8) and truncation small.
        let h = 1e-5;
        let analytic = cable_jacobian(arm, &shape);
        for k in 0..DOF {
            let step = Vector6::ith(k, h);
            let column = (cable_lengths(arm, &ArmShape(shape.0 + step)) - cable_lengths(arm, &ArmShape(shape.0 - step))) / (2.0 * h);
            assert_relative_eq!(analytic.column(k).into_owned(), column, epsilon = 1e-6);
        }
    }

    #[test]
    fn disk_jacobians_match_central_differences(shape in shape_strategy()) {
        let profile = profile();
        let arm = left(&profile);
        let h = 1e-6;
        let all = disks(arm, &shape);
        for k in [0, 1, 7, 14, 15, 20, 26, 27, 36] {
            let analytic = disk_jacobian(arm, &shape, all[k].index);
            for j in 0..DOF {
                let step = Vector6::ith(j, h);
                let plus = disks(arm, &ArmShape(shape.0 + step))[k].centre();
                let minus = disks(arm, &ArmShape(shape.0 - step))[k].centre();
                let column = (plus - minus) / (2.0 * h);
                assert_relative_eq!(analytic.column(j).into_owned(), column, epsilon = 1e-6);
            }
        }
    }

    #[test]
    fn tool_body_jacobians_match_central_differences(shape in shape_strategy()) {
        let profile = profile();
        let arm = left(&profile);
        let h = 1e-6;
        let spheres = body(arm, &shape);
        let tools: Vec<usize> = (0..spheres.len()).filter(|&k| matches!(spheres[k].point, BodyPoint::Tool { .. })).collect();
        prop_assert_eq!(tools.len(), 2);
        for k in tools {
            let analytic = body_jacobian(arm, &shape, spheres[k].point);
            for j in 0..DOF {
                let step = Vector6::ith(j, h);
                let column = (body(arm, &ArmShape(shape.0 + step))[k].centre - body(arm, &ArmShape(shape.0 - step))[k].centre) / (2.0 * h);
                assert_relative_eq!(analytic.column(j).into_owned(), column, epsilon = 1e-6);
            }
        }
        // The last tool sphere sits on the tool point.
        let tool = tool_pose(arm, &shape).translation.vector;
        assert_relative_eq!(spheres[spheres.len() - 1].centre.coords, tool, epsilon = 1e-12);
    }

    #[test]
    fn disk_centres_follow_the_segment_product(shape in shape_strategy()) {
        let profile = profile();
        let arm = left(&profile);
        let all = disks(arm, &shape);
        // Walk the literal segment product and visit every disk.
        let mut t = arm.t_robot_base;
        let mut k = 0;
        assert_relative_eq!(all[k].centre().coords, t.translation.vector, epsilon = 1e-9);
        for (i, s) in arm.sections.iter().enumerate() {
            let one = segment(s.pitch(), shape.theta(i), shape.phi(i), s.segments);
            for _ in 0..s.segments {
                t *= one;
                k += 1;
                assert_poses_close(&all[k].t_robot_disk, &t, 1e-9, 1e-12);
                assert_eq!(all[k].index.section, i);
            }
        }
        assert_eq!(k + 1, all.len());
    }

    #[test]
    fn measured_cables_give_back_the_shape_from_a_straight_guess(shape in shape_strategy()) {
        let profile = profile();
        let arm = left(&profile);
        let (found, residual) = shape_from_lengths(arm, &cable_lengths(arm, &shape), &ArmShape::straight());
        prop_assert!(residual < 1e-9, "residual {residual}");
        prop_assert!((found.0 - shape.0).norm() < 1e-7, "{found:?} vs {shape:?}");
        // Through the encoders: counts quantise the lengths, and the pose follows closely.
        let motors = arm_motors(&profile, arm).expect("every cable has a motor");
        let changes = cable_lengths(arm, &shape) - straight_lengths(arm);
        let measured = straight_lengths(arm) + from_counts(&motors, &to_counts(&motors, &changes));
        let (found, _) = shape_from_lengths(arm, &measured, &shape);
        let error = (tool_pose(arm, &found).translation.vector - tool_pose(arm, &shape).translation.vector).norm();
        // Half a count is about 1 um of cable; the fit amplifies it by the
        // tip's lever over the cables' radii (about 540 / 8 here), on nine cables.
        let resolution = 0.5 / motors[0].counts_per_mm().abs();
        let bound = resolution * 540.0 / 8.0 * 9.0;
        prop_assert!(error < bound, "tool {error} mm off through the encoders (bound {bound} mm)");
    }

    #[test]
    fn motor_counts_round_trip_to_the_encoder_resolution(shape in shape_strategy()) {
        let profile = profile();
        let arm = left(&profile);
        let motors = arm_motors(&profile, arm).expect("every cable has a motor");
        let changes = cable_lengths(arm, &shape) - straight_lengths(arm);
        let back = from_counts(&motors, &to_counts(&motors, &changes));
        for c in 0..CABLES {
            let resolution = 1.0 / motors[c].counts_per_mm().abs();
            prop_assert!((back[c] - changes[c]).abs() <= 0.5 * resolution + 1e-12);
        }
    }
}

/// Central differences: position rows from the tool point, angular rows from
/// log(R(q + h) R(q - h)^T) / 2h.
fn numeric_pose_jacobian(arm: &Arm, shape: &ArmShape) -> nalgebra::SMatrix<f64, 6, DOF> {
    let h = 1e-6;
    let mut out = nalgebra::SMatrix::<f64, 6, DOF>::zeros();
    for k in 0..DOF {
        let step = Vector6::ith(k, h);
        let plus = tool_pose(arm, &ArmShape(shape.0 + step));
        let minus = tool_pose(arm, &ArmShape(shape.0 - step));
        let velocity = (plus.translation.vector - minus.translation.vector) / (2.0 * h);
        let omega = (plus.rotation * minus.rotation.inverse()).scaled_axis() / (2.0 * h);
        out.fixed_view_mut::<3, 1>(0, k).copy_from(&velocity);
        out.fixed_view_mut::<3, 1>(3, k).copy_from(&omega);
    }
    out
}

#[test]
fn many_segments_approach_the_continuous_arc() {
    let length = 180.0;
    let segments = 20_000u32;
    let section =
        Section { length, segments, disk_radius: 20.0, hinge_width: 5.0, hinge_thickness: 1.0, theta_max: PI / 2.0 };
    for (theta, phi) in [(0.3, 0.0), (1.2, 2.0), (PI / 2.0, -2.5), (1e-3, 1.0)] {
        let uv = Vector2::new(theta * f64::cos(phi), theta * f64::sin(phi));
        let p = section_pose(length, f64::from(segments), uv).translation.vector;
        let arc =
            (length / theta) * Vec3::new((1.0 - theta.cos()) * phi.cos(), (1.0 - theta.cos()) * phi.sin(), theta.sin());
        // The segment chain cuts the arc's corners by O(d^2) per unit length.
        assert_relative_eq!(p, arc, epsilon = 1e-5);
        for beta in [0.0, 1.0, 2.5, -2.0] {
            let cable = Cable::new(0, 15.0, beta, 1);
            let change = section_crossing(&section, uv, &cable) - length;
            assert_relative_eq!(change, -cable.radius * theta * (beta - phi).cos(), epsilon = 1e-5);
        }
    }
}

#[test]
fn a_few_segments_are_not_the_arc() {
    // The model keeps the prototype's discreteness: one segment bent by 90 degrees
    // is two straight half-pitches, not an arc. This guards against a "closed form"
    // that silently became the continuous arc.
    let uv = Vector2::new(PI / 2.0, 0.0);
    let p = section_pose(100.0, 1.0, uv).translation.vector;
    // One segment: up d/2, turn 90 degrees, along d/2: (d/2, 0, d/2).
    assert_relative_eq!(p, Vec3::new(50.0, 0.0, 50.0), epsilon = 1e-12);
}

#[test]
fn straight_arm_is_exact_and_every_cable_has_its_straight_length() {
    let profile = profile();
    for arm in &profile.arms {
        let straight = ArmShape::straight();
        let tool = tool_pose(arm, &straight);
        let reach: f64 = arm.sections.iter().map(|s| s.length).sum::<f64>() + arm.t_tip_tool.translation.z;
        let expected = arm.t_robot_base.translation.vector + arm.t_robot_base.rotation * Vec3::new(0.0, 0.0, reach);
        assert_eq!(tool.translation.vector, expected);
        assert_eq!(tool.rotation, arm.t_robot_base.rotation);
        let lengths = cable_lengths(arm, &straight);
        assert_eq!(lengths, straight_lengths(arm));
        let base_cable_straight = arm.sections[0].length;
        assert_eq!(lengths[0], base_cable_straight);
        assert_eq!(lengths[8], arm.sections.iter().map(|s| s.length).sum::<f64>());
    }
}

#[test]
fn no_nan_at_or_near_zero_bending_and_jacobians_stay_right() {
    let profile = profile();
    let arm = left(&profile);
    for tiny in [0.0, 1e-300, 1e-150, 1e-12, 1e-8, 1e-5, 1e-3] {
        for phi in [0.0, 0.7, -2.9] {
            let shape = ArmShape::from_theta_phi([(tiny, phi), (tiny, phi + 1.0), (tiny, phi - 1.0)]);
            let frames = forward(arm, &shape);
            assert!(frames.tool.translation.vector.iter().all(|v| v.is_finite()));
            assert!(frames.tool.rotation.coords.iter().all(|v| v.is_finite()));
            let jp = pose_jacobian(arm, &shape);
            let jc = cable_jacobian(arm, &shape);
            assert!(jp.iter().chain(jc.iter()).all(|v| v.is_finite()), "NaN at theta = {tiny}");
            // Central differences straddle the straight arm here: they stay valid
            // because the model is smooth in (u, v) through it.
            assert_relative_eq!(jp, numeric_pose_jacobian(arm, &shape), epsilon = 1e-6);
        }
    }
}

#[test]
fn straight_arm_jacobian_has_the_closed_form_of_a_bent_beam() {
    // Derived by hand for the discrete chain: bending section i by du turns each of
    // its n ball joints (at heights (j - 1/2) d) by du/n, so its end moves by
    // sum_j (du/n)(L - (j - 1/2) d) = L/2 du, and everything above turns rigidly by
    // du about y, moving the tool by its height above the section's end.
    let profile = profile();
    let arm = left(&profile);
    let j = pose_jacobian(arm, &ArmShape::straight());
    let lengths: Vec<f64> = arm.sections.iter().map(|s| s.length).collect();
    let tool = arm.t_tip_tool.translation.z;
    for i in 0..SECTIONS {
        let above: f64 = lengths[i + 1..].iter().sum::<f64>() + tool;
        let dx = lengths[i] / 2.0 + above;
        assert_relative_eq!(j[(0, 2 * i)], dx, epsilon = 1e-9);
        assert_relative_eq!(j[(1, 2 * i + 1)], dx, epsilon = 1e-9);
        assert_relative_eq!(j[(4, 2 * i)], 1.0, epsilon = 1e-12); // du turns about +y
        assert_relative_eq!(j[(3, 2 * i + 1)], -1.0, epsilon = 1e-12); // dv turns about -x
    }
}

#[test]
fn bending_the_base_section_changes_the_outer_sections_cables() {
    let profile = profile();
    let arm = left(&profile);
    let straight = straight_lengths(arm);
    let base_only = ArmShape::from_theta_phi([(0.5, 0.3), (0.0, 0.0), (0.0, 0.0)]);
    let change = cable_lengths(arm, &base_only) - straight;
    for (c, cable) in arm.cables.iter().enumerate() {
        // Every cable threads the base section, so every cable feels it, by about
        // the continuum value -r theta cos(beta - phi); the discrete chain also
        // shortens the backbone by about L theta^2 / (8 n^2) = 0.03 mm here.
        let continuum = -cable.radius * 0.5 * (cable.angle - 0.3).cos();
        assert!(change[c].abs() > 0.1, "cable {c} (section {}) did not change: {}", cable.section, change[c]);
        assert_relative_eq!(change[c], continuum, epsilon = 0.05);
    }
    // The tip section bent alone leaves the inner sections' cables alone.
    let tip_only = ArmShape::from_theta_phi([(0.0, 0.0), (0.0, 0.0), (0.5, 0.3)]);
    let change = cable_lengths(arm, &tip_only) - straight;
    for (c, cable) in arm.cables.iter().enumerate() {
        if cable.section < 2 {
            assert_eq!(change[c], 0.0);
        } else {
            assert!(change[c].abs() > 1.0);
        }
    }
}

#[test]
fn cables_of_a_section_sum_to_its_shortening() {
    // Three cables 120 degrees apart at one radius: the cos(beta - phi) terms cancel,
    // so their mean change is exactly that of the backbone chord, L (cos y - 1) per section.
    let profile = profile();
    let arm = left(&profile);
    let shape = ArmShape::from_theta_phi([(1.0, 0.4), (0.6, -1.0), (1.3, 2.2)]);
    let change = cable_lengths(arm, &shape) - straight_lengths(arm);
    let backbone: Vec<f64> = arm
        .sections
        .iter()
        .enumerate()
        .map(|(i, s)| s.length * ((shape.theta(i) / (2.0 * f64::from(s.segments))).cos() - 1.0))
        .collect();
    for k in 0..SECTIONS {
        let mean = (change[3 * k] + change[3 * k + 1] + change[3 * k + 2]) / 3.0;
        let expected: f64 = backbone[..=k].iter().sum();
        assert_relative_eq!(mean, expected, epsilon = 1e-9);
    }
}

#[test]
fn cables_no_shape_can_explain_leave_a_residual() {
    let profile = profile();
    let arm = left(&profile);
    let shape = ArmShape::from_theta_phi([(0.3, 0.5), (0.2, -1.0), (0.4, 2.0)]);
    let mut lengths = cable_lengths(arm, &shape);
    // One tip cable 2 mm slack: the other eight still pin the shape down nearly.
    lengths[8] += 2.0;
    let (_, residual) = shape_from_lengths(arm, &lengths, &shape);
    assert!(residual > 0.1, "a slack cable must show, residual {residual}");
}
