//! Findings of an independent safety review, each a test on the wire or on the
//! console's state: the spindle after a re-arm, the waiting arm at a resume, a
//! refused move onto the plan, the run's clock at a pause, a load that lands
//! during a run, arming on stale telemetry, and waiting jogs.

mod common;
use common::Rig;
use tendon::console::action::Action;
use tendon::console::sequence::RunState;
use tendon::console::state::Effect;
use tendon::link::protocol::{MOTION_ENABLED, PackState, Setpoint, errors};
use tendon::motion::job::Outcome;
use tendon::path::{Planner, Sequence};

const EXAMPLE: &str = include_str!("../profiles/paths/sample-removal.toml");

/// A left-arm move at 40 mm/s of tip: its fastest cable at about 13 mm/s (of 25).
const FAST: &str = r#"
name = "fast"
tool_axis = [0.0, 0.0, 1.0]
[[stages]]
kind = "move"
arm = "left"
feed_mm_s = 40.0
waypoints = [[-80.0, 0.0, 550.0], [-40.0, 0.0, 530.0], [-80.0, 0.0, 530.0]]
"#;

fn loaded() -> Rig {
    loaded_with(EXAMPLE)
}

fn loaded_with(text: &str) -> Rig {
    let mut rig = Rig::armed();
    rig.load_sequence(text, "sample-removal.toml");
    rig
}

fn state(rig: &Rig) -> RunState {
    rig.console.sequence.as_ref().expect("loaded").state.clone()
}

fn run(rig: &mut Rig, seconds: f64) {
    let mut t = 0.0;
    while t < seconds {
        rig.run(0.02);
        rig.console.refresh_measured();
        t += 0.02;
    }
}

fn said(rig: &Rig, text: &str) -> bool {
    rig.console.log.iter().any(|(_, m)| m.contains(text))
}

/// Largest one-tick change of any cable motor's command, over its speed limit's allowance.
fn worst_step(rig: &Rig, wire: &[Setpoint]) -> (u8, f64) {
    let mut worst = (0, 0.0);
    for run in wire.split(|s| s.flags & MOTION_ENABLED == 0) {
        for w in run.windows(2) {
            for m in &rig.console.profile.motors {
                let i = usize::from(m.id) - 1;
                let moved = f64::from((w[1].positions[i] - w[0].positions[i]).abs());
                let r = moved / common::most_counts(m, 0.001);
                if r > worst.1 {
                    worst = (m.id, r);
                }
            }
        }
    }
    worst
}

/// Finding 1: The spindle was on, the pack faulted; after clear fault and arm, with no
/// key pressed, the spindle spins up again on the first armed setpoint.
#[test]
fn re_arming_after_a_fault_does_not_restart_the_spindle() {
    let mut rig = Rig::armed();
    rig.act(Action::SpindleToggle);
    rig.run(0.1);
    assert!(rig.wire.last().unwrap().spindle_rpm > 0, "the spindle runs as asked");
    // A cause that goes when told (an overheated winding would take 17 s to cool).
    rig.pack.inject(0, errors::OVER_CURRENT);
    rig.run(0.3);
    assert_eq!(rig.measured().state, PackState::Fault);
    rig.pack.remove_cause(0);
    rig.act(Action::ClearFault);
    rig.run(0.05);
    rig.act(Action::Arm);
    rig.run(0.05);
    assert!(rig.console.armed());
    rig.wire.clear();
    rig.run(0.2);
    let rpm = rig.wire.iter().map(|s| s.spindle_rpm).max().unwrap();
    assert_eq!(rpm, 0, "the spindle restarted at {rpm} rpm after re-arming with no key pressed");
}

/// Finding 2: While a run is paused, the arm that is not moving is jogged (allowed);
/// resuming checks only the arm the plan moves now. When the jogged arm's
/// stage comes, the stream puts it back on the plan in a single tick.
#[test]
fn resuming_checks_the_arm_that_waits_too() {
    let mut rig = loaded();
    rig.act(Action::RunPause);
    run(&mut rig, 0.5); // the right arm approaches
    rig.act(Action::RunPause);
    // It slows to rest within the cables' acceleration, then pauses.
    run(&mut rig, 0.5);
    assert_eq!(state(&rig), RunState::Paused { halted: None });
    // Jog the left arm (which waits while the right approaches) by 0.5 mm:
    // within the 1 mm a resume allows.
    rig.act(Action::SelectLeft);
    rig.act(Action::StepSmaller);
    for _ in 0..5 {
        rig.act(Action::JogZMinus);
    }
    run(&mut rig, 1.0);
    assert!(!rig.console.arms[0].in_motion());
    rig.act(Action::SelectRight);
    rig.act(Action::RunPause);
    assert_eq!(state(&rig), RunState::Running, "{:?}", rig.console.log.back());
    rig.wire.clear();
    run(&mut rig, 10.0); // through the left arm's approach
    assert!(
        !said(&rig, "speed guard"),
        "the waiting arm was put back on the plan in one tick; log: {:?}",
        rig.console.log.iter().rev().take(3).collect::<Vec<_>>()
    );
    let (motor, ratio) = worst_step(&rig, &rig.wire);
    assert!(ratio <= 1.0, "motor {motor} moved {ratio:.1} times its speed limit in one tick");
}

/// Finding 3: A move onto the plan that is refused leaves the run RUNNING: its clock
/// then drives the arm from where it is to the plan's shape in one tick.
#[test]
fn a_refused_transit_does_not_leave_the_run_running() {
    let mut rig = loaded();
    // Jog the right arm 0.5 mm off the plan's start (within the 1 mm allowed).
    rig.act(Action::SelectRight);
    rig.act(Action::StepSmaller);
    for _ in 0..5 {
        rig.act(Action::JogZMinus);
    }
    run(&mut rig, 1.0);
    assert!(!said(&rig, "refused"), "{:?}", rig.console.log);
    let effects = rig.console.act(Action::RunPause);
    let job = effects
        .into_iter()
        .find_map(|e| if let Effect::Solve(job) = e { Some(job) } else { None })
        .expect("a transit onto the plan");
    // The transit's check refuses it (as check_move may: clearance, travel, bending).
    let refused =
        Outcome { id: job.id, arm: job.arm, solved: None, shortfall: None, result: Err("refused for the test".into()) };
    let effects = rig.console.solved(refused);
    rig.apply(effects);
    rig.wire.clear();
    run(&mut rig, 0.2);
    let (motor, ratio) = worst_step(&rig, &rig.wire);
    assert!(
        state(&rig) != RunState::Running && !said(&rig, "speed guard") && ratio <= 1.0,
        "the run went on without its transit: motor {motor} stepped {ratio:.1} times its limit; {:?}",
        rig.console.log.iter().rev().take(3).collect::<Vec<_>>()
    );
}

/// Finding 4: A pause (or a step to an inserted point, or a change of the speed
/// override) mid-segment changes the commanded speed in one tick: the stream's
/// own acceleration is far beyond the cables' limit.
#[test]
fn pausing_mid_segment_keeps_the_acceleration_limit() {
    // First pass: when is a cable fastest?
    let mut rig = loaded_with(FAST);
    rig.act(Action::RunPause);
    let total = rig.console.sequence.as_ref().unwrap().plan.total_time;
    run(&mut rig, total + 1.0);
    let w = &rig.wire;
    let mut best = (0usize, 0.0f64);
    for k in 10..w.len() {
        if w[k].flags & MOTION_ENABLED == 0 || w[k - 10].flags & MOTION_ENABLED == 0 {
            continue;
        }
        for m in &rig.console.profile.motors {
            let i = usize::from(m.id) - 1;
            let v = f64::from((w[k].positions[i] - w[k - 10].positions[i]).abs()) / 0.01 / m.counts_per_mm().abs();
            if v > best.1 {
                best = (k, v);
            }
        }
    }
    // The wire starts 15 ms before the run: pause there in a second run.
    let at = best.0 as f64 * 0.001 - 0.015;
    let mut rig = loaded_with(FAST);
    rig.act(Action::RunPause);
    rig.run(at - 0.02);
    rig.wire.clear();
    rig.run(0.02);
    rig.act(Action::RunPause);
    rig.run(0.02);
    let w = &rig.wire;
    let n = w.len();
    let mut worst = (0u8, 0.0f64, 0.0f64);
    for m in &rig.console.profile.motors {
        let i = usize::from(m.id) - 1;
        let per_mm = m.counts_per_mm().abs();
        // mm/s over the 10 ms before the pause and the 10 ms after it.
        let before = f64::from(w[19].positions[i] - w[9].positions[i]) / 0.01 / per_mm;
        let after = f64::from(w[n - 1].positions[i] - w[n - 11].positions[i]) / 0.01 / per_mm;
        // What the limit allows over the 20 ms between the two, and a count of rounding at each end.
        let allowed = m.accel_limit * 0.02 + 4.0 / 0.01 / per_mm;
        let r = (after - before).abs() / allowed;
        if r > worst.1 {
            worst = (m.id, r, before);
        }
    }
    assert!(
        worst.1 <= 1.0,
        "fastest cable {:.2} mm/s; at the pause motor {} went from {:.2} mm/s to rest in a tick: {:.1} times what its acceleration limit allows",
        best.1,
        worst.0,
        worst.2,
        worst.1
    );
}

/// Finding 5: A sequence loaded (planned on the blocking pool) while the run was
/// resumed replaces the running sequence mid-motion, without halting it, and
/// leaves the spindle on.
#[test]
fn a_load_that_lands_during_a_run_does_not_replace_it_silently() {
    let mut rig = loaded();
    rig.act(Action::RunPause);
    // Into the cut: the spindle is on.
    let mut t = 0.0;
    while !rig.console.spindle_on && t < 60.0 {
        run(&mut rig, 0.1);
        t += 0.1;
    }
    run(&mut rig, 3.0);
    assert!(rig.console.spindle_on);
    assert_eq!(state(&rig), RunState::Running);
    // The answer to a load asked while paused arrives now.
    let sequence = Sequence::from_toml(EXAMPLE, "sample-removal.toml").expect("reads");
    let start = rig.console.start_shapes();
    let plan = Planner::new(&rig.console.profile).plan_from(&sequence, &start);
    rig.console.loaded("sample-removal.toml".into(), Ok((sequence, plan)), start);
    assert!(
        state(&rig) == RunState::Running || !rig.console.spindle_on,
        "the running sequence was replaced (now {:?}) with the spindle left on; log: {:?}",
        state(&rig),
        rig.console.log.back()
    );
}

/// Finding 6: Stop, then arm at once: the console still holds telemetry from before
/// the quick-stop reached the pack, and takes that ARMED as the answer to the
/// new enable.
#[test]
fn arming_is_not_completed_by_telemetry_older_than_the_enable() {
    let mut rig = Rig::armed();
    let stale = rig.measured();
    assert_eq!(stale.state, PackState::Armed);
    // The stop leaves the console; the pack has not heard it yet.
    let _ = rig.console.act(Action::Stop);
    let _ = rig.console.act(Action::Arm);
    // A telemetry frame the pack sent before it heard either command.
    rig.console.now += 0.001;
    rig.console.telemetry(stale);
    assert!(!rig.console.armed(), "armed on a frame sent before the stop was even received");
}

/// Finding 7: Jogs typed faster than they are solved wait their turn, but the arm
/// (and step, frame, mode) they act on is read when their turn comes: select
/// the other arm meanwhile and the left arm's jogs move the right arm.
#[test]
fn a_waiting_jog_moves_the_arm_it_was_typed_for() {
    let mut rig = Rig::armed();
    rig.act(Action::StepLarger); // 5 mm
    rig.act(Action::JogZMinus); // the left arm bends a little (from straight)
    rig.run(0.5);
    // Three jogs of the left arm; the first is being solved.
    let mut jobs: Vec<Box<tendon::motion::job::Job>> = Vec::new();
    for _ in 0..3 {
        for e in rig.console.act(Action::JogZMinus) {
            if let Effect::Solve(job) = e {
                jobs.push(job);
            }
        }
    }
    assert_eq!(jobs.len(), 1, "one in flight, two waiting");
    // The operator selects the right arm before the solver answers.
    rig.console.act(Action::SelectRight);
    let mut arms = vec![jobs[0].arm];
    let mut next = jobs.pop();
    while let Some(job) = next.take() {
        for e in rig.console.solved(job.run()) {
            if let Effect::Solve(job) = e {
                arms.push(job.arm);
                next = Some(job);
            }
        }
    }
    assert_eq!(arms, vec![0, 0, 0], "jobs for arms {arms:?}: the left arm's jogs moved the right arm");
}
