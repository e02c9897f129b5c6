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
use tendon::pack::{Pack, PackConfig};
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

/// `drive`, keeping the telemetry of every millisecond.
fn drive_logged(
    pack: &mut Pack,
    console: &mut Console,
    positions: [i32; MOTORS],
    from: f64,
    seconds: f64,
) -> (f64, Vec<Telemetry>) {
    let mut t = from;
    let mut log = Vec::new();
    while t < from + seconds {
        t += 0.001;
        console.setpoint(pack, positions, 0, t);
        pack.step(t);
        log.push(telemetry(pack));
    }
    (t, log)
}

/// Run the pack for `seconds` at 1 kHz with nothing sent (a silent console),
/// keeping the telemetry of every millisecond.
fn silence(pack: &mut Pack, from: f64, seconds: f64) -> (f64, Vec<Telemetry>) {
    let mut t = from;
    let mut log = Vec::new();
    while t < from + seconds {
        t += 0.001;
        pack.step(t);
        log.push(telemetry(pack));
    }
    (t, log)
}

/// A motor's limits from the profile, in counts (docs/protocol.md: counts/s =
/// mm/s x counts_per_rev / (2 pi drum_radius_mm)): speed, acceleration.
fn limits(profile: &Profile, id: u8) -> (f64, f64) {
    let m = profile.motor(id).expect("in the motor map");
    let per_mm = f64::from(m.counts_per_rev) / (std::f64::consts::TAU * m.drum_radius);
    (m.speed_limit * per_mm, m.accel_limit * per_mm)
}

/// The pack states in the order they were seen, each once per run of frames.
fn states(log: &[Telemetry]) -> Vec<PackState> {
    let mut seen: Vec<PackState> = log.iter().map(|t| t.state).collect();
    seen.dedup();
    seen
}

#[test]
fn an_enabled_axis_follows_its_setpoint_within_its_limits() {
    let mut pack = pack();
    let mut console = Console::default();
    assert_eq!(console.command(&mut pack, Command::Enable, 0, 0.0), Reply::Accepted);
    assert_eq!(pack.state, PackState::Armed);
    let max_speed = pack.bus.axes[0].model.max_speed;
    let mut goal = [0; MOTORS];
    let far = pack.bus.axes[0].model.travel[1] / 2;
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
    let beyond = pack.bus.axes[3].model.travel[1] + 1;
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
    goal[0] = pack.bus.axes[0].model.travel[1];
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
    let (v, a) = (f64::from(braking.motors[0].velocity.abs()), pack.bus.axes[0].model.max_accel);
    assert!(v > 0.5 * pack.bus.axes[0].model.max_speed, "motor 1 at {v} counts/s when the watchdog fired");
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
    pack.inject(4, errors::OVER_CURRENT);
    t = drive(&mut pack, &mut console, [0; MOTORS], t, 0.2);
    let report = telemetry(&mut pack);
    assert_eq!(report.state, PackState::Fault);
    assert_eq!(report.motors[4].state, MotorState::Fault);
    assert_eq!(report.motors[4].errors, errors::OVER_CURRENT);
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
    assert!(pack.bus.axes.iter().all(|a| a.state == MotorState::Disabled));
}

#[test]
fn the_spindle_ramps_and_the_gripper_stops_at_its_object() {
    let mut pack = pack();
    let mut c = Console::default();
    c.command(&mut pack, Command::Enable, 0, 0.0);
    let gripper = pack.bus.axes[18].model;
    let contact = gripper.contact.expect("motor 19 is the gripper").at;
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
    // Closing raises the gripper's count: its push is positive.
    assert_eq!(report.motors[18].current_ma, 1500, "not pushing");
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
    let sequence = frame.sequence;
    let reply = pack.handle(frame, None, 0.0).map(|f| f.message);
    assert_eq!(reply, Some(Message::Ack { sequence, command: 99, reply: Reply::UnknownCommand }));
    // The undefined code was taken: its sequence is used up.
    let replayed = Frame { session: c.session.id().unwrap_or(0), sequence, message: Message::Heartbeat { time_us: 0 } };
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
    assert!(pack.bus.axes.iter().all(|a| a.errors & errors::WATCHDOG != 0));
}

#[test]
fn a_setpoint_without_the_motion_bit_brakes_to_a_hold() {
    let mut pack = pack();
    let mut c = Console::default();
    c.command(&mut pack, Command::Enable, 0, 0.0);
    let mut goal = [0; MOTORS];
    goal[0] = pack.bus.axes[0].model.travel[1];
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
    let braking = v * v / (2.0 * pack.bus.axes[0].model.max_accel);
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

#[test]
fn each_motor_runs_at_its_profile_speed_and_no_faster() {
    let profile = Profile::builtin().expect("valid");
    let mut pack = Pack::new(PackConfig::from_profile(&profile));
    let mut console = Console::default();
    console.command(&mut pack, Command::Enable, 0, 0.0);
    // Three cables of different speeds to the far end of their travel, and the
    // gripper closing (it meets its object on the way).
    let ids = [1u8, 4, 7, 19];
    let mut goal = [0; MOTORS];
    for id in ids {
        let m = profile.motor(id).expect("in the motor map");
        let far = if id == 19 { profile.gripper.as_ref().expect("a gripper").closed } else { m.travel[1] };
        // Inside the travel in counts, which rounds towards zero (docs/protocol.md, "Limits").
        let (low, high) = m.travel_counts();
        goal[usize::from(id) - 1] = m.counts(far).clamp(low, high) as i32;
    }
    // A reading is within 0.5 count of quantisation and 1 count of noise: a
    // difference of two within 3 counts.
    let noise = 3.0;
    let mut t = 0.0;
    let mut last = telemetry(&mut pack);
    let mut fastest = [0.0f64; MOTORS];
    while t < 3.5 {
        t = drive(&mut pack, &mut console, goal, t, 0.02);
        let now = telemetry(&mut pack);
        // Over the frames' own times (a window is 20 or 21 steps of 1 ms).
        let elapsed = (now.time_us - last.time_us) as f64 * 1e-6;
        for id in ids {
            let i = usize::from(id) - 1;
            let (limit, _) = limits(&profile, id);
            let moved = f64::from(now.motors[i].position - last.motors[i].position).abs();
            assert!(
                moved <= limit * elapsed + noise,
                "motor {id}: {moved} counts in {elapsed} s at {limit:.0} counts/s"
            );
            fastest[i] = fastest[i].max(moved / elapsed);
        }
        last = now;
    }
    for id in ids {
        let (limit, _) = limits(&profile, id);
        let top = fastest[usize::from(id) - 1];
        assert!(top >= 0.98 * limit, "motor {id}: at most {top:.0} counts/s, short of its {limit:.0}");
    }
    assert_eq!(telemetry(&mut pack).state, PackState::Armed);
}

#[test]
fn the_spindle_spins_up_and_down_at_the_profiles_ramp() {
    let profile = Profile::builtin().expect("valid");
    let ramp = profile.spindle.as_ref().expect("a spindle").accel_rpm_s;
    let mut pack = Pack::new(PackConfig::from_profile(&profile));
    let mut c = Console::default();
    c.command(&mut pack, Command::Enable, 0, 0.0);
    let mut t = 0.0;
    let mut up = Vec::new();
    while t < 3.0 {
        t += 0.001;
        c.setpoint(&mut pack, [0; MOTORS], 6000, t);
        pack.step(t);
        up.push(f64::from(telemetry(&mut pack).spindle_rpm));
    }
    // At the ramp until the target (6000 rpm at 3000 rpm/s: 2 s), then there.
    let at = |log: &[f64], s: f64| log[(s * 1000.0) as usize - 1];
    for s in [0.5, 1.0, 1.5] {
        assert!((at(&up, s) - ramp * s).abs() <= 1.0, "{} rpm after {s} s", at(&up, s));
    }
    assert_eq!(at(&up, 2.5), 6000.0);
    // Disarmed, it spins down at the same ramp.
    c.command(&mut pack, Command::Disable, 0, t);
    let down: Vec<f64> = silence(&mut pack, t, 2.5).1.iter().map(|t| f64::from(t.spindle_rpm)).collect();
    for s in [0.5, 1.0, 1.5] {
        assert!((at(&down, s) - (6000.0 - ramp * s)).abs() <= 1.0, "{} rpm {s} s after disarming", at(&down, s));
    }
    assert_eq!(at(&down, 2.1), 0.0);
}

/// Motor `i` brakes at no more than `accel` over `log` (1 ms frames), its
/// speed falling monotonically; the frame index at which it reports rest.
fn braking(log: &[Telemetry], i: usize, accel: f64) -> usize {
    let v: Vec<f64> = log.iter().map(|t| f64::from(t.motors[i].velocity).abs()).collect();
    // Telemetry rounds the velocity to a count/s.
    for (k, w) in v.windows(2).enumerate() {
        assert!(w[1] <= w[0] + 1.0, "motor {}: speeds up while stopping at frame {k}: {w:?}", i + 1);
        assert!(w[0] - w[1] <= accel * 0.001 + 1.0, "motor {}: drops {w:?} in 1 ms at frame {k}", i + 1);
    }
    v.iter().position(|v| v.abs() <= 1.0).unwrap_or(v.len())
}

#[test]
fn a_stop_at_speed_decelerates_at_the_accel_limit_and_shows_stopping() {
    let profile = Profile::builtin().expect("valid");
    let (speed, accel) = limits(&profile, 1);
    let lag = 0.005;
    // The watchdog's stop ends in fault, the operator's in idle.
    for watchdog in [true, false] {
        let mut pack = Pack::new(PackConfig::from_profile(&profile));
        let mut c = Console::default();
        c.command(&mut pack, Command::Enable, 0, 0.0);
        let mut goal = [0; MOTORS];
        goal[0] = pack.bus.axes[0].model.travel[1];
        let t = drive(&mut pack, &mut c, goal, 0.0, 0.5);
        let (_, log) = if watchdog {
            silence(&mut pack, t, 0.5)
        } else {
            let (t, mut log) = drive_logged(&mut pack, &mut c, goal, t, 0.05);
            assert_eq!(c.command(&mut pack, Command::QuickStop, 0, t), Reply::Accepted);
            log.extend(drive_logged(&mut pack, &mut c, goal, t, 0.45).1);
            (t, log)
        };
        let end = if watchdog { PackState::Fault } else { PackState::Idle };
        assert_eq!(states(&log), [PackState::Armed, PackState::Stopping, end]);
        let first = log.iter().position(|t| t.state == PackState::Stopping).expect("stopping");
        let last = log.iter().position(|t| t.state == end).expect("the end");
        // From cruising at full speed, at the limit to rest: v / a. Then the
        // loop's lag settles: its tail falls as exp(-t / lag) from lag x a
        // (260 counts/s) to rest (1 count/s) in about 6 lags; 10 allowed.
        let cruising = f64::from(log[first - 1].motors[0].velocity);
        assert!((cruising - speed).abs() <= 2.0, "{cruising} counts/s before the stop");
        let rest = braking(&log[first - 1..=last], 0, accel);
        let least = speed / accel;
        assert!(rest as f64 * 0.001 >= least, "motor 1 at rest {rest} ms after the stop: under {least} s");
        let stopping = (last - first) as f64 * 0.001;
        assert!(stopping <= least + 10.0 * lag, "stopping {stopping} s");
        assert!(log[first..last].iter().all(|t| t.motors[0].state == MotorState::QuickStop));
        let motor = if watchdog { MotorState::Fault } else { MotorState::Disabled };
        assert!(log[last].motors.iter().all(|m| m.state == motor), "{:?}", log[last].motors);
    }
}

#[test]
fn the_watchdog_fires_100_ms_after_the_last_feed() {
    let mut pack = pack();
    let mut c = Console::default();
    c.command(&mut pack, Command::Enable, 0, 0.0);
    let fed = drive(&mut pack, &mut c, [0; MOTORS], 0.0, 0.2);
    let (_, log) = silence(&mut pack, fed, 0.2);
    let fired = log.iter().find(|t| t.state != PackState::Armed).expect("the watchdog fired");
    let after = fired.time_us as f64 * 1e-6 - fed;
    assert!((after - 0.1).abs() <= 0.001, "fired {after} s after the last setpoint");
    assert_eq!(fired.state, PackState::Stopping);
    assert!(fired.motors.iter().all(|m| m.errors & errors::WATCHDOG != 0));
}

#[test]
fn a_quick_stop_at_rest_still_shows_stopping() {
    let mut pack = pack();
    let mut c = Console::default();
    c.command(&mut pack, Command::Enable, 0, 0.0);
    let t = drive(&mut pack, &mut c, [0; MOTORS], 0.0, 0.1);
    assert!(telemetry(&mut pack).motors.iter().all(|m| m.velocity == 0));
    assert_eq!(c.command(&mut pack, Command::QuickStop, 0, t), Reply::Accepted);
    let (_, log) = drive_logged(&mut pack, &mut c, [0; MOTORS], t, 0.01);
    assert_eq!(states(&log), [PackState::Stopping, PackState::Idle]);
    let stopping = log.iter().filter(|t| t.state == PackState::Stopping).count();
    assert!((1..=2).contains(&stopping), "{stopping} frames stopping");
    // The watchdog's stop at rest shows too.
    c.command(&mut pack, Command::Enable, 0, t);
    let fed = drive(&mut pack, &mut c, [0; MOTORS], t, 0.05);
    let (_, log) = silence(&mut pack, fed, 0.2);
    assert_eq!(states(&log), [PackState::Armed, PackState::Stopping, PackState::Fault]);
}

#[test]
fn one_motors_fault_stops_the_others_at_their_limit_and_disables_them() {
    let profile = Profile::builtin().expect("valid");
    let mut pack = Pack::new(PackConfig::from_profile(&profile));
    let mut c = Console::default();
    c.command(&mut pack, Command::Enable, 0, 0.0);
    let mut goal = [0; MOTORS];
    goal[0] = pack.bus.axes[0].model.travel[1];
    goal[3] = pack.bus.axes[3].model.travel[0];
    let t = drive(&mut pack, &mut c, goal, 0.0, 0.5);
    // Motor 4 fails at speed; the console goes on sending.
    pack.inject(3, errors::OVER_CURRENT);
    let (_, log) = drive_logged(&mut pack, &mut c, goal, t, 0.5);
    assert_eq!(states(&log), [PackState::Stopping, PackState::Fault]);
    let last = log.iter().position(|t| t.state == PackState::Fault).expect("fault");
    // Both brake at their own limit: neither stops dead.
    for (i, id) in [(0, 1), (3, 4)] {
        let (speed, accel) = limits(&profile, id);
        let rest = braking(&log[..=last], i, accel);
        assert!(rest as f64 * 0.001 >= speed / accel, "motor {id} at rest after {rest} ms");
    }
    assert_eq!(log[0].motors[0].state, MotorState::QuickStop);
    assert_eq!(log[0].motors[3].state, MotorState::QuickStop);
    let end = &log[last];
    assert_eq!((end.motors[3].state, end.motors[3].errors), (MotorState::Fault, errors::OVER_CURRENT));
    for (i, m) in end.motors.iter().enumerate().filter(|(i, _)| *i != 3) {
        assert_eq!((m.state, m.errors), (MotorState::Disabled, 0), "motor {}", i + 1);
    }
}

#[test]
fn a_disable_during_a_fault_stop_keeps_the_fault_and_during_a_quick_stop_goes_idle() {
    enum Stop {
        Watchdog,
        MotorFault,
        Operator,
    }
    for stop in [Stop::Watchdog, Stop::MotorFault, Stop::Operator] {
        let mut pack = pack();
        let mut c = Console::default();
        c.command(&mut pack, Command::Enable, 0, 0.0);
        let mut goal = [0; MOTORS];
        goal[0] = pack.bus.axes[0].model.travel[1];
        let mut t = drive(&mut pack, &mut c, goal, 0.0, 0.5);
        match stop {
            Stop::Watchdog => t = silence(&mut pack, t, 0.11).0,
            Stop::MotorFault => {
                pack.inject(1, errors::ENCODER);
                t = drive(&mut pack, &mut c, goal, t, 0.01);
            }
            Stop::Operator => {
                c.command(&mut pack, Command::QuickStop, 0, t);
                t = drive(&mut pack, &mut c, goal, t, 0.01);
            }
        }
        // Motor 1 is still braking.
        let braking = telemetry(&mut pack);
        assert_eq!(braking.state, PackState::Stopping);
        assert!(braking.motors[0].velocity > 1000, "{}", braking.motors[0].velocity);
        assert_eq!(c.command(&mut pack, Command::Disable, 0, t), Reply::Accepted);
        let (want, motors): (PackState, Vec<MotorState>) = match stop {
            Stop::Watchdog => (PackState::Fault, vec![MotorState::Fault; MOTORS]),
            Stop::MotorFault => {
                let mut m = vec![MotorState::Disabled; MOTORS];
                m[1] = MotorState::Fault;
                (PackState::Fault, m)
            }
            Stop::Operator => (PackState::Idle, vec![MotorState::Disabled; MOTORS]),
        };
        assert_eq!(pack.state, want, "at the acknowledgement");
        let (_, log) = drive_logged(&mut pack, &mut c, goal, t, 0.05);
        assert!(log.iter().all(|t| t.state == want), "{:?}", states(&log));
        let seen: Vec<MotorState> = log[0].motors.iter().map(|m| m.state).collect();
        assert_eq!(seen, motors);
    }
}

#[test]
fn a_watchdog_set_while_armed_counts_from_the_last_feed_at_once_and_survives_clear_fault() {
    let mut pack = pack();
    let mut c = Console::default();
    c.command(&mut pack, Command::Enable, 0, 0.0);
    let fed = drive(&mut pack, &mut c, [0; MOTORS], 0.0, 0.1);
    // 30 ms, set as the console falls silent.
    assert_eq!(c.command(&mut pack, Command::SetWatchdog, 30, fed), Reply::Accepted);
    let (t, log) = silence(&mut pack, fed, 0.1);
    let fired = log.iter().find(|t| t.state != PackState::Armed).expect("fired");
    let after = fired.time_us as f64 * 1e-6 - fed;
    assert!((after - 0.03).abs() <= 0.001, "fired {after} s after the last setpoint");
    // Cleared and armed again, it is still 30 ms.
    let t = silence(&mut pack, t, 0.3).0;
    assert_eq!(c.command(&mut pack, Command::ClearFault, 0, t), Reply::Accepted);
    assert_eq!(c.command(&mut pack, Command::Enable, 0, t), Reply::Accepted);
    let fed = drive(&mut pack, &mut c, [0; MOTORS], t, 0.1);
    let (t, log) = silence(&mut pack, fed, 0.1);
    let fired = log.iter().find(|t| t.state != PackState::Armed).expect("fired");
    let after = fired.time_us as f64 * 1e-6 - fed;
    assert!((after - 0.03).abs() <= 0.001, "fired {after} s after the last setpoint");
    // A timeout shorter than the silence so far fires at the next step.
    let t = silence(&mut pack, t, 0.3).0;
    c.command(&mut pack, Command::ClearFault, 0, t);
    c.command(&mut pack, Command::Enable, 0, t);
    c.command(&mut pack, Command::SetWatchdog, 100, t);
    let fed = drive(&mut pack, &mut c, [0; MOTORS], t, 0.05);
    let (t, log) = silence(&mut pack, fed, 0.05);
    assert!(log.iter().all(|t| t.state == PackState::Armed));
    assert_eq!(c.command(&mut pack, Command::SetWatchdog, 20, t), Reply::Accepted);
    let (_, log) = silence(&mut pack, t, 0.001);
    assert_eq!(log[0].state, PackState::Stopping);
}

#[test]
fn an_overheated_winding_faults_until_it_has_cooled_below_70_degrees() {
    let mut pack = pack();
    let mut c = Console::default();
    c.command(&mut pack, Command::Enable, 0, 0.0);
    let injected = drive(&mut pack, &mut c, [0; MOTORS], 0.0, 0.05);
    pack.inject(4, errors::OVER_TEMPERATURE);
    let t = drive(&mut pack, &mut c, [0; MOTORS], injected, 0.2);
    let report = telemetry(&mut pack);
    assert_eq!(report.state, PackState::Fault);
    let m = report.motors[4];
    assert_eq!((m.state, m.errors), (MotorState::Fault, errors::OVER_TEMPERATURE));
    assert!(m.temperature_decidegrees >= 800, "{} decidegrees", m.temperature_decidegrees);
    assert_eq!(report.motors[0].temperature_decidegrees, 250);
    assert_eq!(c.command(&mut pack, Command::ClearFault, 0, t), Reply::FaultCausePresent);
    // Without current it cools as T = 25 + (85 - 25) exp(-t / 60 s): below 70
    // degrees after 60 ln(60 / 45) = 17.26 s.
    let cooled = 60.0 * (60.0f64 / 45.0).ln();
    let expected = |s: f64| 25.0 + 60.0 * (-s / 60.0).exp();
    for (s, reply) in [(cooled - 0.2, Reply::FaultCausePresent), (cooled + 0.2, Reply::Accepted)] {
        pack.step(injected + s);
        let m = telemetry(&mut pack).motors[4];
        let degrees = f64::from(m.temperature_decidegrees) / 10.0;
        assert!((degrees - expected(s)).abs() <= 0.1, "{degrees} degrees after {s} s");
        assert_eq!(c.command(&mut pack, Command::ClearFault, 0, injected + s), reply, "after {s} s at {degrees}");
    }
    assert_eq!(pack.state, PackState::Idle);
}

#[test]
fn the_current_is_signed_like_the_acceleration_and_the_speed() {
    let mut pack = pack();
    let mut c = Console::default();
    c.command(&mut pack, Command::Enable, 0, 0.0);
    // Motor 1 out towards more counts, motor 2 towards fewer.
    let mut goal = [0; MOTORS];
    goal[0] = pack.bus.axes[0].model.travel[1];
    goal[1] = pack.bus.axes[1].model.travel[0];
    // Accelerating (full speed takes 0.1 s), then cruising.
    let (t, log) = drive_logged(&mut pack, &mut c, goal, 0.0, 0.05);
    let (_, cruise) = drive_logged(&mut pack, &mut c, goal, t, 0.5);
    for (phase, frames) in [("accelerating", &log[10..]), ("cruising", &cruise[300..])] {
        for f in frames {
            let (up, down) = (f.motors[0], f.motors[1]);
            assert!(up.current_ma > 0 && up.velocity > 0, "{phase} up: {up:?}");
            assert!(down.current_ma < 0 && down.velocity < 0, "{phase} down: {down:?}");
        }
    }
    // The torque that accelerates is larger than the one that holds a speed.
    assert!(log[40].motors[0].current_ma > cruise[400].motors[0].current_ma);
}
