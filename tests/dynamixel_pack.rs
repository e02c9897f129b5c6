//! The pack on DYNAMIXEL servos, end to end: console -> link -> pack -> bus
//! (Protocol 2.0 on a pty) -> simulated X-series servos -> telemetry ->
//! console. The checks are the mock's: nothing outside travel, speeds within
//! the profile, the watchdog's stop in its time, faults on the right motor
//! with the right bit; and the ones real servos need: arming moves nothing, a
//! missing servo refuses arming, and the torque goes off when the pack exits.

mod common;
use common::live::Live;
use std::time::{Duration, Instant};
use tendon::console::sequence::RunState;
use tendon::dynamixel::sim::SimServo;
use tendon::dynamixel::simbus::{self, SimBus};
use tendon::dynamixel::table::{HARDWARE_ERROR_STATUS, TORQUE_ENABLE};
use tendon::link::limits::Limits;
use tendon::link::protocol::{MOTORS, PackState, errors};
use tendon::pack::Pack;
use tendon::pack::dynamixel::DynamixelBus;
use tendon::pack::serve::{Impairments, Running, in_process};
use tendon::profile::Profile;

const PROFILE: &str = include_str!("../profiles/ma2023-dynamixel.toml");
const BAUD: u32 = 4_000_000;

fn profile() -> Profile {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("profiles/ma2023-dynamixel.toml");
    Profile::load(&path).expect("the shipped profile is valid")
}

/// The servos the profile names, as they leave the factory: 19 XM430-W350
/// winches (ids 1 to 19) and an XM430-W210 spindle (id 20).
fn bus() -> SimBus {
    let mut servos: Vec<SimServo> = (1..=19).map(|id| SimServo::new(1020, id)).collect();
    servos.push(SimServo::new(1030, 20));
    simbus::spawn(servos, BAUD).expect("a pty")
}

/// One scene at a time: four simulated buses, packs and consoles at once on
/// a 2-core machine delay a servo's status past what the pack allows.
static ONE_AT_A_TIME: tokio::sync::Mutex<()> = tokio::sync::Mutex::const_new(());

struct Scene {
    bus: SimBus,
    live: Live,
    running: Running<DynamixelBus>,
    limits: Limits,
    /// Dropped last: the next scene waits for this one's threads to end.
    _turn: tokio::sync::MutexGuard<'static, ()>,
}

async fn scene(bus: SimBus) -> Scene {
    let turn = ONE_AT_A_TIME.lock().await;
    let profile = profile();
    let limits = Limits::from_profile(&profile);
    let path = bus.path().to_string_lossy().to_string();
    let dynamixel = DynamixelBus::open(&profile, &limits, &path, BAUD).expect("the bus opens");
    let (link, running) = in_process(Pack::with_bus(dynamixel, &limits), Impairments::default());
    let mut live = Live::start_with(profile, PROFILE, link, 100.0, None);
    live.until("first telemetry", 5.0, |c| c.pack.is_some()).await;
    Scene { _turn: turn, bus, live, running, limits }
}

fn ready(s: &Scene) -> bool {
    s.running.pack.lock().map(|p| tendon::pack::Bus::not_ready(&p.bus).is_none()).unwrap_or(false)
}

async fn until_ready(s: &Scene) {
    let start = Instant::now();
    while !ready(s) {
        assert!(start.elapsed() < Duration::from_secs(10), "the servos were never ready");
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
}

/// Set zero from the console (shift-z, twice): the servos count from here.
async fn zero(s: &mut Scene) {
    s.live.char('Z');
    s.live.char('Z');
    s.live.until("zero set", 2.0, |c| c.log.iter().any(|(_, m)| m.starts_with("zero set"))).await;
}

fn servo_positions(bus: &SimBus) -> Vec<f64> {
    (1..=19).map(|id| bus.with_servo(id, |s| s.position()).expect("on the bus")).collect()
}

/// A fault's cause removed: a cycle or two for the pack to see it gone.
async fn settle() {
    tokio::time::sleep(Duration::from_millis(200)).await;
}

fn torque(bus: &SimBus, id: u8) -> u32 {
    bus.with_servo(id, |s| s.table().get(TORQUE_ENABLE)).expect("on the bus")
}

/// Each motor's speed limit in counts/s, from the profile: mm/s times counts
/// per mm (4096 a turn of a 10 mm drum).
fn speed_limits(profile: &Profile) -> [f64; MOTORS] {
    std::array::from_fn(|i| {
        profile
            .motors
            .iter()
            .find(|m| usize::from(m.id) == i + 1)
            .map_or(0.0, |m| m.speed_limit * f64::from(m.counts_per_rev) / (2.0 * std::f64::consts::PI * m.drum_radius))
    })
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_sample_removal_runs_on_dynamixel_servos_within_travel_and_speed() {
    let mut s = scene(bus()).await;
    until_ready(&s).await;
    // The first arm after the pack starts is refused until set zero.
    s.live.char('A');
    s.live
        .until("arming refused", 2.0, |c| {
            c.log.iter().any(|(_, m)| m.contains("set zero (press shift-z twice), then arm"))
        })
        .await;
    assert!(!s.live.console().armed());
    zero(&mut s).await;
    let before = servo_positions(&s.bus);
    s.live.char('A');
    s.live.until("armed", 5.0, |c| c.armed()).await;
    // The torque goes on within a bus cycle of the pack's enable.
    let armed = Instant::now();
    while !(1..=20).all(|id| torque(&s.bus, id) == 1) {
        assert!(armed.elapsed() < Duration::from_secs(1), "torque on every servo once armed");
        std::thread::sleep(Duration::from_millis(5));
    }
    // Arming moves nothing: each servo's goal was its present position.
    tokio::time::sleep(Duration::from_millis(300)).await;
    for (b, a) in before.iter().zip(servo_positions(&s.bus)) {
        assert!((a - b).abs() <= 1.0, "a servo moved {} counts on arming", a - b);
    }

    let sequence = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("profiles/paths/sample-removal.toml");
    s.live.load(&sequence).await;
    s.live.char('r');
    let limits = s.limits;
    let speeds = speed_limits(&profile());
    let mut frames = 0u64;
    let mut fastest = [0.0f64; MOTORS];
    let start = Instant::now();
    loop {
        let snapshot = s.live.frame();
        let c = &snapshot.console;
        if let Some(t) = c.pack.as_ref() {
            frames += 1;
            for (i, m) in t.motors.iter().enumerate().take(19) {
                let [low, high] = limits.motors[i].travel;
                assert!((low..=high).contains(&m.position), "motor {} at {} outside {low}..{high}", i + 1, m.position);
                fastest[i] = fastest[i].max(f64::from(m.velocity.abs()));
                assert_eq!(m.errors & errors::FAULTS, 0, "motor {} faulted ({:#x}): {:?}", i + 1, m.errors, c.log);
            }
            assert_ne!(t.state, PackState::Fault, "{:?}", c.log);
        }
        match c.sequence.as_ref().map(|r| &r.state) {
            Some(RunState::Finished) => break,
            Some(RunState::Running) => {}
            other => panic!("the run is {other:?}: {:?}", c.log),
        }
        assert!(start.elapsed() < Duration::from_secs(400), "the run did not finish: {:?}", c.log);
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    assert!(frames > 1000, "{frames} telemetry snapshots");
    // Within each motor's speed limit (the servo reports in 0.229 rpm units:
    // 15.6 counts/s), and the cables did move.
    for i in 0..19 {
        assert!(fastest[i] <= speeds[i] + 15.7, "motor {} at {} counts/s (limit {})", i + 1, fastest[i], speeds[i]);
    }
    assert!(fastest.iter().take(18).filter(|&&v| v > 50.0).count() >= 6, "{fastest:?}");
    // The spindle ran, through its belt.
    let spindle = s.bus.with_servo(20, |sv| sv.velocity_rpm()).expect("on the bus");
    assert!(spindle.abs() < 1.0, "the spindle is off at the end: {spindle} rpm");

    // The link goes quiet (the pack hears nothing): the watchdog stops every
    // motor within its 100 ms and the braking, and the torque goes off.
    s.live.char('A');
    let moved = Instant::now();
    if let Ok(mut p) = s.running.pack.lock() {
        p.muted = true;
    }
    let stopped = loop {
        let state = s.running.pack.lock().map(|p| p.state).expect("pack");
        if state == PackState::Fault {
            break moved.elapsed();
        }
        assert!(moved.elapsed() < Duration::from_secs(2), "the watchdog never stopped the pack");
        tokio::time::sleep(Duration::from_millis(5)).await;
    };
    assert!(stopped >= Duration::from_millis(90), "stopped after {stopped:?}, before the watchdog's time");
    let errors_now = s.running.pack.lock().map(|mut p| tendon::pack::Bus::reports(&mut p.bus)).expect("pack");
    assert!(errors_now.iter().take(19).all(|m| m.errors & errors::WATCHDOG != 0));
    tokio::time::sleep(Duration::from_millis(100)).await;
    assert!((1..=19).all(|id| torque(&s.bus, id) == 0), "torque off after the stop");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_missing_servo_refuses_arming_and_is_named_until_it_answers() {
    let bus = bus();
    bus.with_servo(12, |s| s.set_silent(true));
    let mut s = scene(bus).await;
    s.live
        .until("motor 12 flagged", 5.0, |c| {
            c.pack.as_ref().is_some_and(|t| t.motors[11].errors & errors::BUS != 0 && t.state == PackState::Fault)
        })
        .await;
    let others = s.live.console().pack.as_ref().map(|t| t.motors.iter().filter(|m| m.errors != 0).count());
    assert_eq!(others, Some(1), "only motor 12 is flagged");
    assert!(!ready(&s));
    s.live.char('A');
    tokio::time::sleep(Duration::from_millis(300)).await;
    assert!(!s.live.console().armed());
    assert!((1..=19).all(|id| torque(&s.bus, id) == 0), "no torque while a servo is missing");
    // It answers again: clear fault, and it may arm.
    s.bus.with_servo(12, |sv| sv.restore());
    settle().await;
    s.live.char('c');
    s.live.until("fault cleared", 5.0, |c| c.pack.as_ref().is_some_and(|t| t.state == PackState::Idle)).await;
    until_ready(&s).await;
    zero(&mut s).await;
    s.live.char('A');
    s.live.until("armed", 5.0, |c| c.armed()).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn each_servo_fault_shows_on_its_motor_and_clears_by_reboot() {
    let mut s = scene(bus()).await;
    until_ready(&s).await;
    zero(&mut s).await;
    s.live.char('A');
    s.live.until("armed", 5.0, |c| c.armed()).await;

    // A servo that stops answering: bus, on that motor, within a cycle.
    s.bus.with_servo(7, |sv| sv.set_silent(true));
    s.live
        .until("motor 7 bus fault", 2.0, |c| c.pack.as_ref().is_some_and(|t| t.motors[6].errors & errors::BUS != 0))
        .await;
    s.live.until("the pack in fault", 2.0, |c| c.pack.as_ref().is_some_and(|t| t.state == PackState::Fault)).await;
    assert!(!s.live.console().armed());
    // The operator is told which motor, what it drives and why.
    let said = |c: &tendon::console::state::Console, text: &str| c.log.iter().any(|(_, m)| m.contains(text));
    s.live
        .until("the fault named", 2.0, |c| {
            said(c, "the pack reports a fault: motor 7 (left tip 1) BUS (its drive does not answer")
        })
        .await;
    s.bus.with_servo(7, |sv| sv.restore());
    settle().await;
    s.live.char('c');
    s.live.until("cleared", 5.0, |c| c.pack.as_ref().is_some_and(|t| t.state == PackState::Idle)).await;
    until_ready(&s).await;

    // A corrupted status: bus as well.
    s.live.char('A');
    s.live.until("armed again", 5.0, |c| c.armed()).await;
    s.bus.with_servo(3, |sv| sv.corrupt_next(1));
    s.live
        .until("motor 3 bus fault", 2.0, |c| c.pack.as_ref().is_some_and(|t| t.motors[2].errors & errors::BUS != 0))
        .await;
    let flagged = s.live.console().pack.map(|t| t.motors.iter().filter(|m| m.errors & errors::BUS != 0).count());
    assert_eq!(flagged, Some(1), "only the corrupted servo's motor");
    settle().await;
    s.live.char('c');
    s.live.until("cleared", 5.0, |c| c.pack.as_ref().is_some_and(|t| t.state == PackState::Idle)).await;
    until_ready(&s).await;

    // Overload: a jammed drum; the servo's own overload error, as over-current.
    s.live.char('A');
    s.live.until("armed again", 5.0, |c| c.armed()).await;
    s.bus.with_servo(5, |sv| sv.inject_overload());
    s.live
        .until("motor 5 over-current", 10.0, |c| {
            c.pack.as_ref().is_some_and(|t| t.motors[4].errors & errors::OVER_CURRENT != 0)
        })
        .await;
    s.live.until("the overload named", 2.0, |c| said(c, "motor 5 (left middle 2) CURRENT")).await;
    // Cleared only by a reboot, once the cause is gone.
    s.bus.with_servo(5, |sv| sv.restore());
    settle().await;
    assert_ne!(s.bus.with_servo(5, |sv| sv.table().get(HARDWARE_ERROR_STATUS)), Some(0), "latched in the servo");
    s.live.char('c');
    s.live.until("cleared", 5.0, |c| c.pack.as_ref().is_some_and(|t| t.state == PackState::Idle)).await;
    until_ready(&s).await;
    assert_eq!(s.bus.with_servo(5, |sv| sv.table().get(HARDWARE_ERROR_STATUS)), Some(0), "rebooted");

    // Overheating: the winding past its limit, as over-temperature.
    s.live.char('A');
    s.live.until("armed again", 5.0, |c| c.armed()).await;
    s.bus.with_servo(9, |sv| sv.inject_overheating(200.0));
    s.live
        .until("motor 9 over-temperature", 30.0, |c| {
            c.pack.as_ref().is_some_and(|t| t.motors[8].errors & errors::OVER_TEMPERATURE != 0)
        })
        .await;
    s.live.until("the overheating named", 2.0, |c| said(c, "motor 9 (left tip 3) TEMP")).await;
    let t = s.live.console().pack.expect("telemetry");
    assert!(t.motors[8].temperature_decidegrees >= 800, "hot: {}", t.motors[8].temperature_decidegrees);
    assert!(t.motors.iter().enumerate().all(|(i, m)| i == 8 || m.errors & errors::OVER_TEMPERATURE == 0));
}

/// `tendon pack` as its own process: SIGTERM takes the torque off before it exits.
#[test]
fn sigterm_takes_the_torque_off() {
    let _turn = ONE_AT_A_TIME.blocking_lock();
    let bus = bus();
    let key = std::env::temp_dir().join(format!("tendon-dxl-{}.key", std::process::id()));
    let _ = std::fs::remove_file(&key);
    let profile = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("profiles/ma2023-dynamixel.toml");
    let mut pack = std::process::Command::new(env!("CARGO_BIN_EXE_tendon"))
        .args(["pack", "--udp", "127.0.0.1:0", "--profile"])
        .arg(&profile)
        .arg("--bus")
        .arg(format!("dynamixel:{}@{BAUD}", bus.path().display()))
        .stdout(std::process::Stdio::piped())
        .spawn()
        .expect("tendon pack starts");
    // Wait until it has checked the servos: each has its bus watchdog set.
    let start = Instant::now();
    while bus.with_servo(19, |s| s.table().get(tendon::dynamixel::table::BUS_WATCHDOG)) != Some(5) {
        assert!(start.elapsed() < Duration::from_secs(10), "the pack never set the servos");
        std::thread::sleep(Duration::from_millis(20));
    }
    // Torque on by hand, as if armed; the pack must take it off as it exits.
    for id in 1..=20 {
        bus.with_servo(id, |s| s.table_mut().set(TORQUE_ENABLE, 1));
    }
    let signalled = std::process::Command::new("kill").args(["-TERM", &pack.id().to_string()]).status();
    assert!(signalled.is_ok_and(|s| s.success()), "kill -TERM");
    let status = pack.wait().expect("it exits");
    assert!(status.success(), "{status:?}");
    assert!((1..=20).all(|id| torque(&bus, id) == 0), "torque off on every servo");
}
