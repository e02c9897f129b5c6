//! The motion layer and the arming state machine, against the mock pack and on
//! the wire: nothing moves that nobody asked for, the console is armed only
//! while the pack is, every transit keeps to its checked line in shape space,
//! and every cable keeps to its speed limit whatever the encoder resolution.
//! Expected values come from the profile's physics (drum, encoder, limits) and
//! the cable model, not from the motion layer's own numbers.

mod common;
use common::{Rig, most_counts, overspeed};
use tendon::cables::{cable_lengths, straight_lengths};
use tendon::console::action::Action;
use tendon::link::protocol::{Command, MOTION_ENABLED, Message, PackState, Setpoint, errors};
use tendon::path::plan::lerp;
use tendon::profile::{BUILTIN_TEXT, Profile};
use tendon::shape::{ArmShape, CABLES};

fn enabled(wire: &[Setpoint]) -> Vec<Setpoint> {
    wire.iter().filter(|s| s.flags & MOTION_ENABLED != 0).copied().collect()
}

fn said(rig: &Rig, text: &str) -> bool {
    rig.console.log.iter().any(|(_, m)| m.contains(text))
}

/// Run until no arm has a move under way (at most `seconds`).
fn arrive(rig: &mut Rig, seconds: f64) {
    let mut t = 0.0;
    while t < seconds && rig.console.arms.iter().any(|a| a.in_motion()) {
        rig.run(0.01);
        t += 0.01;
    }
    assert!(rig.console.arms.iter().all(|a| !a.in_motion()), "still moving after {seconds} s");
}

#[test]
fn after_a_fault_and_re_arming_nothing_moves_until_a_key() {
    let mut rig = Rig::armed();
    rig.act(Action::StepLarger);
    for _ in 0..4 {
        rig.act(Action::JogZMinus);
    }
    // A fault 50 ms into the 20 mm jog.
    rig.run(0.05);
    rig.pack.inject(0, errors::OVER_CURRENT);
    rig.run(0.5);
    assert_eq!(rig.measured().state, PackState::Fault);
    assert!(!rig.console.armed());
    rig.pack.remove_cause(0);
    rig.act(Action::ClearFault);
    rig.run(0.05);
    rig.act(Action::Arm);
    rig.run(0.05);
    assert!(rig.console.armed(), "{:?}", rig.console.log);
    let at_arming = rig.measured().motors.map(|m| m.position);
    rig.wire.clear();
    rig.run(1.0);
    let sent = enabled(&rig.wire);
    assert!(sent.len() > 900, "the stream ran armed");
    for s in &sent {
        for (m, (&p, &a)) in s.positions.iter().zip(&at_arming).enumerate() {
            // Held where the motors were when the pack enabled them (the
            // encoder's noise aside): the old 20 mm goal is gone.
            assert!((p - a).abs() <= 2, "motor {} commanded {p}, measured {a} at arming", m + 1);
        }
        assert_eq!(s.positions, sent[0].positions, "the command moved with no key pressed");
    }
}

#[test]
fn a_pack_that_goes_idle_on_its_own_disarms_the_console_and_halts_a_run() {
    let mut rig = Rig::armed();
    rig.load_sequence(include_str!("../profiles/paths/sample-removal.toml"), "sample-removal.toml");
    rig.act(Action::RunPause);
    rig.run(1.0);
    let clock = rig.console.sequence.as_ref().expect("loaded").clock;
    assert!(clock > 0.5, "the run advanced");
    // The pack loses its enable: a disable the console never sent.
    rig.send(Message::command(Command::Disable, 0));
    rig.run(0.002);
    assert!(!rig.console.armed());
    assert!(said(&rig, "DISARMED: the pack reports IDLE on its own"), "{:?}", rig.console.log);
    let halted = rig.console.sequence.as_ref().expect("loaded").clock;
    rig.wire.clear();
    rig.run(0.5);
    assert!(enabled(&rig.wire).is_empty(), "motion enabled while the pack is idle");
    assert_eq!(rig.console.sequence.as_ref().expect("loaded").clock, halted, "the run's clock went on");
    rig.act(Action::JogXPlus);
    assert!(rig.console.log.back().is_some_and(|(_, m)| m.starts_with("refused: disarmed")));
}

#[test]
fn a_lost_command_is_sent_again_and_one_never_answered_is_a_fault_of_the_link() {
    let mut rig = Rig::new();
    rig.run(0.01);
    // The enable's first send is lost, as a lost datagram would be.
    let _ = rig.console.act(Action::Arm);
    // Sent again within the resend period: the pack arms, the console follows.
    rig.run(0.1);
    assert_eq!(rig.measured().state, PackState::Armed);
    assert!(rig.console.armed(), "{:?}", rig.console.log);

    // A pack that never answers: the console gives up, disarmed, and says why.
    let mut rig = Rig::new();
    rig.run(0.01);
    rig.drop_commands = true;
    rig.act(Action::Arm);
    rig.run(0.7);
    assert!(!rig.console.armed() && !rig.console.arming.is_arming());
    assert!(said(&rig, "not armed: the pack still reports IDLE"), "{:?}", rig.console.log);
    rig.act(Action::Disarm);
    rig.run(0.7);
    assert!(said(&rig, "the pack did not acknowledge disarm in 0.5 s"), "{:?}", rig.console.log);
}

#[test]
fn arming_needs_telemetry() {
    let mut rig = Rig::new();
    assert!(rig.act(Action::Arm).is_empty());
    assert!(said(&rig, "cannot arm: no telemetry from the pack yet"));
}

#[test]
fn home_keeps_to_the_straight_line_in_shape_space_at_half_speed() {
    let mut rig = Rig::armed();
    rig.bend(6);
    arrive(&mut rig, 10.0);
    let profile = rig.console.profile.clone();
    let arm = &profile.arms[0];
    let from = rig.console.arms[0].shape;
    let motors: Vec<_> = arm.cables.iter().map(|c| *profile.motor(c.motor).expect("motor")).collect();
    rig.wire.clear();
    rig.act(Action::Home);
    arrive(&mut rig, 20.0);
    let sent = enabled(&rig.wire);
    // The line in shape space, finely: its cables at each of 4001 points.
    let line: Vec<[f64; CABLES]> = (0..=4000)
        .map(|j| {
            let l = cable_lengths(arm, &lerp(&from, &arm.home, f64::from(j) / 4000.0)) - straight_lengths(arm);
            std::array::from_fn(|c| l[c])
        })
        .collect();
    let mut worst = 0.0f64;
    for s in &sent {
        // The commanded cables, mm, from the counts through the drums.
        let cables: [f64; CABLES] = std::array::from_fn(|c| {
            let m = &motors[c];
            let per_mm = m.direction * f64::from(m.counts_per_rev) / (std::f64::consts::TAU * m.drum_radius);
            f64::from(s.positions[usize::from(m.id) - 1]) / per_mm
        });
        let off = line
            .iter()
            .map(|l| (0..CABLES).map(|c| (l[c] - cables[c]).abs()).fold(0.0, f64::max))
            .fold(f64::INFINITY, f64::min);
        worst = worst.max(off);
    }
    // A count is 1/261 mm of cable; the line's points are at most 0.02 mm apart.
    assert!(worst < 0.03, "the way home strays {worst:.3} mm of cable from the line in shape space");
    // At half the speed limits, and taking no less time than that allows.
    let moved: Vec<f64> = (0..CABLES).map(|c| (line[4000][c] - line[0][c]).abs()).collect();
    let least = (0..CABLES).map(|c| moved[c] / (0.5 * motors[c].speed_limit)).fold(0.0, f64::max);
    let took = sent.len() as f64 * 0.001;
    assert!(took >= least && took < least + 1.0, "home took {took:.3} s; at half speed it needs {least:.3} s");
    let mut half = (*profile).clone();
    for m in &mut half.motors {
        m.speed_limit *= 0.5;
    }
    assert_eq!(overspeed(&half, &rig.wire, 20), None, "faster than half speed over 20 ms");
}

#[test]
fn the_speed_limit_holds_with_a_coarse_encoder() {
    // 1024 counts per revolution on a 10 mm drum: 16.3 counts per mm, a third
    // of a count per millisecond at 20 mm/s.
    let text = BUILTIN_TEXT.replace("counts_per_rev = 16384", "counts_per_rev = 1024");
    let profile = Profile::from_toml(&text, "coarse").expect("valid");
    let mut rig = Rig::with(profile.clone());
    rig.run(0.01);
    rig.act(Action::Arm);
    rig.run(0.01);
    rig.wire.clear();
    rig.bend(4);
    arrive(&mut rig, 10.0);
    for window in [1, 50, 200] {
        assert_eq!(overspeed(&profile, &rig.wire, window), None, "over {window} ms");
    }
    // And it does move, near its limit: some cable over 200 ms at more than
    // half its speed.
    let sent = enabled(&rig.wire);
    let fastest = sent
        .windows(201)
        .flat_map(|w| {
            profile.motors.iter().map(move |m| {
                let i = usize::from(m.id) - 1;
                f64::from((w[200].positions[i] - w[0].positions[i]).abs()) / most_counts(m, 0.2)
            })
        })
        .fold(0.0, f64::max);
    assert!(fastest > 0.5, "the fastest cable used {:.0}% of its limit", fastest * 100.0);
}

#[test]
fn resuming_checks_where_the_arm_is_measured_not_where_it_was_sent() {
    let mut rig = Rig::armed();
    rig.load_sequence(include_str!("../profiles/paths/sample-removal.toml"), "sample-removal.toml");
    // A pack that reports the right arm's cables 2 mm off where they are sent,
    // with no redraw in between: the telemetry alone refreshes the measured arm.
    let offset = |t: &mut tendon::link::protocol::Telemetry| {
        // Motor 10, the right arm's first base cable, 2 mm longer: the base bends.
        t.motors[9].position += 2 * 261;
    };
    let mut t = rig.measured();
    offset(&mut t);
    rig.console.telemetry(t);
    rig.console.now += 0.05;
    let mut t = rig.measured();
    offset(&mut t);
    rig.console.telemetry(t);
    rig.act(Action::RunPause);
    assert!(
        rig.console
            .log
            .back()
            .is_some_and(|(_, m)| m.contains("right arm is") && m.contains("from where the plan has it")),
        "{:?}",
        rig.console.log.back()
    );
    assert_eq!(rig.console.sequence.as_ref().expect("loaded").state.name(), "READY");
}

#[test]
fn a_profile_without_a_spindle_never_turns_one_and_the_speed_stays_within_its_top() {
    let mut rig = Rig::armed();
    for _ in 0..30 {
        rig.act(Action::SpindleFaster);
    }
    rig.act(Action::SpindleToggle);
    rig.run(0.01);
    let top = rig.console.profile.spindle.as_ref().expect("a spindle").max_rpm;
    assert!(rig.wire.iter().all(|s| f64::from(s.spindle_rpm) <= top));
    assert_eq!(f64::from(rig.wire.last().expect("sent").spindle_rpm), top);

    // The [spindle] table, to its last field (accel_rpm_s), goes.
    let start = BUILTIN_TEXT.find("[spindle]").expect("a spindle section");
    let end = BUILTIN_TEXT[start..].find("accel_rpm_s").map(|i| start + i).expect("accel_rpm_s");
    let end = BUILTIN_TEXT[end..].find('\n').map_or(BUILTIN_TEXT.len(), |i| end + i);
    let text = format!("{}{}", &BUILTIN_TEXT[..start], &BUILTIN_TEXT[end..]);
    let profile = Profile::from_toml(&text, "no spindle").expect("valid");
    assert!(profile.spindle.is_none());
    let mut rig = Rig::with(profile);
    rig.run(0.01);
    rig.act(Action::Arm);
    rig.run(0.01);
    rig.act(Action::SpindleToggle);
    assert!(said(&rig, "refused: this robot's profile has no spindle"));
    rig.run(0.05);
    assert!(rig.wire.iter().all(|s| s.spindle_rpm == 0));
}

/// The least gap between two arms' bodies beyond their radii, mm.
fn gap(profile: &Profile, left: &ArmShape, right: &ArmShape) -> f64 {
    let a = tendon::kinematics::body(&profile.arms[0], left);
    let b = tendon::kinematics::body(&profile.arms[1], right);
    a.iter()
        .flat_map(|x| b.iter().map(move |y| (x.centre - y.centre).norm() - x.radius - y.radius))
        .fold(f64::INFINITY, f64::min)
}

#[test]
fn a_move_is_checked_against_where_the_other_arm_will_be_on_its_way_not_only_its_goal() {
    use tendon::ik::{Settings, Target};
    use tendon::motion::job::{Goal, Job};
    let profile = std::sync::Arc::new(Profile::builtin().expect("valid"));
    let margin = profile.clearance_margin;
    let bend =
        |theta_deg: f64, phi: f64| ArmShape::from_theta_phi([(theta_deg.to_radians(), phi), (0.0, 0.0), (0.0, 0.0)]);
    // The smallest base bend at which the arms, both bent towards each other,
    // come inside the margin, while the right one bent so is clear of a
    // straight left arm.
    let theta = (1..90)
        .map(f64::from)
        .find(|&t| gap(&profile, &bend(t, 0.0), &bend(t, std::f64::consts::PI)) < margin - 1.0)
        .expect("some bend brings them together");
    let right_goal = bend(theta, std::f64::consts::PI);
    let straight = ArmShape::straight();
    assert!(gap(&profile, &straight, &right_goal) > margin + 1.0, "the goal alone is clear");
    let job = |other: Vec<ArmShape>| Job {
        id: 1,
        arm: 1,
        profile: profile.clone(),
        settings: Settings::new(&profile),
        goal: Goal::Shape {
            shape: right_goal,
            target: Target::from_pose(&tendon::kinematics::tool_pose(&profile.arms[1], &right_goal)),
        },
        from: straight,
        from_counts: [0.0; CABLES],
        other: Some((0, other)),
        speed_scale: 1.0,
    };
    // Against the left arm resting straight: the move goes.
    assert!(job(vec![straight]).run().result.is_ok());
    // Against the left arm on its way out to the same bend and back: refused.
    let out_and_back = vec![straight, bend(theta * 0.5, 0.0), bend(theta, 0.0), bend(theta * 0.5, 0.0), straight];
    let outcome = job(out_and_back).run();
    let why = outcome.result.expect_err("the move must be refused");
    assert!(why.starts_with("on the way the arm would come") && why.contains("left arm"), "{why}");
}

/// What happens to the robot in a random history.
#[derive(Debug, Clone, Copy)]
enum Event {
    Key(Action),
    Fault(usize),
    CauseGone,
    LinkLoss,
    PackRestart,
    LoadCut,
}

fn event() -> impl proptest::strategy::Strategy<Value = Event> {
    use proptest::prelude::*;
    let keys = [
        Action::Arm,
        Action::Stop,
        Action::Disarm,
        Action::ClearFault,
        Action::Home,
        Action::SelectLeft,
        Action::SelectRight,
        Action::StepLarger,
        Action::JogXPlus,
        Action::JogXMinus,
        Action::JogYPlus,
        Action::JogZMinus,
        Action::JogZMinus,
        Action::JogZPlus,
        Action::RotXPlus,
        Action::GripperClose,
        Action::GripperOpen,
        Action::RunPause,
        Action::StepForward,
        Action::Abort,
    ];
    prop_oneof![
        8 => (0..keys.len()).prop_map(move |i| Event::Key(keys[i])),
        1 => (0usize..19).prop_map(Event::Fault),
        1 => Just(Event::CauseGone),
        1 => Just(Event::LinkLoss),
        1 => Just(Event::PackRestart),
        1 => Just(Event::LoadCut),
    ]
}

/// The keys that ask for motion.
fn moves(action: Action) -> bool {
    use Action::*;
    matches!(
        action,
        Home | JogXPlus
            | JogXMinus
            | JogYPlus
            | JogZMinus
            | JogZPlus
            | RotXPlus
            | GripperClose
            | GripperOpen
            | RunPause
            | StepForward
    )
}

proptest::proptest! {
    #![proptest_config(proptest::prelude::ProptestConfig::with_cases(64))]

    /// Random operator histories with faults, loss and restarts, checked on
    /// the wire: nothing moves after arming until a key asks; no cable over
    /// its speed limit over 1 or 20 ms; the arms' commanded bodies never
    /// inside the clearance margin; the console never armed while the pack is not.
    #[test]
    fn whatever_happens_nothing_moves_unasked_and_every_limit_holds(
        history in proptest::collection::vec((event(), 1usize..400), 1..30)
    ) {
        let mut rig = Rig::armed();
        let profile = (*rig.console.profile).clone();
        let mut held: Option<[i32; 19]> = None;
        // Armed since the last motion key: the first enabled setpoint is held.
        let mut hold_next = false;
        let mut was_armed = rig.console.armed();
        for (event, pause_ms) in history {
            match event {
                Event::Key(action) => {
                    if moves(action) {
                        held = None;
                        hold_next = false;
                    }
                    rig.act(action);
                }
                Event::Fault(m) => rig.pack.inject(m, errors::OVER_CURRENT),
                Event::CauseGone => (0..19).for_each(|m| rig.pack.remove_cause(m)),
                Event::LinkLoss => {
                    rig.silence(0.3);
                    rig.console.lost();
                }
                Event::PackRestart => rig.restart_pack(),
                Event::LoadCut => rig.load_sequence(common::live::SHORT_CUT, "cut.toml"),
            }
            for tick in 0..pause_ms {
                rig.run(0.001);
                let Some(s) = rig.wire.last().copied() else { continue };
                let armed = rig.console.armed();
                proptest::prop_assert!(!armed || rig.pack.state == PackState::Armed, "armed while the pack is {:?}", rig.pack.state);
                if armed && !was_armed {
                    hold_next = true;
                }
                was_armed = armed;
                if hold_next && s.flags & MOTION_ENABLED != 0 {
                    held = Some(s.positions);
                    hold_next = false;
                }
                if let (Some(h), true) = (held, s.flags & MOTION_ENABLED != 0) {
                    proptest::prop_assert_eq!(s.positions, h, "moved with no key since arming");
                }
                if tick % 25 == 0 && s.flags & MOTION_ENABLED != 0 {
                    let shapes: Vec<ArmShape> = (0..2).map(|i| commanded_shape(&rig, &profile, &s, i)).collect();
                    let g = gap(&profile, &shapes[0], &shapes[1]);
                    proptest::prop_assert!(g > profile.clearance_margin - 0.5, "the arms came {:.2} mm apart", g);
                }
            }
        }
        for window in [1, 20] {
            let fast = overspeed(&profile, &rig.wire, window);
            proptest::prop_assert!(fast.is_none(), "over {} ms: {:?}", window, fast);
        }
    }
}

/// Arm `i`'s shape from a setpoint's counts, through the drums and the cable model.
fn commanded_shape(rig: &Rig, profile: &Profile, s: &Setpoint, i: usize) -> ArmShape {
    let arm = &profile.arms[i];
    let straight = straight_lengths(arm);
    let lengths = tendon::cables::CableLengths::from_fn(|c, _| {
        let m = profile.motor(arm.cables[c].motor).expect("motor");
        straight[c] + m.change_mm(i64::from(s.positions[usize::from(m.id) - 1]))
    });
    tendon::cables::shape_from_lengths(arm, &lengths, &rig.console.arms[i].shape).0
}
