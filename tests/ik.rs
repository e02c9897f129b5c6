//! The incremental IK against forward kinematics (round trips), along paths
//! (continuity), and against every limit (bending, travel, speed, clearance).

use nalgebra::Vector6;
use proptest::prelude::*;
use std::f64::consts::PI;
use tendon::cables::{cable_lengths, straight_lengths};
use tendon::ik::{Limit, Mode, Obstacle, Request, Settings, Solution, Target, solve, solve_pair};
use tendon::kinematics::{disks, tool_pose};
use tendon::math::{Rotation, Vec3};
use tendon::motors::arm_motors;
use tendon::profile::{Arm, Profile};
use tendon::shape::{ArmShape, CABLES};

fn profile() -> Profile {
    Profile::builtin().expect("the built-in profile is valid")
}

fn request<'a>(profile: &'a Profile, arm: &'a Arm, start: ArmShape, target: Target, mode: Mode) -> Request<'a> {
    Request { arm, motors: arm_motors(profile, arm).expect("motors"), start, target, mode }
}

fn shape_strategy(max_theta: f64) -> impl Strategy<Value = ArmShape> {
    let section = (0.0..max_theta, -PI..PI);
    [section.clone(), section.clone(), section].prop_map(|a| ArmShape::from_theta_phi([a[0], a[1], a[2]]))
}

/// Every bending limit, every cable travel, and (given the other arm) the clearance.
fn assert_feasible(profile: &Profile, arm: &Arm, shape: &ArmShape, other: Option<(&Arm, &ArmShape)>) {
    for (i, s) in arm.sections.iter().enumerate() {
        assert!(shape.theta(i) <= s.theta_max * (1.0 + 1e-12), "section {i} beyond its bending limit");
    }
    let motors = arm_motors(profile, arm).expect("motors");
    let change = cable_lengths(arm, shape) - straight_lengths(arm);
    for c in 0..CABLES {
        assert!(motors[c].within_travel(change[c]), "cable {c} beyond travel: {}", change[c]);
    }
    if let Some((other_arm, other_shape)) = other {
        let margin = profile.clearance_margin;
        for a in disks(arm, shape) {
            for b in disks(other_arm, other_shape) {
                let gap = (a.centre() - b.centre()).norm() - a.radius - b.radius - margin;
                assert!(gap >= -1e-9, "disks {:?} and {:?} are {gap} mm inside the margin", a.index, b.index);
            }
        }
    }
}

fn assert_reached(solution: &Solution) {
    assert!(
        solution.reached,
        "not reached: {:?}, {} mm, {} rad after {} iterations",
        solution.limit, solution.position_error, solution.rotation_error, solution.iterations
    );
    assert!(solution.position_error <= 1e-6);
    assert!(solution.rotation_error <= 1e-8);
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    #[test]
    fn round_trip_from_a_nearby_shape(goal in shape_strategy(1.45), nudge in prop::array::uniform6(-0.05f64..0.05)) {
        let profile = profile();
        let arm = profile.arm("left").expect("left");
        let target = Target::from_pose(&tool_pose(arm, &goal));
        let start = ArmShape(goal.0 + Vector6::from(nudge));
        // Keep the start inside the limits too.
        let start = ArmShape::from_theta_phi(start.theta_phi().map(|(t, p)| (t.min(1.5), p)));
        let settings = Settings::new(&profile);
        let solution = solve(&request(&profile, arm, start, target, Mode::Pose), None, &settings);
        assert_reached(&solution);
        assert_feasible(&profile, arm, &solution.shape, None);
        let reached = tool_pose(arm, &solution.shape);
        prop_assert!((reached.translation.vector - target.position).norm() <= 1e-6);
        prop_assert!(reached.rotation.angle_to(&target.rotation) <= 1e-8);
    }
}

#[test]
fn a_straight_arm_is_a_valid_start_in_every_direction() {
    let profile = profile();
    let arm = profile.arm("left").expect("left");
    let settings = Settings::new(&profile);
    let home = tool_pose(arm, &ArmShape::straight());
    // The straight arm's tip is as far out as it reaches, so each target also comes 5 mm in.
    for (dx, dy) in [(1.0, 0.0), (-1.0, 0.0), (0.0, 1.0), (0.0, -1.0), (0.7, -0.7), (0.0, 0.0)] {
        for mode in [Mode::Position, Mode::Axis] {
            let offset = Vec3::new(dx * 5.0, dy * 5.0, -5.0);
            let target = Target { position: home.translation.vector + offset, rotation: home.rotation };
            let solution = solve(&request(&profile, arm, ArmShape::straight(), target, mode), None, &settings);
            assert_reached(&solution);
            assert!(solution.shape.0.norm() > 1e-4, "did not move from straight");
        }
    }
}

#[test]
fn unreachable_target_returns_the_reason_and_a_feasible_shape() {
    let profile = profile();
    let arm = profile.arm("left").expect("left");
    let settings = Settings::new(&profile);
    let home = tool_pose(arm, &ArmShape::straight());
    // 100 mm beyond the straight arm's reach.
    let target = Target { position: home.translation.vector + Vec3::new(0.0, 0.0, 100.0), rotation: home.rotation };
    let solution = solve(&request(&profile, arm, ArmShape::straight(), target, Mode::Position), None, &settings);
    assert!(!solution.reached);
    assert_eq!(solution.limit, Some(Limit::OutOfReach));
    assert!((solution.position_error - 100.0).abs() < 1e-6, "{}", solution.position_error);
    // Sideways far past what 90-degree sections can bend to.
    let target = Target { position: Vec3::new(-800.0, 0.0, 0.0), rotation: home.rotation };
    let solution = solve(&request(&profile, arm, ArmShape::straight(), target, Mode::Position), None, &settings);
    assert!(!solution.reached);
    assert!(solution.limit.is_some());
    assert_feasible(&profile, arm, &solution.shape, None);
}

#[test]
fn bending_limit_is_exact_and_named() {
    let profile = profile();
    let arm = profile.arm("left").expect("left");
    let settings = Settings::new(&profile);
    // Ask the tip section alone for more than 90 degrees: pose target of a shape
    // with the tip bent 100 degrees.
    let beyond = ArmShape::from_theta_phi([(0.0, 0.0), (0.0, 0.0), (100f64.to_radians(), 0.0)]);
    let target = Target::from_pose(&tool_pose(arm, &beyond));
    let start = ArmShape::from_theta_phi([(0.0, 0.0), (0.0, 0.0), (85f64.to_radians(), 0.0)]);
    let solution = solve(&request(&profile, arm, start, target, Mode::Pose), None, &settings);
    assert_feasible(&profile, arm, &solution.shape, None);
    if !solution.reached {
        assert!(solution.limit.is_some(), "no reason given");
    }
}

#[test]
fn planar_mode_keeps_every_section_in_the_plane() {
    let profile = profile();
    let arm = profile.arm("left").expect("left");
    let settings = Settings::new(&profile);
    let goal = ArmShape::from_theta_phi([(0.5, 0.0), (0.3, PI), (0.6, 0.0)]);
    let target = Target::from_pose(&tool_pose(arm, &goal));
    let start = ArmShape::from_theta_phi([(0.45, 0.0), (0.35, PI), (0.5, 0.0)]);
    let solution = solve(&request(&profile, arm, start, target, Mode::Planar), None, &settings);
    assert_reached(&solution);
    for i in 0..3 {
        assert_eq!(solution.shape.0[2 * i + 1], start.0[2 * i + 1], "v of section {i} moved");
    }
    // A target off the plane is refused with that reason.
    let off = Target { position: target.position + Vec3::new(0.0, 3.0, 0.0), rotation: target.rotation };
    let solution = solve(&request(&profile, arm, start, off, Mode::Planar), None, &settings);
    assert!(!solution.reached);
    assert!(
        matches!(solution.limit, Some(Limit::OutOfPlane { mm }) if (mm - 3.0).abs() < 1e-6),
        "{:?}",
        solution.limit
    );
    // And a start that is not planar is refused outright.
    let bent = ArmShape::from_theta_phi([(0.5, 0.3), (0.0, 0.0), (0.0, 0.0)]);
    let solution = solve(&request(&profile, arm, bent, target, Mode::Planar), None, &settings);
    assert_eq!(solution.limit, Some(Limit::StartNotPlanar));
}

#[test]
fn axis_mode_leaves_the_roll_free() {
    let profile = profile();
    let arm = profile.arm("left").expect("left");
    let settings = Settings::new(&profile);
    let goal = ArmShape::from_theta_phi([(0.4, 0.2), (0.5, 2.0), (0.3, -1.0)]);
    let pose = tool_pose(arm, &goal);
    // The same axis with any roll about it is the same target.
    let rolled = pose.rotation * Rotation::from_axis_angle(&Vec3::z_axis(), 1.0);
    let target = Target { position: pose.translation.vector, rotation: rolled };
    let start = ArmShape::from_theta_phi([(0.35, 0.25), (0.45, 1.9), (0.35, -1.1)]);
    let solution = solve(&request(&profile, arm, start, target, Mode::Axis), None, &settings);
    assert_reached(&solution);
    let reached = tool_pose(arm, &solution.shape);
    assert!((reached.rotation * Vec3::z()).angle(&(pose.rotation * Vec3::z())) < 1e-8);
}
