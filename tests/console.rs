//! The console's state driven by operator actions and the mock pack, without a
//! terminal: jogs move the target and, through the pack, the measured motors;
//! refused steps leave the target; nothing moves while disarmed; stop stops.

use tendon::console::action::Action;
use tendon::link::protocol::{Command, ESTOP_LATCHED, MOTION_ENABLED, Message, PackState};
use tendon::profile::Profile;

mod common;
use common::{Rig, most_counts};

#[test]
fn nothing_moves_while_disarmed() {
    let mut rig = Rig::new();
    rig.run(0.05);
    let before = rig.console.arms[0].target;
    rig.act(Action::JogXPlus);
    assert_eq!(rig.console.arms[0].target, before);
    assert!(rig.console.log.back().is_some_and(|(_, m)| m.contains("disarmed: arm the pack")), "{:?}", rig.console.log);
    let s = rig.console.setpoint(0.001);
    assert_eq!(s.flags, 0, "a disarmed console sends hold");
}

#[test]
fn a_jog_moves_the_target_and_through_the_pack_the_measured_motors() {
    let mut rig = Rig::new();
    rig.run(0.01);
    assert_eq!(rig.act(Action::Arm), vec![Message::command(Command::Enable, 0)]);
    rig.run(0.05);
    assert_eq!(rig.measured().state, PackState::Armed);
    // Bend the left arm a little: 5 mm steps in -z then x.
    rig.act(Action::StepLarger);
    let start = rig.console.arms[0].target.position;
    rig.act(Action::JogZMinus);
    rig.act(Action::JogXPlus);
    let moved = rig.console.arms[0].target.position - start;
    assert!((moved - tendon::math::Vec3::new(5.0, 0.0, -5.0)).norm() < 1e-9, "{moved:?}");
    rig.run(3.0);
    let t = rig.measured();
    assert_eq!(t.state, PackState::Armed);
    for m in 0..18 {
        let error = (t.motors[m].position - rig.console.commanded[m]).abs();
        assert!(error <= 3, "motor {} is {error} counts from its setpoint", m + 1);
    }
    assert!(rig.console.commanded.iter().take(9).any(|&c| c.abs() > 100), "the left arm's cables did not move");
}

#[test]
fn setpoints_never_jump_and_never_leave_travel() {
    let mut rig = Rig::armed();
    rig.bend(8);
    let profile = Profile::builtin().expect("valid");
    let mut last = rig.console.commanded;
    for _ in 0..2000 {
        let s = rig.console.setpoint(0.001);
        for (i, (&now, &before)) in s.positions.iter().zip(&last).enumerate() {
            let Some(m) = profile.motor((i + 1) as u8) else { continue };
            assert!(f64::from((now - before).abs()) <= most_counts(m, 0.001), "motor {} jumped", i + 1);
            assert!(m.within_travel(m.change_mm(i64::from(now))), "motor {} beyond travel", i + 1);
        }
        last = s.positions;
    }
}

#[test]
fn a_refused_step_leaves_the_target_and_says_why() {
    let mut rig = Rig::armed();
    // The straight arm is at full reach: +z is out of reach.
    let before = rig.console.arms[0].target;
    rig.act(Action::JogZPlus);
    assert_eq!(rig.console.arms[0].target, before);
    let (_, last) = rig.console.log.back().expect("a message");
    assert!(last.starts_with("step refused: target out of reach"), "{last}");
}

#[test]
fn stop_halts_every_motor_within_one_telemetry_period() {
    let mut rig = Rig::armed();
    rig.bend(1);
    rig.run(0.2);
    assert_eq!(rig.act(Action::Stop), vec![Message::command(Command::QuickStop, 0)]);
    assert!(!rig.console.armed());
    rig.run(0.001);
    assert_ne!(rig.measured().state, PackState::Armed, "the pack did not stop within 1 ms");
    // The console holds from now on: no setpoint enables motion.
    rig.wire.clear();
    rig.run(0.2);
    assert!(rig.wire.iter().all(|s| s.flags & MOTION_ENABLED == 0), "a setpoint enabled motion after the stop");
    // Each tells the pack that the console's E-STOP is latched (docs/protocol.md, E-STOP).
    assert!(rig.wire.iter().all(|s| s.flags == ESTOP_LATCHED));
}

#[test]
fn a_lost_link_disarms_and_refuses_motion() {
    let mut rig = Rig::armed();
    rig.console.lost();
    assert!(!rig.console.armed());
    let before = rig.console.arms[0].target;
    rig.act(Action::JogXMinus);
    assert_eq!(rig.console.arms[0].target, before);
    assert!(rig.console.log.back().is_some_and(|(_, m)| m.contains("link lost")));
}

#[test]
fn arming_again_starts_from_where_the_motors_are() {
    let mut rig = Rig::armed();
    rig.bend(1);
    rig.run(0.1);
    // Stopped mid-motion, the motors brake past or short of the last command.
    rig.act(Action::Stop);
    rig.run(0.5);
    rig.act(Action::ClearFault);
    rig.act(Action::Arm);
    let measured = rig.measured().motors;
    let first = rig.console.setpoint(0.001);
    let profile = Profile::builtin().expect("valid");
    for (i, (m, &c)) in measured.iter().zip(&first.positions).enumerate() {
        let Some(motor) = profile.motor((i + 1) as u8) else { continue };
        // One millisecond's motion, and the encoder's noise.
        assert!(
            f64::from((c - m.position).abs()) <= most_counts(motor, 0.001) + 2.0,
            "motor {} jumps from {} to {c}",
            i + 1,
            m.position
        );
    }
}

proptest::proptest! {
    #![proptest_config(proptest::prelude::ProptestConfig::with_cases(24))]

    /// Any sequence of keys (quit aside), at any pace: every setpoint on the
    /// wire stays within every motor's travel, and no motor moves faster than
    /// its speed limit over one tick or over 20.
    #[test]
    fn no_key_sequence_sends_a_setpoint_outside_the_limits(
        keys in proptest::collection::vec((0..Action::ALL.len(), 1usize..30), 1..40)
    ) {
        let mut rig = Rig::armed();
        let profile = Profile::builtin().expect("valid");
        rig.wire.clear();
        for (index, pause_ms) in keys {
            let action = Action::ALL[index];
            if action == Action::Quit {
                continue;
            }
            rig.act(action);
            rig.run(pause_ms as f64 * 0.001);
        }
        for s in &rig.wire {
            for m in &profile.motors {
                let p = s.positions[usize::from(m.id) - 1];
                proptest::prop_assert!(m.within_travel(m.change_mm(i64::from(p))), "motor {} beyond travel", m.id);
            }
        }
        for window in [1, 20] {
            let fast = common::overspeed(&profile, &rig.wire, window);
            proptest::prop_assert!(fast.is_none(), "over {} ms: {:?}", window, fast);
        }
    }
}

#[test]
fn arming_onto_telemetry_outside_travel_is_refused_with_the_motor() {
    // A broken pack reports every motor at the end of its counter range.
    let mut rig = Rig::new();
    rig.run(0.01);
    let mut t = rig.measured();
    for (i, m) in t.motors.iter_mut().enumerate() {
        m.position = if i % 2 == 0 { i32::MAX } else { i32::MIN };
    }
    rig.console.telemetry(t);
    let sent = rig.act(Action::Arm);
    assert!(sent.is_empty(), "arming was sent: {sent:?}");
    assert!(!rig.console.armed() && !rig.console.arming.is_arming());
    let (_, last) = rig.console.log.back().expect("a message");
    assert!(last.starts_with("cannot arm: motor 1 reports 2147483647 counts"), "{last}");
    assert!(last.contains("outside its travel of -40 to +40 mm"), "{last}");
    let s = rig.console.setpoint(0.001);
    assert_eq!(s.flags, 0, "nothing is enabled");
}

/// Issue 13, item 1: the straight arm is at full reach, so a 1 mm sideways
/// step at the same height is a micrometre out of reach. It is made as far
/// as it goes, and the message says what was held back, by as much as the
/// new shape's own tool pose (forward kinematics) is short of the step.
#[test]
fn the_first_sideways_jog_from_home_is_made_and_says_what_was_held_back() {
    use tendon::kinematics::tool_pose;
    let mut rig = Rig::armed();
    let home = rig.console.arms[0].target.position;
    rig.act(Action::JogXMinus);
    let (_, said) = rig.console.log.back().expect("a message");
    assert!(said.starts_with("step made as far as it goes, at full reach: z "), "{said}");
    assert!(said.ends_with(" um low"), "{said}");
    let arm = &rig.console.profile.arms[0];
    let reached = tool_pose(arm, &rig.console.arms[0].shape).translation.vector;
    let asked = home - tendon::math::Vec3::x();
    // The step is made but for the held-back part, which is small and in z.
    assert!((reached.x - asked.x).abs() < 1e-3, "{reached:?}");
    let low_um = (asked.z - reached.z) * 1e3;
    assert!(low_um > 0.0 && low_um < 10.0, "{low_um} um");
    assert!(said.contains(&format!("z {low_um:.1} um low")), "{said} (FK says {low_um} um)");
    // And it moves: the pack follows to the new shape.
    rig.run(1.0);
    assert!(rig.console.commanded.iter().take(9).any(|&c| c != 0), "the left arm's cables did not move");
}

/// Issue 13, item 1: a jog that cannot be made at all (up, from the straight
/// arm) says which ways the arm can go.
#[test]
fn a_jog_past_full_reach_says_which_ways_the_arm_can_go() {
    let mut rig = Rig::armed();
    rig.act(Action::JogZPlus);
    let (_, said) = rig.console.log.back().expect("a message");
    let ways = said.split("from here a 1 mm step can go ").nth(1).unwrap_or_else(|| panic!("{said}"));
    // Down, and sideways (a micrometre short of the same height), never up.
    assert_eq!(ways, "x+ x- y+ y- z- (robot frame)", "{said}");
}

/// Issue 13, item 5: in axis mode a turn about the tool axis itself is free
/// (the grinder spins): the console says so instead of "reached, 0 it".
#[test]
fn a_roll_in_axis_mode_says_it_is_free() {
    let mut rig = Rig::armed();
    assert_eq!(rig.console.arms[0].mode, tendon::ik::Mode::Axis);
    let before = rig.console.arms[0].target;
    // At home the tool axis is the robot's z: turning about z is a pure roll.
    rig.act(Action::RotZPlus);
    let (_, said) = rig.console.log.back().expect("a message");
    assert!(said.contains("the roll about the tool axis is free in axis mode"), "{said}");
    assert!(said.contains("for pose mode"), "{said}");
    assert_eq!(rig.console.arms[0].target, before);
    // A turn that tilts the axis is a jog as any other.
    rig.act(Action::JogZMinus);
    let said = rig.console.log.len();
    rig.act(Action::RotXPlus);
    assert_eq!(rig.console.log.len(), said, "{:?}", rig.console.log.back());
    let tilt = tendon::math::angle_between(&rig.console.arms[0].target.axis(), &before.axis());
    assert!((tilt.to_degrees() - 2.0).abs() < 1e-9, "the axis tilted by {} degrees", tilt.to_degrees());
}
