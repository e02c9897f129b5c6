//! The mock pack as a pack must behave (docs/protocol.md): it follows setpoints
//! like a closed-loop axis, obeys its state machine, stops on its watchdog, and
//! shows injected faults until they are gone and cleared.

use tendon::link::framing::{SerialDecoder, encode_serial};
use tendon::link::protocol::{
    Command, Frame, MOTION_ENABLED, MOTORS, Message, MotorState, PackState, Reply, Setpoint, Telemetry, encode, errors,
};
use tendon::mock::{Pack, PackConfig};
use tendon::profile::Profile;

struct Console {
    sequence: u32,
}

impl Console {
    fn frame(&mut self, message: Message) -> Frame {
        self.sequence += 1;
        Frame { sequence: self.sequence, message }
    }

    fn command(&mut self, pack: &mut Pack, command: Command, argument: u16, now: f64) -> Reply {
        let frame = self.frame(Message::command(command, argument));
        match pack.handle(frame, now).map(|f| f.message) {
            Some(Message::Ack { reply, .. }) => reply,
            other => panic!("no acknowledgement: {other:?}"),
        }
    }

    fn setpoint(&mut self, pack: &mut Pack, positions: [i32; MOTORS], rpm: u16, now: f64) {
        let s = Setpoint { time_us: (now * 1e6) as u64, positions, spindle_rpm: rpm, flags: MOTION_ENABLED };
        let frame = self.frame(Message::Setpoint(s));
        assert!(pack.handle(frame, now).is_none());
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
    let mut console = Console { sequence: 0 };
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
    let mut console = Console { sequence: 0 };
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
    let mut console = Console { sequence: 0 };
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
    // It brakes to rest and ends in fault with the watchdog bit on every motor.
    while pack.state == PackState::Stopping && t < silent_from + 2.0 {
        t += 0.001;
        pack.step(t);
    }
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
    let mut console = Console { sequence: 0 };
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
    let mut console = Console { sequence: 0 };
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
    let mut c = Console { sequence: 0 };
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
    let mut c = Console { sequence: 0 };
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
    let mut c = Console { sequence: 10 };
    c.command(&mut pack, Command::Enable, 0, 0.0);
    let mut goal = [0; MOTORS];
    goal[0] = 500;
    // A replayed old frame is refused.
    let old = Frame {
        sequence: 3,
        message: Message::Setpoint(Setpoint { time_us: 0, positions: goal, spindle_rpm: 0, flags: MOTION_ENABLED }),
    };
    assert!(pack.handle(old, 0.001).is_none());
    assert_eq!(pack.stats.stale, 1);
    // Broken bytes are counted by kind.
    let mut bytes = Vec::new();
    encode(&c.frame(Message::Heartbeat { time_us: 0 }), &mut bytes);
    bytes[12] ^= 1;
    assert!(pack.receive(&bytes, 0.002).is_none());
    assert!(pack.receive(&[1, 2, 3], 0.002).is_none());
    assert_eq!(pack.stats.errors.get("BadCrc"), Some(&1));
    assert_eq!(pack.stats.errors.get("Truncated"), Some(&1));
    // Over serial the same frames arrive through the same codec.
    let mut stream = Vec::new();
    encode_serial(&c.frame(Message::Heartbeat { time_us: 1 }), &mut stream);
    let mut decoded = Vec::new();
    SerialDecoder::new().push(&stream, |f| decoded.push(f));
    let frame = decoded.pop().expect("one frame").expect("valid");
    assert!(pack.handle(frame, 0.003).is_none());
    assert_eq!(pack.state, PackState::Armed);
}

#[test]
fn an_unknown_command_is_refused_with_an_acknowledgement() {
    let mut pack = pack();
    let frame = Frame { sequence: 1, message: Message::Command { code: 99, argument: 0 } };
    let reply = pack.handle(frame, 0.0).map(|f| f.message);
    assert_eq!(reply, Some(Message::Ack { sequence: 1, command: 99, reply: Reply::UnknownCommand }));
}

#[test]
fn only_setpoints_and_heartbeats_feed_the_watchdog() {
    let mut pack = pack();
    let mut c = Console { sequence: 0 };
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
    let mut c = Console { sequence: 0 };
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
        pack.handle(frame, t);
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
    let fake = Frame { sequence: 1_000_000, message: Message::Ack { sequence: 0, command: 1, reply: Reply::Accepted } };
    assert!(pack.handle(fake, 0.0).is_none());
    let mut c = Console { sequence: 4 };
    assert_eq!(c.command(&mut pack, Command::Enable, 0, 0.001), Reply::Accepted);
    assert_eq!(pack.stats.errors.get("UnknownType"), Some(&1));
}
