//! What the recording benches share: the records the console makes at 1 kHz.

use tendon::link::protocol::{MOTORS, MotorReport, MotorState, PackState, Setpoint, Telemetry};
use tendon::profile::BUILTIN_TEXT;
use tendon::record::{Record, SessionRecord};

pub fn session() -> SessionRecord {
    SessionRecord {
        version: "bench".into(),
        link: "bench".into(),
        profile_source: "built-in".into(),
        profile_toml: BUILTIN_TEXT.into(),
    }
}

/// The k-th setpoint and telemetry records, as the console makes them.
pub fn records(k: u64) -> (Record, Record) {
    let positions: [i32; MOTORS] = std::array::from_fn(|i| ((k as f64 * 0.001 + i as f64).sin() * 2000.0) as i32);
    let setpoint = Setpoint { time_us: k * 1000, positions, spindle_rpm: 8000, flags: 1 };
    let mut motors =
        [MotorReport { state: MotorState::Enabled, temperature_decidegrees: 265, ..MotorReport::default() }; MOTORS];
    for (m, &p) in motors.iter_mut().zip(&positions) {
        m.position = p - 2;
        m.velocity = 120;
        m.current_ma = 310;
    }
    let t = Telemetry {
        time_us: k * 1000,
        last_setpoint: k,
        state: PackState::Armed,
        flags: 0,
        spindle_rpm: 7990,
        refused: 0,
        motors,
    };
    (Record::setpoint(k, &setpoint), Record::telemetry(k, &t, &positions))
}
