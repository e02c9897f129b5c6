//! A recording made to a script, with log times that span the session it
//! stands for: the session, the short cut's plan and its run (two stages),
//! setpoints and telemetry at a fixed rate, a pack fault and an operator's
//! stop, each at a time the tests know beforehand.

use tendon::link::protocol::{MOTORS, MotorReport, MotorState, PackState, Setpoint, Telemetry};
use tendon::profile::{BUILTIN_TEXT, Profile};
use tendon::record::{LogRecord, QUEUE, Record, Recorder, RunRecord, SessionRecord};

pub const ARMED_AT: f64 = 1.0;
pub const PLANNED_AT: f64 = 2.0;
/// When the run starts each of its two stages, and finishes, s.
pub const STAGES_AT: [f64; 2] = [3.0, 5.0];
pub const FINISHED_AT: f64 = 12.0;
/// The pack in fault from here for two seconds, s.
pub const FAULT_AT: f64 = 20.0;
pub const STOP_AT: f64 = 25.0;
pub const STOP_TEXT: &str = "E-STOP: every motor quick-stopped, the console disarmed";

/// The commanded counts of the k-th sample.
pub fn positions(k: u64) -> [i32; MOTORS] {
    std::array::from_fn(|i| ((k as f64 * 0.001 + i as f64).sin() * 200.0) as i32)
}

/// The short cut's plan, planned from the arms' home shapes.
pub fn plan() -> Record {
    let profile = Profile::builtin().expect("valid");
    let cut = super::live::CutFile::new("synthetic");
    let start: Vec<_> = profile.arms.iter().map(|a| a.home).collect();
    let (sequence, plan) = tendon::console::run::load(&cut.0, &profile, &start).expect("planned");
    tendon::console::run::plan_record(std::path::Path::new("short-cut.toml"), &sequence, &plan)
}

fn light(ns: impl Fn(f64) -> u64) -> Vec<(u64, Record)> {
    let log = |t: f64, text: &str| (ns(t), Record::Log(LogRecord { console_time_s: t, text: text.into() }));
    let mut records = vec![
        log(ARMED_AT, "armed: nothing moves until you jog, home or run"),
        (ns(PLANNED_AT), plan()),
        log(PLANNED_AT, "loaded short-cut.toml"),
        log(STOP_AT, STOP_TEXT),
    ];
    // The run, 20 times a second.
    for i in 0..=((FINISHED_AT + 1.0 - STAGES_AT[0]) * 20.0) as u32 {
        let t = STAGES_AT[0] + f64::from(i) / 20.0;
        let stage = usize::from(t >= STAGES_AT[1]);
        let state = if t < FINISHED_AT { "RUNNING" } else { "FINISHED" };
        let run = RunRecord {
            state: state.into(),
            clock_s: t - STAGES_AT[0],
            stage,
            arm: 0,
            planned_mm: [0.0; 3],
            halted: None,
        };
        records.push((ns(t), Record::Run(run)));
    }
    records.sort_by_key(|(t, _)| *t);
    records
}

/// Write `seconds` of the script to `path` at `rate_hz` setpoints and as many
/// telemetry frames a second. Its times count from the session record the
/// recorder writes first (within microseconds).
pub fn write(path: &std::path::Path, seconds: f64, rate_hz: f64) {
    let _ = std::fs::remove_file(path);
    let session = SessionRecord {
        version: "test".into(),
        link: "mock".into(),
        profile_source: "built-in".into(),
        profile_toml: BUILTIN_TEXT.into(),
    };
    let recorder = Recorder::start(path, session, QUEUE).expect("a recording");
    let t0 = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).expect("after 1970").as_nanos() as u64;
    let ns = |seconds: f64| t0 + (seconds * 1e9).round() as u64;
    let mut light = light(ns).into_iter().peekable();
    let samples = (seconds * rate_hz) as u64;
    let mut sent = 0u64;
    for k in 0..samples {
        let t = k as f64 / rate_hz;
        let time = ns(t);
        while let Some((at, record)) = light.next_if(|(lt, _)| *lt <= time) {
            recorder.record_at(at, record);
            sent += 1;
        }
        let positions = positions(k);
        let state = if (ARMED_AT..FAULT_AT).contains(&t) {
            PackState::Armed
        } else if (FAULT_AT..FAULT_AT + 2.0).contains(&t) {
            PackState::Fault
        } else {
            PackState::Idle
        };
        let setpoint =
            Setpoint { time_us: k * 1000, positions, spindle_rpm: 0, flags: u16::from(state == PackState::Armed) };
        let mut motors =
            [MotorReport { state: MotorState::Enabled, temperature_decidegrees: 265, ..MotorReport::default() };
                MOTORS];
        for (m, &p) in motors.iter_mut().zip(&positions) {
            m.position = p;
        }
        if state == PackState::Fault {
            motors[4].errors = tendon::link::protocol::errors::OVER_TEMPERATURE;
        }
        let telemetry =
            Telemetry { time_us: k * 1000, last_setpoint: k, state, flags: 0, spindle_rpm: 0, refused: 0, motors };
        // As fast as the writer takes them, nothing dropped.
        while recorder.view().written + (QUEUE as u64) / 2 < sent {
            std::thread::sleep(std::time::Duration::from_micros(200));
        }
        recorder.record_at(time, Record::setpoint(k, &setpoint));
        recorder.record_at(time, Record::telemetry(k, &telemetry, &positions));
        sent += 2;
    }
    recorder.finish();
    assert_eq!(recorder.view().dropped, 0);
}
