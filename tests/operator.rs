//! The console as an operator meets it (issue 13): a latched E-STOP, second
//! presses for what cannot be undone, keys that do nothing the screen cannot
//! show, an answer to every key that ages visibly, whole messages, a failed
//! preflight that says so, and key maps that agree with each other.

mod common;
use common::Rig;
use common::screen::{line_with, screen};
use tendon::console::action::Action;
use tendon::console::keymap::Keymap;
use tendon::console::sequence::RunState;
use tendon::console::state::{CONFIRM_WITHIN, Effect, MIN_SIZE};
use tendon::kinematics::tool_pose;
use tendon::link::protocol::{Command, MOTION_ENABLED, Message, Reply};
use tendon::shape::ArmShape;

const EXAMPLE: &str = include_str!("../profiles/paths/sample-removal.toml");

fn commands(sent: &[Message]) -> Vec<Command> {
    sent.iter()
        .filter_map(|m| match m {
            Message::Command { code, .. } => tendon::link::protocol::command(*code),
            _ => None,
        })
        .collect()
}

fn last(rig: &Rig) -> String {
    rig.console.last_word().map(|(_, m)| m.to_string()).unwrap_or_default()
}

/// Nothing is commanded anywhere but where the motors are, and they stay
/// there, for `seconds`: within the encoders' noise (a count or two, and the
/// console's own 3-count settling band).
fn nothing_moves(rig: &mut Rig, seconds: f64) {
    const NOISE: i32 = 3;
    let at_start: Vec<i32> = rig.measured().motors.iter().map(|m| m.position).collect();
    rig.wire.clear();
    rig.run(seconds);
    for s in &rig.wire {
        for (goal, at) in s.positions.iter().zip(&at_start) {
            assert!((goal - at).abs() <= NOISE, "a motor at {at} counts was commanded to {goal}");
        }
    }
    let at_end: Vec<i32> = rig.measured().motors.iter().map(|m| m.position).collect();
    for (a, b) in at_start.iter().zip(&at_end) {
        assert!((a - b).abs() <= NOISE, "a motor moved from {a} to {b} counts");
    }
}

#[test]
fn a_stop_latches_an_e_stop_that_only_its_reset_clears_and_nothing_resumes() {
    let mut rig = Rig::armed();
    rig.bend(2);
    rig.run(0.2);
    let sent = rig.act(Action::Stop);
    assert_eq!(commands(&sent), [Command::QuickStop]);
    rig.run(0.5);
    assert!(rig.console.estop() && !rig.console.armed());
    let small = screen(&mut rig, 80, 24);
    assert!(small[0].starts_with("[! E-STOP]"), "{}", small[0]);
    // Latched: arming and jogging are refused, saying how to reset.
    assert!(commands(&rig.act(Action::Arm)).is_empty());
    assert!(last(&rig).contains("E-STOP is latched; reset it (shift-r)"), "{}", last(&rig));
    assert!(rig.act(Action::JogXPlus).is_empty());
    assert!(last(&rig).contains("refused: E-STOP latched"), "{}", last(&rig));
    // The pack is idle and stays so: a clear fault or anything else does not unlatch it.
    rig.act(Action::ClearFault);
    rig.run(0.1);
    assert!(rig.console.estop());
    // The reset clears the latch and nothing else: still disarmed, nothing moves.
    // The reset sends nothing but the reset of the pack's own latch.
    assert_eq!(
        rig.act(Action::ResetStop),
        vec![tendon::link::protocol::Message::command(tendon::link::protocol::Command::ResetStop, 0)]
    );
    assert!(!rig.console.estop() && !rig.console.armed());
    assert!(last(&rig).contains("E-STOP reset: the console stays disarmed"), "{}", last(&rig));
    assert!(screen(&mut rig, 80, 24)[0].starts_with("[- DISARMED]"));
    nothing_moves(&mut rig, 0.5);
    assert!(rig.wire.iter().all(|s| s.flags & MOTION_ENABLED == 0));
    // Armed again, it holds where the arm is: the old jog does not resume.
    rig.act(Action::Arm);
    rig.run(0.05);
    assert!(rig.console.armed());
    nothing_moves(&mut rig, 1.0);
}

#[test]
fn set_zero_asks_first_says_what_it_will_do_and_arming_after_it_moves_nothing() {
    let mut rig = Rig::armed();
    rig.bend(3);
    rig.run(2.0);
    rig.act(Action::Disarm);
    rig.run(0.3);
    rig.console.refresh_measured();
    let arm = rig.console.profile.arms[0].clone();
    let (measured, _) = rig.console.arms[0].measured.expect("measured");
    let before = tool_pose(&arm, &measured).translation.vector;
    // The first press sends nothing and asks, with the jump it will make.
    assert!(commands(&rig.act(Action::SetZero)).is_empty());
    let asked = last(&rig);
    assert!(asked.starts_with("set zero: every motor's present position becomes its zero"), "{asked}");
    assert!(asked.contains("press shift-z again within 3 s"), "{asked}");
    let jump: f64 = asked
        .split("left tip ")
        .nth(1)
        .and_then(|t| t.split(" mm").next())
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("no jump in {asked}"));
    line_with(&screen(&mut rig, 80, 24), "CONFIRM: press shift-z again (3 s) to set zero: every");
    // Another key lets the question go; so does waiting.
    rig.act(Action::SelectLeft);
    assert!(rig.console.confirm.is_none());
    assert!(commands(&rig.act(Action::SetZero)).is_empty());
    rig.run(CONFIRM_WITHIN + 0.1);
    assert!(commands(&rig.act(Action::SetZero)).is_empty(), "a second press too late asks again");
    // The second press in time does it, and the pack's answer is said.
    assert_eq!(commands(&rig.act(Action::SetZero)), [Command::SetZero]);
    rig.run(0.3);
    assert!(rig.console.log.iter().any(|(_, m)| m.starts_with("zero set")), "{:?}", rig.console.log);
    // What it said would happen happened: the measured tip is where the
    // straight arm's is, as far from the old one as it said.
    rig.console.refresh_measured();
    let (after, _) = rig.console.arms[0].measured.expect("measured");
    let tip = tool_pose(&arm, &after).translation.vector;
    let straight = tool_pose(&arm, &ArmShape::straight()).translation.vector;
    assert!((tip - straight).norm() < 0.05, "the zeroed arm reads straight: {tip:?}");
    assert!(((tip - before).norm() - jump).abs() < 0.1, "it said {jump} mm, it jumped {}", (tip - before).norm());
    // Arming now holds the motors where they are (their new zero).
    rig.act(Action::Arm);
    rig.run(0.05);
    assert!(rig.console.armed());
    nothing_moves(&mut rig, 1.0);
}

/// Issue 22, finding 11: a question whose time is up leaves the screen, and
/// the bottom line says what was not done; the next press asks again.
#[test]
fn an_expired_question_leaves_the_screen_and_says_it_was_not_done() {
    let mut rig = Rig::armed();
    assert!(rig.console.act(Action::Quit).is_empty());
    line_with(&screen(&mut rig, 80, 24), "CONFIRM: press q again (3 s) to quit");
    // Just inside the window it still stands, counting down.
    rig.run(CONFIRM_WITHIN - 0.6);
    line_with(&screen(&mut rig, 80, 24), "CONFIRM: press q again (1 s) to quit");
    rig.run(0.7);
    let shown = screen(&mut rig, 80, 24);
    assert!(!shown.iter().any(|l| l.contains("CONFIRM")), "the question stayed:\n{}", shown.join("\n"));
    let bottom = shown.iter().rev().take(3).rev().cloned().collect::<Vec<_>>().join(" ");
    assert!(bottom.contains("not done: q was not pressed again within 3 s: quit"), "{bottom}");
    assert!(rig.console.armed(), "nothing was done");
    // Pressed now, q asks again: it does not quit on a question that has gone.
    let effects = rig.console.act(Action::Quit);
    assert!(effects.is_empty(), "{effects:?}");
    line_with(&screen(&mut rig, 80, 24), "CONFIRM: press q again (3 s) to quit");
}

#[test]
fn quitting_while_armed_or_during_a_run_and_aborting_ask_for_a_second_press() {
    // Disarmed and idle: quit at once, having stopped the robot.
    let mut rig = Rig::new();
    rig.run(0.01);
    let effects = rig.console.act(Action::Quit);
    assert!(effects.iter().any(|e| matches!(e, Effect::Quit)));
    // Armed: the first q asks.
    let mut rig = Rig::armed();
    let effects = rig.console.act(Action::Quit);
    assert!(effects.is_empty(), "{effects:?}");
    assert!(last(&rig).starts_with("quit: the robot is quick-stopped and disarmed"), "{}", last(&rig));
    let effects = rig.console.act(Action::Quit);
    assert!(effects.iter().any(|e| matches!(e, Effect::Quit)));
    assert!(
        effects
            .iter()
            .any(|e| matches!(e, Effect::Send(Message::Command { code, .. }) if *code == Command::QuickStop as u8))
    );
    // A run: abort asks, says what cannot be undone, and a second press aborts.
    let mut rig = Rig::armed();
    rig.load_sequence(EXAMPLE, "sample-removal.toml");
    rig.act(Action::RunPause);
    rig.run(0.5);
    rig.act(Action::RunPause);
    rig.run(1.0);
    rig.act(Action::Abort);
    assert!(matches!(rig.console.sequence.as_ref().map(|r| &r.state), Some(RunState::Paused { .. })));
    assert!(last(&rig).contains("it cannot be resumed, only loaded again"), "{}", last(&rig));
    rig.act(Action::Abort);
    assert_eq!(rig.console.sequence.as_ref().map(|r| r.state.clone()), Some(RunState::Aborted));
}

#[test]
fn below_the_smallest_size_only_stop_and_quit_act() {
    let mut rig = Rig::new();
    rig.run(0.05);
    rig.console.resize(MIN_SIZE.0 - 1, MIN_SIZE.1);
    for action in [Action::Arm, Action::SetZero, Action::Home, Action::JogZMinus, Action::LoadPath, Action::Help] {
        assert!(rig.act(action).is_empty(), "{action:?} acted on a screen too small to show it");
        assert!(last(&rig).contains("terminal is too small"), "{}", last(&rig));
    }
    assert!(!rig.console.armed() && !rig.console.arming.is_arming() && rig.console.prompt.is_none());
    let tiny = screen(&mut rig, MIN_SIZE.0 - 1, MIN_SIZE.1);
    line_with(&tiny, "only stop (space) and quit (q) work");
    // Stop still stops.
    assert_eq!(commands(&rig.act(Action::Stop)), [Command::QuickStop]);
    // Big enough again, keys act again.
    rig.console.resize(80, 24);
    rig.act(Action::ResetStop);
    rig.act(Action::Arm);
    rig.run(0.05);
    assert!(rig.console.armed());
}

#[test]
fn the_help_screen_and_the_message_log_take_keys_for_themselves() {
    let mut rig = Rig::armed();
    rig.run(0.05);
    rig.act(Action::Help);
    // A jog behind the help would move an arm the operator cannot see.
    assert!(rig.act(Action::JogZMinus).is_empty());
    assert!(!rig.console.help && !rig.console.busy());
    assert!(last(&rig).contains("help closed; \"move the tool -z\" was not done"), "{}", last(&rig));
    // The log: the up and down keys scroll it, a jog key does not jog.
    let long = "the pack reports a fault: see the motor table; clear it (c) once the cause is gone, and this \
                sentence goes on well past the width of an 80-column terminal so that it must wrap to be read";
    rig.console.say(long);
    for i in 0..40 {
        rig.console.say(format!("message {i}"));
    }
    rig.act(Action::Messages);
    let shown = screen(&mut rig, 80, 24);
    line_with(&shown, "all messages (");
    line_with(&shown, "message 39");
    assert!(!shown.iter().any(|l| l.contains("past the width")), "the old message is scrolled off");
    for _ in 0..4 {
        rig.act(Action::JogZPlus);
    }
    assert!(!rig.console.busy(), "page-up scrolled and did not jog");
    let scrolled = screen(&mut rig, 80, 24).join("\n");
    // The whole long message, wrapped, nothing cut.
    for word in long.split(' ') {
        assert!(scrolled.contains(word), "{word:?} missing from\n{scrolled}");
    }
    rig.act(Action::SelectRight);
    assert!(last(&rig).contains("the message log is open"), "{}", last(&rig));
    assert_eq!(rig.console.selected, 0);
    rig.act(Action::Messages);
    assert!(rig.console.log_view.is_none());
}

#[test]
fn every_key_gets_an_answer_and_old_answers_age_visibly() {
    let mut rig = Rig::armed();
    rig.run(0.05);
    let quiet = [Action::Help, Action::Messages, Action::Quit, Action::LoadPath];
    for action in Action::ALL.into_iter().filter(|a| !quiet.contains(a)) {
        let said = rig.console.said;
        let effects = rig.console.act(action);
        rig.apply(effects);
        assert!(rig.console.said > said, "{action:?} got no answer");
        rig.run(0.3);
        // Keep the robot where it can take the next key.
        if rig.console.estop() {
            rig.act(Action::ResetStop);
        }
        if !rig.console.armed() {
            rig.act(Action::Arm);
            rig.run(0.05);
        }
        if rig.console.confirm.is_some() {
            rig.console.act(Action::StepSmaller);
        }
    }
    // An answer goes stale: after a while it is dimmed with its age.
    rig.act(Action::ToggleFrame);
    rig.run(6.0);
    let bottom = screen(&mut rig, 80, 24)[23].clone();
    assert!(bottom.contains("(6 s ago)"), "{bottom}");
}

#[test]
fn long_messages_wrap_on_the_bottom_line_at_80_columns() {
    let mut rig = Rig::new();
    rig.run(0.05);
    let path = "/home/operator/site-7/paths/cut-the-flange-of-pipe-12/typo_path.toml";
    rig.console.loaded(path.into(), Err("no such file or directory (os error 2); check the name".into()), Vec::new());
    let shown = screen(&mut rig, 80, 24);
    let bottom = shown[shown.len() - 3..].join(" ");
    assert!(bottom.contains(path), "{bottom}");
    assert!(bottom.contains("check the name"), "{bottom}");
}

#[test]
fn a_failed_preflight_shows_failed_with_its_reason_and_fix() {
    let mut rig = Rig::armed();
    let bad = EXAMPLE.replace("[-60.0, 20.0, 530.0]", "[-60.0, 20.0, 700.0]");
    rig.load_sequence(&bad, "bad.toml");
    assert_eq!(rig.console.sequence.as_ref().map(|r| r.state.clone()), Some(RunState::Failed));
    let shown = screen(&mut rig, 200, 60);
    line_with(&shown, "sequence FAILED");
    line_with(&shown, "change the file where it says, then load it again (p)");
    rig.act(Action::RunPause);
    assert!(last(&rig).contains("refused: the preflight failed (bad.toml:"), "{}", last(&rig));
    // A plan that fails from the arms' present shapes and passes from home
    // says to home them (found off the real-time path when a file loads).
    let sequence = tendon::path::Sequence::from_toml(&bad, "bad.toml").expect("reads");
    let plan = tendon::path::Planner::new(&rig.console.profile).plan_from(&sequence, &rig.console.start_shapes());
    rig.console.loaded_from("bad.toml".into(), Ok((sequence, plan)), rig.console.start_shapes(), true);
    assert!(last(&rig).contains("it passes from the arms' home shapes: home each arm (shift-g"), "{}", last(&rig));
}

#[test]
fn a_step_says_it_steps_and_a_late_answer_to_a_resent_arm_is_not_a_refusal() {
    let mut rig = Rig::armed();
    rig.load_sequence(EXAMPLE, "sample-removal.toml");
    rig.act(Action::StepForward);
    assert!(last(&rig).starts_with("stepping to the next waypoint"), "{}", last(&rig));
    // A copy of the enable sent again and answered after the first answer.
    let said = rig.console.log.len();
    // (Its frame's number: the enable's first copy was the rig's frame 2 or so;
    // any number the console's enable did not go out with is no answer to it.)
    rig.console.acknowledged(1, 0x01, Reply::NotInThisState);
    assert_eq!(rig.console.log.len(), said, "{:?}", rig.console.log.back());
    assert!(rig.console.armed());
}

#[test]
fn shipped_key_maps_agree_and_never_put_a_dangerous_action_on_a_lowercase_letter() {
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/keymaps");
    let maps: Vec<Keymap> =
        std::fs::read_dir(dir).expect("keymaps/").flatten().map(|e| Keymap::load(&e.path()).expect("loads")).collect();
    assert!(maps.len() >= 2);
    for map in &maps {
        assert!(map.warnings().is_empty(), "{}: {:?}", map.name, map.warnings());
        for action in Action::ALL {
            assert!(!map.keys_for(action).is_empty(), "{}: {} is unbound", map.name, action.name());
        }
    }
    // A key that arms, zeroes, homes or resets in one map does nothing else
    // in another; other keys that are not jogs mean the same everywhere.
    let jog = |a: Action| a.name().starts_with("jog_") || a.name().starts_with("rot_");
    for a in &maps {
        for b in &maps {
            for action in Action::ALL {
                for key in a.keys_for(action) {
                    let Some(other) = Action::ALL.into_iter().find(|&x| b.keys_for(x).contains(&key)) else { continue };
                    let fine = other == action || (!action.is_dangerous() && (jog(action) || jog(other)));
                    assert!(fine, "{key} is {} in {} and {} in {}", action.name(), a.name, other.name(), b.name);
                }
            }
        }
    }
    // `tendon check` warns about one that does, naming the line.
    let map = Keymap::from_toml("name = \"x\"\n[bindings]\n\"space\" = \"stop\"\n\"a\" = \"arm\"\n", "x.toml")
        .expect("loads");
    let warnings = map.warnings();
    assert_eq!(warnings.len(), 1);
    assert!(warnings[0].starts_with("x.toml:4:1: warning: `arm` is bound to \"a\""), "{}", warnings[0]);
    assert!(warnings[0].contains("bind it to a capital (\"shift-a\")"), "{}", warnings[0]);
}

#[test]
fn the_status_line_takes_a_second_row_rather_than_lose_its_end() {
    let mut rig = Rig::armed();
    rig.load_sequence(EXAMPLE, "sample-removal.toml");
    rig.act(Action::RunPause);
    rig.run(0.2);
    let shown = screen(&mut rig, 80, 24);
    let status = shown[..2].join(" ").split_whitespace().collect::<Vec<_>>().join(" ");
    assert!(status.starts_with("[* ARMED] left arm (grinder)"), "{status}");
    assert!(status.ends_with("| sequence RUNNING"), "{status}");
    // On a wide screen it is one row.
    let wide = screen(&mut rig, 200, 60);
    assert!(wide[0].trim_end().ends_with("| sequence RUNNING"), "{}", wide[0]);
}

#[test]
fn the_key_that_says_no_to_a_question_does_nothing_else() {
    let mut rig = Rig::armed();
    rig.run(0.05);
    let before = rig.console.arms[0].target.position;
    assert!(rig.console.act(Action::Quit).is_empty());
    // A jog key pressed to say no: no quit, and no jog.
    assert!(rig.act(Action::JogXMinus).is_empty());
    assert!(last(&rig).starts_with("cancelled, not done: quit"), "{}", last(&rig));
    assert_eq!(rig.console.arms[0].target.position, before);
    assert!(!rig.console.busy());
    // Stop is never a "no": it stops.
    rig.console.act(Action::Quit);
    assert_eq!(commands(&rig.act(Action::Stop)), [Command::QuickStop]);
    assert!(rig.console.estop() && rig.console.confirm.is_none());
}

#[test]
fn a_roll_left_free_in_axis_mode_is_no_hidden_goal_in_pose_mode() {
    let mut rig = Rig::armed();
    rig.act(Action::StepLarger);
    rig.act(Action::JogZMinus);
    rig.act(Action::JogXMinus);
    rig.run(2.0);
    // In axis mode (the grinder's), a turn about the robot's z changes the
    // tilted axis a little and the roll freely.
    rig.act(Action::RotZPlus);
    rig.run(1.0);
    // Pose mode starts from the pose the arm has, roll included.
    for _ in 0..3 {
        rig.act(Action::CycleMode);
    }
    assert_eq!(rig.console.arms[0].mode, tendon::ik::Mode::Pose);
    let arm = &rig.console.profile.arms[0];
    let at = tool_pose(arm, &rig.console.arms[0].shape);
    assert!(rig.console.arms[0].target.rotation.angle_to(&at.rotation) < 1e-9);
    rig.act(Action::StepSmaller);
    rig.act(Action::JogXPlus);
    assert!(!last(&rig).contains("refused"), "{}", last(&rig));
}

#[test]
fn clear_fault_without_a_fault_and_steps_past_the_ends_say_so() {
    let mut rig = Rig::armed();
    assert!(commands(&rig.act(Action::ClearFault)).is_empty());
    assert!(last(&rig).starts_with("no fault to clear: the pack reports ARMED"), "{}", last(&rig));
    rig.load_sequence(EXAMPLE, "sample-removal.toml");
    rig.act(Action::StepBack);
    assert!(last(&rig).starts_with("already at the start of the sequence"), "{}", last(&rig));
    // A step goes to the file's next waypoint, not to a point the planner added.
    rig.act(Action::StepForward);
    for _ in 0..400 {
        rig.run(0.05);
        if matches!(rig.console.sequence.as_ref().map(|r| &r.state), Some(RunState::Paused { .. })) {
            break;
        }
    }
    let run = rig.console.sequence.as_ref().expect("loaded");
    assert!(matches!(run.state, RunState::Paused { halted: None }), "{:?}", run.state);
    let at = run.plan.points.iter().find(|p| (p.time - run.clock).abs() < 1e-9).expect("on a point");
    assert_eq!(at.waypoint, Some(1), "paused at {} s", run.clock);
}

#[test]
fn at_80x24_the_motor_panel_keeps_the_gripper_the_spindle_and_any_motor_in_warning() {
    let mut rig = Rig::armed();
    rig.run(0.1);
    rig.pack.bus.axes[16].heat_to(72.0);
    rig.run(0.1);
    rig.console.panel = tendon::console::state::Panel::Motors;
    // A two-row answer at the bottom leaves the panel fewer rows.
    rig.console.say("a message long enough to wrap onto a second row of the bottom line at eighty columns, as many do");
    let shown = screen(&mut rig, 80, 24);
    let row =
        |id: &str| shown.iter().any(|l| l.split_whitespace().nth(if l.starts_with(' ') { 0 } else { 1 }) == Some(id));
    assert!(row("17"), "the warm motor is shown:\n{}", shown.join("\n"));
    assert!(line_with(&shown, "gripper").contains("19"));
    line_with(&shown, "spindle");
    line_with(&shown, "normal cable motors not shown here");
    // On a big terminal every motor shows, and no such line.
    let big = screen(&mut rig, 200, 60);
    assert!(!big.iter().any(|l| l.contains("not shown here")));
}

#[test]
fn phi_reads_within_a_turn_and_not_at_all_for_a_straight_section() {
    let mut rig = Rig::new();
    rig.run(0.05);
    let rad = |d: f64| d.to_radians();
    let state = &mut rig.console.arms[0];
    state.shape = ArmShape::from_theta_phi([(rad(10.0), rad(80.0)), (rad(10.0), rad(96.8)), (0.0, 0.0)]);
    // Unwrapped along a long motion, phi may have gone round: -280 is 80, 456.8 is 96.8.
    state.phi = [rad(-280.0), rad(456.8), rad(-337.7)];
    let keymap = Keymap::builtin().expect("valid");
    let shown = common::screen::lines(&common::screen::drawn(&rig, &keymap, 80, 24, common::screen::COLOR));
    assert!(line_with(&shown, "base ").trim_end().ends_with("80.0 deg"), "{}", line_with(&shown, "base "));
    assert!(line_with(&shown, "middle ").trim_end().ends_with("96.8 deg"), "{}", line_with(&shown, "middle "));
    assert!(line_with(&shown, "tip  ").trim_end().ends_with('-'), "{}", line_with(&shown, "tip  "));
}

#[test]
fn the_prompt_opens_with_the_last_path_typed_to_be_corrected() {
    use tendon::console::state::PromptKey;
    let mut rig = Rig::new();
    rig.run(0.05);
    rig.act(Action::LoadPath);
    for c in "profiles/paths/sample-remova.toml".chars() {
        rig.console.prompt_key(PromptKey::Char(c));
    }
    let effects = rig.console.prompt_key(PromptKey::Enter);
    assert!(matches!(&effects[..], [Effect::Load(p)] if p.ends_with("sample-remova.toml")));
    // The load fails (as the file is not there); the next p offers the typed path.
    let why = tendon::console::run::load(
        std::path::Path::new("profiles/paths/sample-remova.toml"),
        &rig.console.profile,
        &rig.console.start_shapes(),
    )
    .expect_err("no such file");
    assert!(why.contains("(a relative path starts in /"), "{why}");
    rig.act(Action::LoadPath);
    assert_eq!(rig.console.prompt.as_deref(), Some("profiles/paths/sample-remova.toml"));
}

proptest::proptest! {
    #![proptest_config(proptest::prelude::ProptestConfig::with_cases(24))]

    /// Any keys, with the terminal shrinking and growing among them (quit
    /// aside): while the E-STOP is latched nothing is enabled on the wire, a
    /// key on a screen too small never arms, and the questions, the help and
    /// the log never leave the console in a state that panics.
    #[test]
    fn no_key_sequence_moves_the_robot_through_a_latched_stop_or_a_hidden_screen(
        keys in proptest::collection::vec((0..Action::ALL.len() + 2, 1usize..40), 1..60)
    ) {
        let mut rig = Rig::armed();
        for (index, pause_ms) in keys {
            match Action::ALL.get(index) {
                Some(Action::Quit) => continue,
                Some(&action) => {
                    let (small, armed) = (rig.console.too_small, rig.console.armed() || rig.console.arming.is_arming());
                    rig.act(action);
                    if small && !armed {
                        proptest::prop_assert!(!rig.console.arming.is_arming() && !rig.console.armed());
                    }
                }
                None if index == Action::ALL.len() => rig.console.resize(MIN_SIZE.0 - 10, MIN_SIZE.1),
                None => rig.console.resize(80, 24),
            }
            let latched = rig.console.estop();
            rig.wire.clear();
            rig.run(pause_ms as f64 * 0.001);
            if latched {
                proptest::prop_assert!(
                    rig.wire.iter().all(|s| s.flags & MOTION_ENABLED == 0),
                    "motion enabled while the E-STOP was latched"
                );
            }
            let _ = screen(&mut rig, 80, 24);
        }
    }
}
