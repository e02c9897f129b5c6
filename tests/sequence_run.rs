//! Running a planned sequence in the console against the mock pack: the
//! shipped sample-removal case study runs to the end, every stage in order,
//! its actions at their places, the measured tip on the planned one; a stop
//! halts it, and resuming checks the arm is where the plan has it.

mod common;
use common::Rig;
use tendon::console::action::Action;
use tendon::console::sequence::RunState;
use tendon::kinematics::tool_pose;
use tendon::math::Vec3;
use tendon::path::{Planner, Sequence};

const EXAMPLE: &str = include_str!("../profiles/paths/sample-removal.toml");

/// An armed rig with the example loaded (planned from where the arms are).
fn loaded() -> Rig {
    let mut rig = Rig::armed();
    rig.load_sequence(EXAMPLE, "sample-removal.toml");
    rig
}

fn state(rig: &Rig) -> RunState {
    rig.console.sequence.as_ref().expect("loaded").state.clone()
}

/// Run the stream for `seconds`, fitting the measured shapes every 20 ms as
/// the screen does; calls `each` after every fit.
fn run(rig: &mut Rig, seconds: f64, mut each: impl FnMut(&mut Rig) -> bool) {
    let mut t = 0.0;
    while t < seconds {
        rig.run(0.02);
        rig.console.refresh_measured();
        t += 0.02;
        if !each(rig) {
            return;
        }
    }
}

#[test]
fn the_case_study_runs_to_the_end_in_order_with_its_actions_in_place() {
    let mut rig = loaded();
    rig.act(Action::RunPause);
    assert_eq!(state(&rig), RunState::Running);
    let profile = rig.console.profile.clone();
    let right = profile.arm("right").expect("right").clone();
    let total = rig.console.sequence.as_ref().expect("loaded").plan.total_time;
    let mut stages = Vec::new();
    let mut gripper_closed_at = None;
    run(&mut rig, total + 10.0, |rig| {
        let run = rig.console.sequence.as_ref().expect("loaded");
        if let Some(place) = run.place(&rig.console.profile, run.clock)
            && stages.last() != Some(&place.stage)
        {
            stages.push(place.stage);
        }
        if gripper_closed_at.is_none() && rig.console.gripper_closed {
            let (shape, _) = rig.console.arms[1].measured.expect("measured");
            gripper_closed_at = Some(tool_pose(&right, &shape).translation.vector);
        }
        run.state == RunState::Running
    });
    let run = rig.console.sequence.as_ref().expect("loaded");
    assert_eq!(run.state, RunState::Finished, "{:?}", rig.console.log);
    // On the wire, every cable within its speed limit over one tick and over
    // twenty (an arm that waited while the other moved used to jump most of its
    // first interval when its turn came).
    for window in [1, 20] {
        assert_eq!(common::overspeed(&profile, &rig.wire, window), None, "over {window} ms");
    }
    assert_eq!(stages, vec![0, 3, 4, 5, 7, 8, 10], "every motion stage, in order");
    // The gripper closed with the right arm at the plate's edge.
    let at = gripper_closed_at.expect("the gripper closed");
    assert!((at - Vec3::new(30.0, 0.0, 530.0)).norm() < 0.5, "closed at {at:?}");
    let said: Vec<&str> =
        rig.console.log.iter().map(|(_, m)| m.as_str()).filter(|m| m.starts_with("sequence: ")).collect();
    assert_eq!(
        said,
        [
            "sequence: close the gripper",
            "sequence: spindle on at 8000 rpm",
            "sequence: spindle off",
            "sequence: open the gripper"
        ]
    );
    // The measured tip followed the plan: within the mock's tracking error,
    // far inside the prototype's 2.5 mm mean.
    assert!(run.tracking.count > 5000);
    assert!(
        run.tracking.mean() < 0.2 && run.tracking.max < 1.0,
        "mean {} max {}",
        run.tracking.mean(),
        run.tracking.max
    );
    assert!(!rig.console.spindle_on && !rig.console.gripper_closed);
    // The stream followed the arms home.
    for (arm, state) in profile.arms.iter().zip(&rig.console.arms) {
        assert!((state.shape.0 - arm.home.0).norm() < 1e-9, "{} arm not home", arm.name);
    }
}

#[test]
fn a_stop_halts_the_run_and_resuming_needs_the_arm_where_the_plan_has_it() {
    let mut rig = loaded();
    rig.act(Action::RunPause);
    run(&mut rig, 4.0, |_| true);
    rig.act(Action::Stop);
    assert!(matches!(state(&rig), RunState::Paused { halted: Some(_) }), "{:?}", state(&rig));
    let clock = rig.console.sequence.as_ref().expect("loaded").clock;
    run(&mut rig, 0.5, |_| true);
    assert_eq!(rig.console.sequence.as_ref().expect("loaded").clock, clock, "nothing advances while halted");
    // Disarmed: resuming is refused.
    rig.act(Action::RunPause);
    assert!(matches!(state(&rig), RunState::Paused { .. }));
    rig.act(Action::ClearFault);
    rig.run(0.05);
    // The stop is latched: arming waits for its reset.
    rig.act(Action::Arm);
    rig.run(0.05);
    assert!(!rig.console.armed() && rig.console.estop());
    rig.act(Action::ResetStop);
    rig.act(Action::Arm);
    rig.run(0.05);
    // Jogged away, it may not resume.
    rig.act(Action::SelectRight);
    rig.act(Action::StepLarger);
    rig.act(Action::JogZMinus);
    run(&mut rig, 2.0, |_| true);
    rig.act(Action::RunPause);
    assert!(matches!(state(&rig), RunState::Paused { .. }));
    let said = &rig.console.log.back().expect("a message").1;
    assert!(said.contains("mm from where the plan has it"), "{said}");
    // Back where it was, it resumes.
    rig.act(Action::JogZPlus);
    run(&mut rig, 2.0, |_| true);
    rig.act(Action::RunPause);
    assert_eq!(state(&rig), RunState::Running, "{:?}", rig.console.log.back());
}

#[test]
fn stepping_stops_at_each_waypoint_and_a_failed_preflight_never_runs() {
    let mut rig = loaded();
    rig.act(Action::StepForward);
    run(&mut rig, 10.0, |rig| state(rig) == RunState::Running);
    let run_state = rig.console.sequence.as_ref().expect("loaded");
    assert_eq!(run_state.state, RunState::Paused { halted: None });
    let first = run_state.waypoint_times().next().expect("a waypoint");
    assert!((run_state.clock - first).abs() < 1e-9, "paused at {} not {first}", run_state.clock);
    rig.act(Action::StepBack);
    run(&mut rig, 10.0, |rig| state(rig) == RunState::Running);
    assert_eq!(rig.console.sequence.as_ref().expect("loaded").clock, 0.0);

    let mut rig = Rig::armed();
    let bad = EXAMPLE.replace("[-60.0, 20.0, 530.0]", "[-60.0, 20.0, 700.0]");
    let sequence = Sequence::from_toml(&bad, "bad.toml").expect("reads");
    let start = rig.console.start_shapes();
    let plan = Planner::new(&rig.console.profile).plan_from(&sequence, &start);
    rig.console.loaded("bad.toml".into(), Ok((sequence, plan)), start);
    assert!(rig.console.log.back().is_some_and(|(_, m)| m.contains("preflight FAILED") && m.contains("waypoint 3")));
    rig.act(Action::RunPause);
    assert_eq!(state(&rig), RunState::Failed);
    assert!(rig.console.log.back().is_some_and(|(_, m)| m.contains("refused: the preflight failed")));
}
