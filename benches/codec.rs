//! Speed of the wire protocol. Target (issue 4): encoding plus decoding one
//! setpoint frame and one telemetry frame under 2 us.

use criterion::{Criterion, criterion_group, criterion_main};
use std::hint::black_box;
use tendon::link::framing::{SerialDecoder, encode_serial};
use tendon::link::protocol::{
    Frame, MOTION_ENABLED, MOTORS, Message, MotorReport, MotorState, PackState, Setpoint, Telemetry, decode, encode,
};

fn codec(c: &mut Criterion) {
    let setpoint = Frame {
        sequence: 1234,
        message: Message::Setpoint(Setpoint {
            time_us: 987_654_321,
            positions: std::array::from_fn(|i| (i as i32 - 9) * 1234),
            spindle_rpm: 9000,
            flags: MOTION_ENABLED,
        }),
    };
    let report = MotorReport {
        position: -12345,
        velocity: 678,
        current_ma: 420,
        temperature_decidegrees: 365,
        state: MotorState::Enabled,
        errors: 0,
    };
    let telemetry = Frame {
        sequence: 99,
        message: Message::Telemetry(Box::new(Telemetry {
            time_us: 123_456,
            last_setpoint: 1234,
            state: PackState::Armed,
            spindle_rpm: 8990,
            motors: [report; MOTORS],
        })),
    };
    let mut buffer = Vec::with_capacity(512);
    c.bench_function("udp_setpoint_and_telemetry_encode_decode", |b| {
        b.iter(|| {
            buffer.clear();
            encode(black_box(&setpoint), &mut buffer);
            let s = decode(black_box(&buffer));
            buffer.clear();
            encode(black_box(&telemetry), &mut buffer);
            let t = decode(black_box(&buffer));
            (s.is_ok(), t.is_ok())
        })
    });
    let mut decoder = SerialDecoder::new();
    c.bench_function("serial_setpoint_and_telemetry_encode_decode", |b| {
        b.iter(|| {
            buffer.clear();
            encode_serial(black_box(&setpoint), &mut buffer);
            encode_serial(black_box(&telemetry), &mut buffer);
            let mut n = 0;
            decoder.push(black_box(&buffer), |f| n += usize::from(f.is_ok()));
            n
        })
    });
}

criterion_group!(benches, codec);
criterion_main!(benches);
