//! The mock pack as a pack must behave (docs/protocol.md): it follows setpoints
//! like a closed-loop axis, obeys its state machine, stops on its watchdog, and
//! shows injected faults until they are gone and cleared.

use tendon::link::auth::Signer;
use tendon::link::framing::{SerialDecoder, encode_serial};
use tendon::link::limits::Limits;
use tendon::link::protocol::{
    Command, Frame, MOTION_ENABLED, MOTORS, Message, MotorState, PackState, Reply, Setpoint, Telemetry, encode, errors,
};
use tendon::link::session::ConsoleSession;
use tendon::mock::{Pack, PackConfig};
use tendon::profile::{BUILTIN_TEXT, Profile};

/// A console without a wire: its session with the pack starts (hello,
/// welcome) at its first frame.
#[derive(Default)]
struct Console {
    session: ConsoleSession,
}

impl Console {
    fn open(&mut self, pack: &mut Pack, now: f64) {
        if self.session.id().is_none() {
            assert!(pack.welcome(&mut self.session, None, now), "the pack welcomes the console");
        }
    }

    /// The next frame of the session (open it first).
    fn frame(&mut self, message: Message) -> Frame {
        self.session.frame(message).expect("a session")
    }

    fn command(&mut self, pack: &mut Pack, command: Command, argument: u16, now: f64) -> Reply {
        self.open(pack, now);
        let frame = self.frame(Message::command(command, argument));
        match pack.handle(frame, None, now).map(|f| f.message) {
            Some(Message::Ack { reply, .. }) => reply,
            other => panic!("no acknowledgement: {other:?}"),
        }
    }

    fn setpoint(&mut self, pack: &mut Pack, positions: [i32; MOTORS], rpm: u16, now: f64) {
        let s = Setpoint { time_us: (now * 1e6) as u64, positions, spindle_rpm: rpm, flags: MOTION_ENABLED };
        self.open(pack, now);
        let frame = self.frame(Message::Setpoint(s));
        assert!(pack.handle(frame, None, now).is_none());
    }
}

fn pack() -> Pack {
    let profile = Profile::builtin().expect("valid");
    Pack::new(PackConfig::from_profile(&profile))
}

fn telemetry(pack: &mut Pack) -> Telemetry {
    match pack.telemetry().message {
        Message::Telemetry(t) => *t,
        other => panic!("{other:?}"),
    }
}

/// Run the pack for `seconds` at 1 kHz, sending `positions` every millisecond.
fn drive(pack: &mut Pack, console: &mut Console, positions: [i32; MOTORS], from: f64, seconds: f64) -> f64 {
    let mut t = from;
    while t < from + seconds {
        t += 0.001;
        console.setpoint(pack, positions, 0, t);
        pack.step(t);
    }
    t
}

#[test]
fn an_enabled_axis_follows_its_setpoint_within_its_limits() {
    let mut pack = pack();
    let mut console = Console::default();
    assert_eq!(console.command(&mut pack, Command::Enable, 0, 0.0), Reply::Accepted);
    assert_eq!(pack.state, PackState::Armed);
    let max_speed = pack.axes[0].model.max_speed;
    let mut goal = [0; MOTORS];
    let far = pack.axes[0].model.travel[1] / 2;
    goal[0] = far;
    // The speed never exceeds the limit on the way.
    let mut t = 0.0;
    let mut last = 0;
    let mut fastest = 0.0f64;
    while t < 2.0 {
        t = drive(&mut pack, &mut console, goal, t, 0.01);
        let p = telemetry(&mut pack).motors[0].position;
        fastest = fastest.max(f64::from(p - last).abs() / 0.01);
        last = p;
    }
    assert!(fastest <= max_speed * 1.05 + 200.0, "{fastest} counts/s against a limit of {max_speed}");
    let m = telemetry(&mut pack).motors[0];
    assert!((m.position - far).abs() <= 2, "settled at {} for {far}", m.position);
    assert_eq!(m.state, MotorState::Enabled);
    assert_eq!(m.errors, 0);
    // The others held still.
    assert!(telemetry(&mut pack).motors[1].position.abs() <= 1);
}

#[test]
fn a_setpoint_outside_travel_is_not_applied_and_is_flagged() {
    let mut pack = pack();
    let mut console = Console::default();
    console.command(&mut pack, Command::Enable, 0, 0.0);
    let beyond = pack.axes[3].model.travel[1] + 1;
    let mut goal = [0; MOTORS];
    goal[3] = beyond;
    drive(&mut pack, &mut console, goal, 0.0, 0.2);
    let m = telemetry(&mut pack).motors[3];
    assert!(m.position.abs() <= 1, "moved to {}", m.position);
    assert_eq!(m.errors, errors::SETPOINT_OUT_OF_RANGE);
    assert_eq!(pack.state, PackState::Armed);
}

#[test]
fn the_watchdog_stops_the_pack_100_ms_after_the_last_setpoint() {
    let mut pack = pack();
    let mut console = Console::default();
    console.command(&mut pack, Command::Enable, 0, 0.0);
    let mut goal = [0; MOTORS];
    goal[0] = pack.axes[0].model.travel[1];
    let silent_from = drive(&mut pack, &mut console, goal, 0.0, 0.3);
    // The console goes silent while motor 1 is moving.
    let mut t = silent_from;
    while pack.state == PackState::Armed && t < silent_from + 1.0 {
        t += 0.001;
        pack.step(t);
    }
    let after = t - silent_from;
    assert!((0.08..=0.12).contains(&after), "stopped {after} s after the last setpoint");
    // It quick-stops: brakes to rest at its acceleration limit, which from
    // speed v takes v / a, and ends in fault with the watchdog bit on every motor.
    let braking = telemetry(&mut pack);
    assert_eq!((braking.state, braking.motors[0].state), (PackState::Stopping, MotorState::QuickStop));
    let (v, a) = (f64::from(braking.motors[0].velocity.abs()), pack.axes[0].model.max_accel);
    assert!(v > 0.5 * pack.axes[0].model.max_speed, "motor 1 at {v} counts/s when the watchdog fired");
    let braking_from = t;
    while pack.state == PackState::Stopping && t < silent_from + 2.0 {
        t += 0.001;
        pack.step(t);
    }
    let braked = t - braking_from;
    assert!(braked >= 0.9 * v / a, "at rest {braked} s after braking from {v} counts/s at {a} counts/s^2");
    let stopped = telemetry(&mut pack);
    assert_eq!(stopped.state, PackState::Fault);
    assert!(stopped.motors.iter().all(|m| m.errors & errors::WATCHDOG != 0));
    // Setpoints now move nothing.
    let held = stopped.motors[0].position;
    let t = drive(&mut pack, &mut console, goal, t, 0.2);
    assert!((telemetry(&mut pack).motors[0].position - held).abs() <= 1);
    // Until the fault is cleared and the pack enabled again.
    assert_eq!(console.command(&mut pack, Command::Enable, 0, t), Reply::NotInThisState);
    assert_eq!(console.command(&mut pack, Command::ClearFault, 0, t), Reply::Accepted);
    assert_eq!(console.command(&mut pack, Command::Enable, 0, t), Reply::Accepted);
    drive(&mut pack, &mut console, goal, t, 0.2);
    assert!(telemetry(&mut pack).motors[0].position > held + 100);
}

#[test]
fn an_injected_fault_shows_and_clears_only_when_its_cause_is_gone() {
    let mut pack = pack();
    let mut console = Console::default();
    console.command(&mut pack, Command::Enable, 0, 0.0);
    let mut t = drive(&mut pack, &mut console, [0; MOTORS], 0.0, 0.05);
    pack.inject(4, errors::OVER_TEMPERATURE);
    t = drive(&mut pack, &mut console, [0; MOTORS], t, 0.2);
    let report = telemetry(&mut pack);
    assert_eq!(report.state, PackState::Fault);
    assert_eq!(report.motors[4].state, MotorState::Fault);
    assert_ne!(report.motors[4].errors & errors::OVER_TEMPERATURE, 0);
    assert_eq!(report.motors[0].errors, 0);
    assert_eq!(console.command(&mut pack, Command::ClearFault, 0, t), Reply::FaultCausePresent);
    pack.remove_cause(4);
    assert_eq!(console.command(&mut pack, Command::ClearFault, 0, t), Reply::Accepted);
    let report = telemetry(&mut pack);
    assert_eq!(report.state, PackState::Idle);
    assert!(report.motors.iter().all(|m| m.errors == 0 && m.state == MotorState::Disabled));
}

#[test]
fn a_stuck_encoder_is_an_encoder_fault() {
    let mut pack = pack();
    let mut console = Console::default();
    console.command(&mut pack, Command::Enable, 0, 0.0);
    pack.stick_encoder(7);
    drive(&mut pack, &mut console, [0; MOTORS], 0.0, 0.1);
    let report = telemetry(&mut pack);
    assert_ne!(report.motors[7].errors & errors::ENCODER, 0);
    assert_eq!(report.state, PackState::Fault);
}

#[test]
fn commands_follow_the_state_machine() {
    let mut pack = pack();
    let mut c = Console::default();
    assert_eq!(c.command(&mut pack, Command::SetWatchdog, 5, 0.0), Reply::ArgumentOutOfRange);
    assert_eq!(c.command(&mut pack, Command::SetWatchdog, 250, 0.0), Reply::Accepted);
    assert_eq!(pack.watchdog(), 0.25);
    assert_eq!(c.command(&mut pack, Command::SetZero, 0, 0.0), Reply::Accepted);
    assert_eq!(c.command(&mut pack, Command::Enable, 0, 0.0), Reply::Accepted);
    assert_eq!(c.command(&mut pack, Command::SetZero, 0, 0.0), Reply::NotInThisState);
    assert_eq!(c.command(&mut pack, Command::QuickStop, 0, 0.0), Reply::Accepted);
    pack.step(0.5);
    assert_eq!(pack.state, PackState::Idle);
    assert!(pack.axes.iter().all(|a| a.state == MotorState::Disabled));
}

#[test]
fn the_spindle_ramps_and_the_gripper_stops_at_its_object() {
    let mut pack = pack();
    let mut c = Console::default();
    c.command(&mut pack, Command::Enable, 0, 0.0);
    let gripper = pack.axes[18].model;
    let contact = gripper.contact.expect("motor 19 is the gripper");
    let mut goal = [0; MOTORS];
    goal[18] = gripper.travel[1];
    let mut t = 0.0;
    for _ in 0..3000 {
        t += 0.001;
        c.setpoint(&mut pack, goal, 6000, t);
        pack.step(t);
    }
    let report = telemetry(&mut pack);
    assert!((report.motors[18].position - contact).abs() <= 2, "{} vs contact {contact}", report.motors[18].position);
    assert!(report.motors[18].current_ma > 1000, "not pushing: {} mA", report.motors[18].current_ma);
    assert_eq!(report.motors[18].errors, 0);
    assert_eq!(report.state, PackState::Armed);
    assert!((f64::from(report.spindle_rpm) - 6000.0).abs() < 1.0, "{}", report.spindle_rpm);
}

#[test]
fn stale_and_broken_frames_are_counted_and_ignored() {
    let mut pack = pack();
    let mut c = Console::default();
    c.command(&mut pack, Command::Enable, 0, 0.0);
    let mut goal = [0; MOTORS];
    goal[0] = 500;
    // A replayed old frame is refused.
    let setpoint = Setpoint { time_us: 0, positions: goal, spindle_rpm: 0, flags: MOTION_ENABLED };
    let old = c.frame(Message::Setpoint(setpoint));
    assert!(pack.handle(c.frame(Message::Heartbeat { time_us: 0 }), None, 0.001).is_none());
    assert!(pack.handle(old, None, 0.001).is_none());
    assert_eq!(pack.stats.stale, 1);
    // Broken bytes are counted by kind.
    let signer = Signer::unauthenticated();
    let mut bytes = Vec::new();
    encode(&c.frame(Message::Heartbeat { time_us: 0 }), &signer, &mut bytes);
    bytes[22] ^= 1;
    assert!(pack.receive(&bytes, None, 0.002).is_none());
    assert!(pack.receive(&[1, 2, 3], None, 0.002).is_none());
    assert_eq!(pack.stats.errors.get("BadCrc"), Some(&1));
    assert_eq!(pack.stats.errors.get("Truncated"), Some(&1));
    // Over serial the same frames arrive through the same codec.
    let mut stream = Vec::new();
    encode_serial(&c.frame(Message::Heartbeat { time_us: 1 }), &signer, &mut stream);
    let mut decoded = Vec::new();
    SerialDecoder::new().push(&stream, &signer, |f| decoded.push(f));
    let frame = decoded.pop().expect("one frame").expect("valid");
    assert!(pack.handle(frame, None, 0.003).is_none());
    assert_eq!(pack.state, PackState::Armed);
}

#[test]
fn an_unknown_command_is_refused_with_an_acknowledgement() {
    let mut pack = pack();
    let mut c = Console::default();
    c.open(&mut pack, 0.0);
    let frame = c.frame(Message::Command { code: 99, argument: 0 });
    let reply = pack.handle(frame, None, 0.0).map(|f| f.message);
    assert_eq!(reply, Some(Message::Ack { sequence: 1, command: 99, reply: Reply::UnknownCommand }));
    // The undefined code was taken: its sequence is used up.
    let replayed =
        Frame { session: c.session.id().unwrap_or(0), sequence: 1, message: Message::Heartbeat { time_us: 0 } };
    assert!(pack.handle(replayed, None, 0.001).is_none());
    assert_eq!(pack.stats.stale, 1);
}

#[test]
fn only_setpoints_and_heartbeats_feed_the_watchdog() {
    let mut pack = pack();
    let mut c = Console::default();
    c.command(&mut pack, Command::Enable, 0, 0.0);
    let mut t = 0.0;
    // Commands alone, every 20 ms, do not keep the pack armed.
    while t < 0.3 {
        t += 0.02;
        c.command(&mut pack, Command::SetWatchdog, 100, t);
        pack.step(t);
    }
    assert_ne!(pack.state, PackState::Armed);
    assert!(pack.axes.iter().all(|a| a.errors & errors::WATCHDOG != 0));
}

#[test]
fn a_setpoint_without_the_motion_bit_brakes_to_a_hold() {
    let mut pack = pack();
    let mut c = Console::default();
    c.command(&mut pack, Command::Enable, 0, 0.0);
    let mut goal = [0; MOTORS];
    goal[0] = pack.axes[0].model.travel[1];
    let t = drive(&mut pack, &mut c, goal, 0.0, 0.3);
    let moving = telemetry(&mut pack).motors[0];
    assert!(moving.velocity > 1000, "not moving: {}", moving.velocity);
    // "Hold where you are": brake at the acceleration limit and stay.
    let hold = Setpoint { time_us: 0, positions: goal, spindle_rpm: 0, flags: 0 };
    let mut t = t;
    for _ in 0..500 {
        t += 0.001;
        let frame = c.frame(Message::Setpoint(hold));
        pack.handle(frame, None, t);
        pack.step(t);
    }
    let held = telemetry(&mut pack).motors[0];
    let v = f64::from(moving.velocity);
    let braking = v * v / (2.0 * pack.axes[0].model.max_accel);
    assert!(
        f64::from(held.position - moving.position) <= braking + 50.0,
        "ran on from {} at {} to {} (braking {braking})",
        moving.position,
        moving.velocity,
        held.position
    );
    assert!(held.position < goal[0] - 1000);
    assert!(held.velocity.abs() <= 2);
    assert_eq!(pack.state, PackState::Armed);
}

#[test]
fn the_packs_own_messages_sent_back_do_not_move_its_sequence() {
    let mut pack = pack();
    let mut c = Console::default();
    c.open(&mut pack, 0.0);
    let session = c.session.id().unwrap_or(0);
    let fake = Frame {
        session,
        sequence: 1_000_000,
        message: Message::Ack { sequence: 0, command: 1, reply: Reply::Accepted },
    };
    assert!(pack.handle(fake, None, 0.0).is_none());
    assert_eq!(c.command(&mut pack, Command::Enable, 0, 0.001), Reply::Accepted);
    assert_eq!(pack.stats.errors.get("WrongDirection"), Some(&1));
}

/// The welcome names the digest of the limits of the profile the pack was
/// given, so that a console with another profile can tell (docs/protocol.md,
/// "Limits digest"); the mock's drives' own headroom is no part of it.
#[test]
fn the_welcome_names_the_limits_of_the_packs_profile() {
    let profile = Profile::builtin().expect("valid");
    let welcomed = |profile: &Profile| {
        let mut pack = Pack::new(PackConfig::from_profile(profile));
        let mut console = ConsoleSession::default();
        assert!(pack.welcome(&mut console, None, 0.0), "welcomed");
        console.limits.expect("a digest")
    };
    assert_eq!(welcomed(&profile), Limits::from_profile(&profile).digest());
    let line = "{ id = 4, drum_radius_mm = 10.0, counts_per_rev = 16384, direction = 1, travel_mm = [-65.0, 65.0], speed_mm_s = 25.0,";
    assert!(BUILTIN_TEXT.contains(line));
    let slower = BUILTIN_TEXT.replace(line, &line.replace("speed_mm_s = 25.0", "speed_mm_s = 24.0"));
    let other = Profile::from_toml(&slower, "slower.toml").expect("valid");
    assert_ne!(welcomed(&other), welcomed(&profile));
}
