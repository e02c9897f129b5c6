//! Issue 22's findings on arming and commands, each as it was seen: a stop that
//! did not cancel a pending enable, and answers matched by command code.
//! The console is wired to the mock pack through a link this file controls
//! frame by frame, so that a frame can be lost or held back.

use std::collections::VecDeque;
use tendon::console::action::Action;
use tendon::console::state::{COMMAND_TIMEOUT, Console, Effect, RESEND};
use tendon::link::protocol::{Frame, Message, PackState, Reply};
use tendon::link::session::ConsoleSession;
use tendon::pack::{Pack, PackConfig};
use tendon::profile::Profile;

/// A console and a mock pack at 1 kHz, with a link whose commands to the pack
/// can be lost and whose answers back can be held.
struct Bench {
    console: Console,
    pack: Pack,
    session: ConsoleSession,
    t: f64,
    /// Command frames to the pack are lost while set.
    lose_commands: bool,
    /// Answers from the pack are held here while set, in order.
    hold_answers: bool,
    held: VecDeque<Frame>,
    /// The pack's state at every millisecond.
    states: Vec<PackState>,
}

impl Bench {
    fn new() -> Bench {
        let profile = Profile::builtin().expect("the built-in profile is valid");
        let mut pack = Pack::new(PackConfig::from_profile(&profile));
        let mut session = ConsoleSession::default();
        assert!(pack.welcome(&mut session, None, 0.0));
        let mut bench = Bench {
            console: Console::new(profile),
            pack,
            session,
            t: 0.0,
            lose_commands: false,
            hold_answers: false,
            held: VecDeque::new(),
            states: Vec::new(),
        };
        bench.run(0.01);
        bench
    }

    fn send(&mut self, message: Message) {
        let Some(frame) = self.session.frame(message) else { return };
        self.console.sent(&frame.message, frame.sequence);
        if self.lose_commands && matches!(frame.message, Message::Command { .. }) {
            return;
        }
        if let Some(answer) = self.pack.handle(frame, None, self.t) {
            if self.hold_answers {
                self.held.push_back(answer);
            } else {
                self.deliver(answer);
            }
        }
    }

    fn deliver(&mut self, frame: Frame) {
        if let Message::Ack { sequence, command, reply } = frame.message {
            self.console.acknowledged(sequence, command, reply);
        }
    }

    /// An operator action; its jobs are worked out at once.
    fn act(&mut self, action: Action) {
        let mut effects: VecDeque<Effect> = self.console.act(action).into();
        while let Some(e) = effects.pop_front() {
            match e {
                Effect::Send(m) => self.send(m),
                Effect::Solve(job) => effects.extend(self.console.solved(job.run())),
                Effect::Load(_) | Effect::Quit => {}
            }
        }
    }

    fn run(&mut self, seconds: f64) {
        let end = self.t + seconds;
        while self.t < end - 1e-9 {
            self.t += 0.001;
            let s = self.console.setpoint(0.001);
            self.send(Message::Setpoint(s));
            for m in self.console.take_outgoing() {
                self.send(m);
            }
            self.pack.step(self.t);
            if let Message::Telemetry(t) = self.pack.telemetry().message {
                self.console.telemetry(*t);
            }
            self.states.push(self.pack.state);
        }
    }

    fn said(&self) -> Vec<String> {
        self.console.log.iter().map(|(_, m)| m.text.clone()).collect()
    }
}

/// Finding 1: shift-a, then the stop before the enable is answered (its
/// frame lost): the console went on sending the enable every 50 ms for 0.5 s,
/// each copy arriving after the quick-stop, and the pack armed while the
/// screen said E-STOP.
#[test]
fn a_stop_cancels_an_enable_not_yet_answered() {
    let mut b = Bench::new();
    b.lose_commands = true;
    b.act(Action::Arm);
    b.run(RESEND * 0.5);
    assert!(b.console.arming.is_arming(), "the enable is out, unanswered");
    // The link comes back, and the operator stops.
    b.lose_commands = false;
    b.act(Action::Stop);
    b.states.clear();
    b.run(2.0 * COMMAND_TIMEOUT);
    let armed = b.states.iter().filter(|&&s| s == PackState::Armed).count();
    assert_eq!(armed, 0, "the pack was ARMED for {armed} ms after the stop; said: {:?}", b.said());
    assert!(b.console.estop() && !b.console.armed());
}

/// Finding 2: an answer to an old enable completed a new one, and the new
/// one's refusal was dropped as "a copy".
#[test]
fn an_answer_completes_only_its_own_command() {
    let mut b = Bench::new();
    // The first enable's answer is held back on the link ...
    b.hold_answers = true;
    b.act(Action::Arm);
    let old = b.held.pop_front().expect("the pack answered the enable");
    assert!(matches!(old.message, Message::Ack { reply: Reply::Accepted, .. }));
    // ... while the operator disarms (the pack goes idle) and a motor faults.
    b.held.clear();
    b.hold_answers = false;
    b.act(Action::Disarm);
    b.run(0.01);
    b.pack.inject(0, tendon::link::protocol::errors::ENCODER);
    b.run(0.2);
    assert_eq!(b.pack.state, PackState::Fault);
    // Arm again: the pack refuses (it is in fault) ...
    b.hold_answers = true;
    let said = b.console.log.len();
    // (the console refuses to arm a faulted pack itself; the pack's own
    // refusal is what is tested, so the console is told it is idle)
    let mut idle = b.pack.telemetry();
    if let Message::Telemetry(t) = &mut idle.message {
        t.state = PackState::Idle;
        b.console.telemetry(**t);
    }
    b.act(Action::Arm);
    let refusal = b.held.pop_front().expect("the pack answered the second enable");
    assert!(matches!(refusal.message, Message::Ack { reply: Reply::NotInThisState, .. }), "{refusal:?}");
    // ... and the old enable's late acceptance arrives first.
    b.deliver(old);
    assert!(b.console.arming.is_arming(), "the old answer is no answer to the new enable");
    b.deliver(refusal);
    let new: Vec<String> = b.said().into_iter().skip(said).collect();
    assert!(
        new.iter().any(|m| m.starts_with("the pack refused arm")),
        "the refusal of the new enable was dropped; said: {new:?}"
    );
    assert!(!b.console.arming.is_arming() && !b.console.armed());
}

/// Finding 1, the second half: the E-STOP latched in the console is known to
/// the pack, so an enable that reaches the pack after the stop (from this
/// console or another) is refused, and a console that restarts inherits it.
#[test]
fn the_pack_keeps_the_consoles_latch_and_a_restarted_console_inherits_it() {
    let mut b = Bench::new();
    b.act(Action::Stop);
    b.run(0.01);
    assert!(b.pack.estop, "the pack latched its E-STOP from the console's setpoints");
    // An enable that reaches the pack after the stop: refused, result 6 (docs/protocol.md, E-STOP).
    let frame = b.session.frame(Message::command(tendon::link::protocol::Command::Enable, 0)).expect("a session");
    let answer = b.pack.handle(frame, None, b.t).expect("an answer");
    assert!(matches!(answer.message, Message::Ack { reply: Reply::StopLatched, .. }), "{answer:?}");
    b.run(0.05);
    assert!(b.states.iter().all(|&s| s != PackState::Armed));
    // The console restarts: a new console, the same pack, a new session.
    let profile = (*b.console.profile).clone();
    b.console = Console::new(profile);
    b.session = ConsoleSession::default();
    assert!(b.pack.welcome(&mut b.session, None, b.t));
    b.run(0.01);
    assert!(b.console.estop(), "the new console shows the pack's latch; said: {:?}", b.said());
    assert!(b.said().iter().any(|m| m.starts_with("the pack's E-STOP is latched")), "{:?}", b.said());
    b.act(Action::Arm);
    b.run(0.05);
    assert!(!b.console.armed() && b.states.iter().all(|&s| s != PackState::Armed), "armed while latched");
    // Reset, then arm: the pack's latch goes with the console's.
    b.act(Action::ResetStop);
    b.run(0.3);
    assert!(!b.pack.estop && !b.console.estop(), "said: {:?}", b.said());
    b.act(Action::Arm);
    b.run(0.05);
    assert!(b.console.armed(), "said: {:?}", b.said());
}

/// Finding 10: a pack killed mid-jog and restarted reported straight arms,
/// the measured tip jumped on screen, and arming took it back with no word.
#[test]
fn a_restarted_pack_is_said_and_arming_waits_for_a_set_zero() {
    let mut b = Bench::new();
    b.act(Action::Arm);
    b.run(0.02);
    assert!(b.console.armed());
    b.act(Action::StepLarger);
    b.act(Action::JogZMinus);
    b.run(1.5);
    let bent = b.pack.telemetry();
    // The pack is killed and started again: its motors count from zero, idle;
    // the console finds it in a new session.
    let profile = (*b.console.profile).clone();
    b.pack = Pack::new(PackConfig::from_profile(&profile));
    b.session = ConsoleSession::default();
    assert!(b.pack.welcome(&mut b.session, None, 0.0));
    b.t = 0.0;
    b.run(0.02);
    // How far the cables' readings moved, from the two frames' counts and the profile's drums.
    let Message::Telemetry(bent) = bent.message else { panic!("telemetry") };
    let jump = profile
        .motors
        .iter()
        .map(|m| {
            let counts = f64::from(bent.motors[usize::from(m.id) - 1].position).abs();
            counts / f64::from(m.counts_per_rev) * std::f64::consts::TAU * m.drum_radius
        })
        .fold(0.0, f64::max);
    assert!(jump > 1.0, "the jog moved a cable {jump:.2} mm");
    let said = b.said();
    let restart = said.iter().find(|m| m.starts_with("the pack restarted")).unwrap_or_else(|| panic!("{said:?}"));
    assert!(restart.contains(&format!("up to {jump:.1} mm")), "{restart}");
    assert!(!b.console.armed());
    b.states.clear();
    b.act(Action::Arm);
    b.run(0.05);
    assert!(!b.console.armed() && b.states.iter().all(|&s| s != PackState::Armed), "armed after a restart");
    assert!(b.said().last().is_some_and(|m| m.starts_with("cannot arm: the pack restarted")), "{:?}", b.said());
    // Set zero (asked twice), then arm.
    b.act(Action::SetZero);
    b.act(Action::SetZero);
    b.run(0.02);
    b.act(Action::Arm);
    b.run(0.05);
    assert!(b.console.armed(), "{:?}", b.said());
}

/// Finding 12: severity was guessed from the words in three places ("fault
/// cleared" drawn red and listed as a fault, "E-STOP reset" a fault, the
/// E-STOP itself plain). It is given where the words are made.
#[test]
fn every_message_carries_the_severity_it_was_said_with() {
    use tendon::console::said::Severity;
    let mut b = Bench::new();
    let last = |b: &Bench| b.console.log.back().map(|(_, m)| (m.severity, m.text.clone())).expect("a message");
    b.act(Action::Stop);
    assert_eq!(last(&b).0, Severity::Fault, "{:?}", last(&b));
    b.act(Action::Arm);
    assert_eq!(last(&b).0, Severity::Warning, "{:?}", last(&b));
    b.act(Action::ResetStop);
    assert_eq!(last(&b).0, Severity::Info, "{:?}", last(&b));
    b.run(0.3);
    b.pack.inject(0, tendon::link::protocol::errors::FOLLOWING);
    b.run(0.2);
    assert!(
        b.console.log.iter().any(|(_, m)| m.starts_with("the pack reports a fault") && m.severity == Severity::Fault)
    );
    b.pack.remove_cause(0);
    b.run(0.05);
    b.act(Action::ClearFault);
    b.run(0.05);
    let (severity, text) = last(&b);
    assert!(text.starts_with("fault cleared") && severity == Severity::Info, "{text} ({severity:?})");
}
