//! The incremental IK against forward kinematics (round trips), along paths
//! (continuity), and against every limit (bending, travel, speed, clearance).

use nalgebra::Vector6;
use proptest::prelude::*;
use std::f64::consts::PI;
use tendon::cables::{cable_lengths, straight_lengths};
use tendon::ik::{Limit, Mode, Obstacle, Request, Settings, Solution, Target, solve, solve_pair};
use tendon::kinematics::{body, pose_jacobian, tool_pose};
use tendon::math::{Rotation, Vec3, angle_between};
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
        for a in body(arm, shape) {
            for b in body(other_arm, other_shape) {
                let gap = (a.centre - b.centre).norm() - a.radius - b.radius - margin;
                assert!(gap >= -1e-9, "{:?} and {:?} are {gap} mm inside the margin", a.point, b.point);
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

/// Issue 13, item 2: a reachable pose-mode step that the old stall rule gave up
/// on 0.0024 mm and 0.022 degrees short, in 14 iterations, while the error was
/// still falling by 2 % a step (the arm must change its shape a long way to
/// keep its tool's roll).
#[test]
fn a_slowly_converging_pose_step_is_reached() {
    let profile = profile();
    let arm = profile.arm("right").expect("right");
    let d = f64::to_radians;
    let start = ArmShape::from_theta_phi([(d(7.831), d(180.0)), (d(17.091), 0.0), (d(9.260), d(180.0))]);
    let target = Target { position: Vec3::new(80.0, 1.0, 568.0), rotation: Rotation::identity() };
    let solution = solve(&request(&profile, arm, start, target, Mode::Pose), None, &Settings::new(&profile));
    assert_reached(&solution);
    assert_feasible(&profile, arm, &solution.shape, None);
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
        // phi stays at 0 or 180 degrees: v is exactly zero (the start's rounding snapped).
        assert_eq!(solution.shape.0[2 * i + 1], 0.0, "v of section {i} moved");
    }
    // A target off the plane is refused with that reason.
    let off = Target { position: target.position + Vec3::new(0.0, 3.0, 0.0), rotation: target.rotation };
    let solution = solve(&request(&profile, arm, start, off, Mode::Planar), None, &settings);
    assert!(!solution.reached);
    assert!(
        matches!(solution.limit, Some(Limit::OutOfPlane { mm, degrees }) if (mm - 3.0).abs() < 1e-6 && degrees.abs() < 1e-6),
        "{:?}",
        solution.limit
    );
    // A target turned out of the plane is named by its angle, not as millimetres.
    let turned = Target {
        position: target.position,
        rotation: Rotation::from_axis_angle(&Vec3::x_axis(), 0.2) * target.rotation,
    };
    let solution = solve(&request(&profile, arm, start, turned, Mode::Planar), None, &settings);
    let Some(Limit::OutOfPlane { mm, degrees }) = solution.limit else { panic!("{:?}", solution.limit) };
    assert!(mm.abs() < 1e-6 && (degrees - 0.2f64.to_degrees()).abs() < 1e-6, "{mm} mm, {degrees} degrees");
    // And a start that is not planar is refused outright.
    let bent = ArmShape::from_theta_phi([(0.5, 0.3), (0.0, 0.0), (0.0, 0.0)]);
    let solution = solve(&request(&profile, arm, bent, target, Mode::Planar), None, &settings);
    assert_eq!(solution.limit, Some(Limit::StartNotPlanar { section: 0, phi_degrees: 0.3f64.to_degrees() }));
    // -180 degrees is the plane as much as 180 is, and a section bent by less
    // than 1e-5 rad is planar whatever its phi.
    for phi in [-PI, PI, 0.0] {
        let planar = ArmShape::from_theta_phi([(0.2, phi), (5e-6, 1.0), (0.3, -PI)]);
        let target =
            Target::from_pose(&tool_pose(arm, &ArmShape::from_theta_phi([(0.21, phi), (0.0, 0.0), (0.3, -PI)])));
        let solution = solve(&request(&profile, arm, planar, target, Mode::Planar), None, &settings);
        assert!(
            solution.reached || !matches!(solution.limit, Some(Limit::StartNotPlanar { .. })),
            "{:?}",
            solution.limit
        );
    }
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
    assert!(angle_between(&(reached.rotation * Vec3::z()), &(pose.rotation * Vec3::z())) < 1e-8);
}

/// Axis-mode targets around a circle with a tilted tool axis, each solved from
/// the last: every one is reached to 1e-8 rad. (The review saw about one step
/// in thirty of such a path refused, the axis error measured through the dot
/// product, whose rounding floor is about 1.5e-8 rad: see
/// `math::angle_between`. This circle passed with the old measure too; it
/// guards the new one.)
#[test]
fn axis_mode_reaches_every_step_of_a_tilted_circle() {
    let profile = profile();
    let arm = profile.arm("left").expect("left");
    let settings = Settings::new(&profile);
    let mut shape = working_shape(&profile);
    let start = tool_pose(arm, &shape);
    let centre = start.translation.vector;
    // The working shape's own tool axis: tilted from every frame axis.
    let axis = start.rotation * Vec3::z();
    let (u, v) = (axis.cross(&Vec3::x()).normalize(), axis.cross(&axis.cross(&Vec3::x())).normalize());
    for i in 0..=120 {
        let a = 2.0 * PI * f64::from(i) / 120.0;
        let position = centre + (u * a.cos() + v * a.sin() - u) * 3.0;
        let target = Target::with_axis(position, axis).expect("an axis");
        let solution = solve(&request(&profile, arm, shape, target, Mode::Axis), None, &settings);
        assert_reached(&solution);
        shape = solution.shape;
    }
}

/// A working shape for the left arm, inside its limits, its tool between the arms
/// (x = -5 mm), chosen where the pose Jacobian is well conditioned: a continuum
/// arm rolls its tool only by combining bends, so at many shapes a fixed
/// orientation makes small moves need large changes of shape.
fn working_shape(_profile: &Profile) -> ArmShape {
    let d = f64::to_radians;
    ArmShape::from_theta_phi([(d(37.1), d(-118.0)), (d(42.4), d(43.0)), (d(45.6), d(19.0))])
}

fn line(from: Vec3, to: Vec3, step: f64) -> Vec<Vec3> {
    let n = ((to - from).norm() / step).ceil() as usize;
    (0..=n).map(|i| from + (to - from) * (i as f64 / n as f64)).collect()
}

fn paths(centre: Vec3) -> Vec<(&'static str, Vec<Vec3>)> {
    let circle: Vec<Vec3> = {
        let r = 10.0;
        let n = (2.0 * PI * r / 0.5).ceil() as usize;
        (0..=n)
            .map(|i| {
                centre
                    + Vec3::new(
                        r * (2.0 * PI * i as f64 / n as f64).cos() - r,
                        r * (2.0 * PI * i as f64 / n as f64).sin(),
                        0.0,
                    )
            })
            .collect()
    };
    let corners = [
        Vec3::zeros(),
        Vec3::new(20.0, 0.0, 0.0),
        Vec3::new(20.0, 20.0, 0.0),
        Vec3::new(0.0, 20.0, 0.0),
        Vec3::zeros(),
    ];
    let square: Vec<Vec3> = corners.windows(2).flat_map(|w| line(centre + w[0], centre + w[1], 0.5)).collect();
    vec![("line", line(centre, centre + Vec3::new(12.0, -10.0, -12.0), 0.5)), ("circle", circle), ("square", square)]
}

#[test]
fn paths_half_a_millimetre_apart_give_continuous_shapes() {
    let profile = profile();
    let arm = profile.arm("left").expect("left");
    let settings = Settings::new(&profile);
    let start = working_shape(&profile);
    let home = tool_pose(arm, &start);
    for mode in [Mode::Pose, Mode::Axis] {
        for (name, points) in paths(home.translation.vector) {
            let mut shape = start;
            let mut phi: Vec<f64> = (0..3).map(|i| shape.phi(i)).collect();
            for (k, p) in points.iter().enumerate() {
                let target = Target { position: *p, rotation: home.rotation };
                let solution = solve(&request(&profile, arm, shape, target, mode), None, &settings);
                assert!(solution.reached, "{name} {mode:?} point {k}: {:?}", solution.limit);
                assert_feasible(&profile, arm, &solution.shape, None);
                let next = solution.shape;
                for (i, previous) in phi.iter_mut().enumerate() {
                    let unwrapped = next.phi_unwrapped(i, *previous);
                    if shape.theta(i) > 5f64.to_radians() && next.theta(i) > 5f64.to_radians() {
                        let jump = (unwrapped - *previous).abs().to_degrees();
                        assert!(jump <= 10.0, "{name} {mode:?} point {k}: phi of section {i} jumped {jump} degrees");
                    }
                    *previous = unwrapped;
                }
                let change = (cable_lengths(arm, &next) - cable_lengths(arm, &shape)).amax();
                assert!(change <= 5.0, "{name} {mode:?} point {k}: a cable moved {change} mm");
                shape = next;
            }
        }
    }
}

#[test]
fn the_other_arm_stops_the_solver_with_the_clearance_named() {
    let profile = profile();
    let left = profile.arm("left").expect("left");
    let right = profile.arm("right").expect("right");
    let settings = Settings::new(&profile);
    let obstacle = Obstacle { arm: right, shape: ArmShape::straight() };
    let start = working_shape(&profile);
    // Straight through the right arm, which stands at x = +80.
    let target = Target::with_axis(Vec3::new(80.0, 0.0, 500.0), Vec3::z()).expect("axis");
    let solution = solve(&request(&profile, left, start, target, Mode::Position), Some(&obstacle), &settings);
    assert!(!solution.reached);
    let Some(Limit::Clearance { distance_mm, other }) = &solution.limit else { panic!("{:?}", solution.limit) };
    assert_eq!(other, "right");
    assert!((distance_mm - profile.clearance_margin).abs() < 0.1, "{distance_mm}");
    assert_eq!(solution.limit.as_ref().map(ToString::to_string), Some(format!("{distance_mm:.1} mm from right arm")));
    assert_feasible(&profile, left, &solution.shape, Some((right, &obstacle.shape)));
}

#[test]
fn both_arms_solved_together_keep_clear_of_each_other() {
    let profile = profile();
    let left = profile.arm("left").expect("left");
    let right = profile.arm("right").expect("right");
    let settings = Settings::new(&profile);
    let start_left = working_shape(&profile);
    let start_right = ArmShape::from_theta_phi([(0.2, 0.0), (0.0, 0.0), (0.0, 0.0)]);
    assert_feasible(&profile, left, &start_left, Some((right, &start_right)));
    let l = tool_pose(left, &start_left).translation.vector;
    let r = tool_pose(right, &start_right).translation.vector;
    // Both reach for the same point between them, tool axes along z: their tip
    // disks would have to sit 10 mm apart (the tool frames are 40 and 30 mm long).
    let meet = (l + r) / 2.0;
    let a = request(&profile, left, start_left, Target::with_axis(meet, Vec3::z()).expect("axis"), Mode::Axis);
    let b = request(&profile, right, start_right, Target::with_axis(meet, Vec3::z()).expect("axis"), Mode::Axis);
    let [sa, sb] = solve_pair(&a, &b, &settings);
    assert!(!sa.reached || !sb.reached);
    assert!(matches!(sa.limit, Some(Limit::Clearance { .. })) || matches!(sb.limit, Some(Limit::Clearance { .. })));
    assert_feasible(&profile, left, &sa.shape, Some((right, &sb.shape)));
}

#[test]
fn cable_speed_limit_holds_each_cable_to_speed_times_step_time() {
    let profile = profile();
    let arm = profile.arm("left").expect("left");
    let mut settings = Settings::new(&profile);
    settings.step_time = Some(0.01);
    let start = working_shape(&profile);
    let home = tool_pose(arm, &start);
    let target = Target { position: home.translation.vector + Vec3::new(10.0, 0.0, 0.0), rotation: home.rotation };
    let solution = solve(&request(&profile, arm, start, target, Mode::Pose), None, &settings);
    assert!(!solution.reached);
    assert!(matches!(solution.limit, Some(Limit::CableSpeed { .. })), "{:?}", solution.limit);
    let motors = arm_motors(&profile, arm).expect("motors");
    let moved = cable_lengths(arm, &solution.shape) - cable_lengths(arm, &start);
    for c in 0..CABLES {
        assert!(moved[c].abs() <= motors[c].speed_limit * 0.01 + 1e-9, "cable {c} moved {}", moved[c]);
    }
}

#[test]
fn cable_travel_limit_is_respected_and_named() {
    let profile = profile();
    let arm = profile.arm("left").expect("left");
    let settings = Settings::new(&profile);
    let mut req = request(
        &profile,
        arm,
        ArmShape::straight(),
        Target::from_pose(&tool_pose(arm, &ArmShape::straight())),
        Mode::Pose,
    );
    // Motor 1 with only 2 mm of travel each way.
    let mut tight = *req.motors[0];
    tight.travel = [-2.0, 2.0];
    req.motors[0] = &tight;
    // A pose that needs cable 1 to shorten by about 18 mm * 0.6 rad.
    let goal = ArmShape::from_theta_phi([(0.6, 80f64.to_radians()), (0.0, 0.0), (0.0, 0.0)]);
    req.target = Target::from_pose(&tool_pose(arm, &goal));
    req.start = ArmShape::from_theta_phi([(0.05, 80f64.to_radians()), (0.0, 0.0), (0.0, 0.0)]);
    let solution = solve(&req, None, &settings);
    assert!(!solution.reached);
    assert_eq!(solution.limit, Some(Limit::CableTravel { cable: 0, motor: 1 }));
    let change = cable_lengths(arm, &solution.shape) - straight_lengths(arm);
    assert!(change[0] >= -2.0 - 1e-9, "{}", change[0]);
}

proptest! {
    // About a quarter of the starts touch the obstacle and are skipped: room
    // for that at any number of cases (PROPTEST_CASES raises the 32).
    #![proptest_config(ProptestConfig { max_global_rejects: 1 << 20, ..ProptestConfig::with_cases(32) })]

    /// Whatever is asked, the answer is inside every limit and clear of the other arm.
    #[test]
    fn any_target_gives_a_feasible_shape(
        start in shape_strategy(1.2),
        target in (-300.0f64..300.0, -300.0f64..300.0, 0.0f64..800.0),
        axis in (-1.0f64..1.0, -1.0f64..1.0, 0.1f64..1.0),
        mode in prop::sample::select(vec![Mode::Pose, Mode::Axis, Mode::Position]),
    ) {
        let profile = profile();
        let left = profile.arm("left").expect("left");
        let right = profile.arm("right").expect("right");
        let obstacle = Obstacle { arm: right, shape: ArmShape::from_theta_phi([(0.5, PI), (0.3, 0.0), (0.2, 1.0)]) };
        // Only starts that are themselves clear of the obstacle.
        let clear = body(left, &start).iter().all(|a| body(right, &obstacle.shape).iter().all(|b| {
            (a.centre - b.centre).norm() - a.radius - b.radius - profile.clearance_margin >= 0.0
        }));
        prop_assume!(clear);
        let target = Target::with_axis(Vec3::new(target.0, target.1, target.2), Vec3::new(axis.0, axis.1, axis.2)).expect("axis");
        let solution = solve(&request(&profile, left, start, target, mode), Some(&obstacle), &Settings::new(&profile));
        assert_feasible(&profile, left, &solution.shape, Some((right, &obstacle.shape)));
        prop_assert!(solution.reached || solution.limit.is_some());
        prop_assert!(!solution.reached || solution.position_error <= 1e-6);
    }
}

/// Starts for the property below: anywhere, straight, or within a milliradian of straight.
fn start_strategy() -> impl Strategy<Value = ArmShape> {
    prop_oneof![shape_strategy(1.2), Just(ArmShape::straight()), shape_strategy(1e-3),]
}

/// The rows of the tool's motion that a jog in `mode` holds still: the whole
/// rotation (pose), the tilt of the tool axis (axis), nothing (position), the
/// rotation about the base frame's y axis (planar).
fn held_rows(arm: &Arm, shape: &ArmShape, mode: Mode) -> nalgebra::DMatrix<f64> {
    let j = pose_jacobian(arm, shape);
    let rotation = j.fixed_rows::<3>(3).into_owned();
    let tool = tool_pose(arm, shape).rotation;
    let rows: Vec<Vec3> = match mode {
        Mode::Pose => vec![Vec3::x(), Vec3::y(), Vec3::z()],
        Mode::Axis => vec![tool * Vec3::x(), tool * Vec3::y()],
        Mode::Position => vec![],
        Mode::Planar => vec![arm.t_robot_base.rotation * Vec3::y()],
    };
    nalgebra::DMatrix::from_fn(rows.len(), 6, |r, c| rows[r].dot(&rotation.column(c).into_owned()))
}

/// A shape near `start` whose tool is `distance` mm (to a quarter millimetre)
/// from the start's, found by walking in shape space along `direction`, and,
/// if `jog`, only along shape changes that leave what the mode holds still
/// (to first order: the target is the walked shape's own tool pose, so it is
/// reachable by construction whatever the walk's drift). `None` when the walk
/// leaves a bending or travel limit, or does not get that far.
fn nearby_goal(
    profile: &Profile,
    arm: &Arm,
    start: &ArmShape,
    direction: Vector6<f64>,
    distance: f64,
    mode: Mode,
    jog: bool,
) -> Option<ArmShape> {
    let motors = arm_motors(profile, arm)?;
    let from = tool_pose(arm, start).translation.vector;
    let mut q = *start;
    for _ in 0..4000 {
        if (tool_pose(arm, &q).translation.vector - from).norm() >= distance {
            return Some(q);
        }
        let mut d = nalgebra::DVector::from_column_slice(direction.as_slice());
        if mode == Mode::Planar {
            (0..3).for_each(|i| d[2 * i + 1] = 0.0);
        }
        if jog {
            // Resolved rate: the least change of shape that moves the tool along
            // `direction`'s first three components and holds the rest still.
            let held = held_rows(arm, &q, mode);
            let j = pose_jacobian(arm, &q);
            let mut rows = nalgebra::DMatrix::zeros(3 + held.nrows(), 6);
            rows.view_mut((0, 0), (3, 6)).copy_from(&j.fixed_rows::<3>(0));
            rows.view_mut((3, 0), (held.nrows(), 6)).copy_from(&held);
            if mode == Mode::Planar {
                (0..3).for_each(|i| rows.column_mut(2 * i + 1).fill(0.0));
            }
            let mut wanted = nalgebra::DVector::zeros(3 + held.nrows());
            wanted.rows_mut(0, 3).copy_from(&direction.fixed_rows::<3>(0));
            if mode == Mode::Planar {
                // In the arm's plane: no y in its base frame.
                let base = arm.t_robot_base.rotation;
                let v = base * Vec3::new(direction[0], 0.0, direction[2]);
                wanted.rows_mut(0, 3).copy_from(&v);
            }
            d = rows.pseudo_inverse(1e-9).ok()? * wanted;
        }
        if d.norm() < 1e-9 {
            return None;
        }
        q = ArmShape(q.0 + Vector6::from_column_slice((d.normalize() * 2e-4).as_slice()));
        let change = cable_lengths(arm, &q) - straight_lengths(arm);
        let within = arm.sections.iter().enumerate().all(|(i, s)| q.theta(i) <= s.theta_max)
            && (0..CABLES).all(|c| motors[c].within_travel(change[c]));
        if !within {
            return None;
        }
    }
    None
}

proptest! {
    #![proptest_config(ProptestConfig { max_global_rejects: 1 << 20, ..ProptestConfig::with_cases(256) })]

    /// Issue 13, items 1-3: a target 0.1 to 5 mm away that is reachable by
    /// construction (the tool of a shape near the start, inside every limit) is
    /// reached in every mode, from any start, straight and near-straight ones
    /// included: never "out of reach", never "not converged".
    #[test]
    fn reachable_targets_near_any_shape_are_reached(
        start in start_strategy(),
        direction in prop::array::uniform6(-1.0f64..1.0),
        distance in 0.1f64..5.0,
        mode in prop::sample::select(vec![Mode::Pose, Mode::Axis, Mode::Position, Mode::Planar]),
        right in any::<bool>(),
        jog in any::<bool>(),
    ) {
        let profile = profile();
        let arm = profile.arm(if right { "right" } else { "left" }).expect("arm");
        let mut direction = Vector6::from(direction);
        let mut start = start;
        if mode == Mode::Planar {
            // Planar shapes on both ends: every v zero.
            for i in 0..3 {
                direction[2 * i + 1] = 0.0;
                start.0[2 * i + 1] = 0.0;
            }
        }
        prop_assume!(direction.norm() > 1e-3);
        let direction = direction.normalize();
        let goal = nearby_goal(&profile, arm, &start, direction, distance, mode, jog);
        prop_assume!(goal.is_some());
        let goal = goal.expect("assumed");
        let pose = tool_pose(arm, &goal);
        let apart = (pose.translation.vector - tool_pose(arm, &start).translation.vector).norm();
        prop_assume!((0.1..=5.3).contains(&apart));
        let target = Target::from_pose(&pose);
        let solution = solve(&request(&profile, arm, start, target, mode), None, &Settings::new(&profile));
        prop_assert!(
            solution.reached,
            "{mode:?} from {start:?} to {goal:?} ({apart:.3} mm): {:?}, {:.3e} mm, {:.3e} rad, {} iterations",
            solution.limit, solution.position_error, solution.rotation_error, solution.iterations
        );
        assert_feasible(&profile, arm, &solution.shape, None);
        let reached = tool_pose(arm, &solution.shape);
        prop_assert!((reached.translation.vector - target.position).norm() <= 1e-6);
        match mode {
            Mode::Pose | Mode::Planar => prop_assert!(reached.rotation.angle_to(&target.rotation) <= 1e-8),
            Mode::Axis => prop_assert!(angle_between(&(reached.rotation * Vec3::z()), &target.axis()) <= 1e-8),
            Mode::Position => {}
        }
    }
}

/// xorshift64*: a fixed, reproducible sequence for the walks below.
struct Rng(u64);

impl Rng {
    fn below(&mut self, n: u64) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_f491_4f6c_dd1d) % n
    }
}

/// A random walk of 1 mm steps along x, y and z inside a cube of half-width
/// `half` about `centre`, from `start` (the first steps lead into the cube).
fn walk(start: Vec3, centre: Vec3, half: f64, steps: usize, seed: u64) -> Vec<Vec3> {
    let directions = [Vec3::x(), -Vec3::x(), Vec3::y(), -Vec3::y(), Vec3::z(), -Vec3::z()];
    let mut rng = Rng(seed);
    let mut at = start;
    let mut out = Vec::new();
    while out.len() < steps {
        let off = at - centre;
        let d = if off.amax() <= half {
            directions[rng.below(6) as usize]
        } else {
            let k = off.iamax();
            -Vec3::ith(k, off[k].signum())
        };
        if off.amax() <= half && (at + d - centre).amax() > half {
            continue;
        }
        at += d;
        out.push(at);
    }
    out
}

/// Issue 13: 1,000 jogs of a random walk inside the grinder arm's workspace
/// (tool axis vertical, the 48 mm box of `benches/jog_walk.rs`, which checks
/// that every point of it is reachable), each through a console `Job` (solve
/// with clearance, plan, check at every sample): every one is made in full.
#[test]
fn a_thousand_jogs_of_a_random_walk_in_axis_mode_are_all_made() {
    use std::sync::Arc;
    use tendon::motion::counts_of;
    use tendon::motion::job::{Goal, Job};
    let profile = Arc::new(profile());
    let arm = &profile.arms[0];
    let motors = arm_motors(&profile, arm).expect("motors");
    let straight = straight_lengths(arm);
    let other = profile.arms[1].home;
    let home = tool_pose(arm, &arm.home);
    let centre = home.translation.vector - 29.0 * Vec3::z();
    let mut shape = arm.home;
    for (id, position) in
        walk(home.translation.vector, centre, 24.0, 1000, 0x9e37_79b9_7f4a_7c15).into_iter().enumerate()
    {
        let target = Target { position, rotation: home.rotation };
        let job = Job {
            id: id as u64 + 1,
            arm: 0,
            profile: profile.clone(),
            settings: Settings::new(&profile),
            goal: Goal::Solve { start: shape, target, mode: Mode::Axis, obstacle: Some(other) },
            from: shape,
            from_counts: counts_of(arm, &motors, &straight, &shape),
            other: Some((1, vec![other])),
            speed_scale: 1.0,
        };
        let outcome = job.run();
        let (reached, _, _) = outcome.result.unwrap_or_else(|why| panic!("jog {id} to {position:?} refused: {why}"));
        assert!(outcome.shortfall.is_none(), "jog {id} to {position:?} made in part: {:?}", outcome.shortfall);
        assert_feasible(&profile, arm, &reached, Some((&profile.arms[1], &other)));
        let tool = tool_pose(arm, &reached);
        assert!((tool.translation.vector - position).norm() <= 1e-6);
        assert!(angle_between(&(tool.rotation * Vec3::z()), &Vec3::z()) <= 1e-8);
        shape = reached;
    }
}

/// Half the sum of the squared bend shares (theta / theta_max), the secondary objective.
fn bend_shares(arm: &Arm, q: &ArmShape) -> f64 {
    arm.sections.iter().enumerate().map(|(i, s)| (q.theta(i) / s.theta_max).powi(2)).sum::<f64>() / 2.0
}

/// In position mode the orientation is free (three coordinates of six): on a
/// long walk the least-change steps alone let the bends wander apart along
/// it; the secondary objective keeps the shape nearer the least bent one that
/// reaches the same point. Both walks reach every point.
#[test]
fn on_a_position_mode_walk_the_secondary_objective_keeps_the_arm_less_bent() {
    let profile = profile();
    let arm = profile.arm("left").expect("left");
    let home = tool_pose(arm, &arm.home).translation.vector;
    let points = walk(home, home - 65.0 * Vec3::z(), 60.0, 1500, 7);
    // The mean of the secondary objective over the walk, and the largest share.
    let bends = |gain: f64| {
        let mut settings = Settings::new(&profile);
        settings.rest_gain = gain;
        let mut shape = arm.home;
        let (mut total, mut largest) = (0.0, 0.0_f64);
        for position in &points {
            let target = Target { position: *position, rotation: Rotation::identity() };
            let solution = solve(&request(&profile, arm, shape, target, Mode::Position), None, &settings);
            assert_reached(&solution);
            shape = solution.shape;
            total += bend_shares(arm, &shape);
            largest = (0..3).map(|i| shape.theta(i) / arm.sections[i].theta_max).fold(largest, f64::max);
        }
        (total / points.len() as f64, largest)
    };
    let (with, without) = (bends(Settings::new(&profile).rest_gain), bends(0.0));
    assert!(
        with.0 < without.0,
        "mean half sum of squared bend shares {:.4} with the objective, {:.4} without",
        with.0,
        without.0
    );
    assert!(with.1 < 0.9 * without.1, "largest bend share {:.3} with the objective, {:.3} without", with.1, without.1);
}

proptest! {
    #![proptest_config(ProptestConfig { max_global_rejects: 1 << 20, ..ProptestConfig::with_cases(128) })]

    /// The secondary objective works only where the task leaves the shape
    /// free: every reachable jog is reached with it to the same tolerance as
    /// without, in about as many iterations.
    #[test]
    fn the_secondary_objective_never_costs_the_task(
        start in shape_strategy(1.2),
        direction in prop::array::uniform6(-1.0f64..1.0),
        distance in 0.1f64..5.0,
        mode in prop::sample::select(vec![Mode::Axis, Mode::Position]),
        jog in any::<bool>(),
    ) {
        let profile = profile();
        let arm = profile.arm("left").expect("left");
        let direction = Vector6::from(direction);
        prop_assume!(direction.norm() > 1e-3);
        let goal = nearby_goal(&profile, arm, &start, direction.normalize(), distance, mode, jog);
        prop_assume!(goal.is_some());
        let target = Target::from_pose(&tool_pose(arm, &goal.expect("assumed")));
        let mut plain = Settings::new(&profile);
        plain.rest_gain = 0.0;
        let with = solve(&request(&profile, arm, start, target, mode), None, &Settings::new(&profile));
        let without = solve(&request(&profile, arm, start, target, mode), None, &plain);
        prop_assert!(without.reached, "{:?}", without.limit);
        prop_assert!(with.reached, "{mode:?} from {start:?}: {:?}, {:.3e} mm", with.limit, with.position_error);
        prop_assert!(with.position_error <= 1e-6 && with.rotation_error <= 1e-8);
        prop_assert!(with.iterations <= without.iterations + 3, "{} iterations, {} without", with.iterations, without.iterations);
        assert_feasible(&profile, arm, &with.shape, None);
    }
}

/// Issue 13, item 2, found by the property test in CI: a pose-mode target
/// 0.1 mm from a near-straight arm, reachable by construction (the tool pose of
/// a shape inside every limit), was not reached in 100 iterations (2.4 um
/// short). Near straight, sideways and axial motion at a fixed orientation are
/// second order in the bends: the shapes that nearly reach the target lie along
/// a curved valley, and straight steps crawled along it at a trust region of
/// 0.3 mrad. With the geodesic acceleration the steps follow the valley: well
/// inside the iteration limit, not just under it.
#[test]
fn pose_mode_from_a_near_straight_arm_reaches_an_s_bend_target() {
    let profile = profile();
    let arm = profile.arm("left").expect("arm");
    let start = ArmShape(Vector6::new(
        7.636859204109591e-4,
        4.7232732532152344e-4,
        -7.267996688900535e-4,
        -5.148836684395246e-5,
        4.7924180712623443e-4,
        2.3046683700836962e-4,
    ));
    let goal = ArmShape(Vector6::new(
        0.005644873345642956,
        -0.02484348209185676,
        -0.011685709657052259,
        0.054891008028284616,
        0.006557046821050334,
        -0.029396203754204892,
    ));
    let target = Target::from_pose(&tool_pose(arm, &goal));
    let solution = solve(&request(&profile, arm, start, target, Mode::Pose), None, &Settings::new(&profile));
    assert_reached(&solution);
    assert!(solution.iterations <= 40, "{} iterations", solution.iterations);
    assert_feasible(&profile, arm, &solution.shape, None);
}
