//! Speed of the wire protocol, version 2. Target (issue 4, with signing):
//! encode + sign + verify + decode of one setpoint frame and one telemetry
//! frame under 5 us together. Separately, for where the time goes: each frame
//! alone, the signature alone (HMAC-SHA-256 over the frame), and serial framing.

use criterion::{Criterion, criterion_group, criterion_main};
use std::hint::black_box;
use tendon::link::auth::{Key, Signer};
use tendon::link::framing::{SerialDecoder, encode_serial};
use tendon::link::protocol::{
    Frame, MOTION_ENABLED, MOTORS, Message, MotorReport, MotorState, PackState, Setpoint, Telemetry, decode, encode,
};

fn frames() -> (Frame, Frame) {
    let setpoint = Frame {
        session: 0x5EED_1234_ABCD_0042,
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
        session: 0x5EED_1234_ABCD_0042,
        sequence: 99,
        message: Message::Telemetry(Box::new(Telemetry {
            time_us: 123_456,
            last_setpoint: 1234,
            state: PackState::Armed,
            flags: 0,
            spindle_rpm: 8990,
            refused: 0,
            motors: [report; MOTORS],
        })),
    };
    (setpoint, telemetry)
}

fn codec(c: &mut Criterion) {
    let (setpoint, telemetry) = frames();
    // A real key: the all-zero one costs the same, but is not what is shipped.
    let signer = Signer::new(&Key::from_bytes(std::array::from_fn(|i| (i as u8).wrapping_mul(37) ^ 0xA5)));
    let mut buffer = Vec::with_capacity(512);
    c.bench_function("udp_setpoint_and_telemetry_encode_sign_verify_decode", |b| {
        b.iter(|| {
            buffer.clear();
            encode(black_box(&setpoint), &signer, &mut buffer);
            let s = decode(black_box(&buffer), &signer);
            buffer.clear();
            encode(black_box(&telemetry), &signer, &mut buffer);
            let t = decode(black_box(&buffer), &signer);
            assert!(s.is_ok() && t.is_ok());
        })
    });
    for (name, frame) in [("setpoint", &setpoint), ("telemetry", &telemetry)] {
        c.bench_function(&format!("udp_{name}_encode_sign_verify_decode"), |b| {
            b.iter(|| {
                buffer.clear();
                encode(black_box(frame), &signer, &mut buffer);
                decode(black_box(&buffer), &signer).is_ok()
            })
        });
        let mut signed = Vec::new();
        encode(frame, &signer, &mut signed);
        let body = signed.len() - tendon::link::auth::TAG;
        c.bench_function(&format!("{name}_sign_and_verify_only"), |b| {
            b.iter(|| {
                let tag = signer.tag(black_box(&signed[..body]));
                signer.verify(black_box(&signed[..body]), &tag)
            })
        });
    }
    let mut decoder = SerialDecoder::new();
    c.bench_function("serial_setpoint_and_telemetry_encode_sign_verify_decode", |b| {
        b.iter(|| {
            buffer.clear();
            encode_serial(black_box(&setpoint), &signer, &mut buffer);
            encode_serial(black_box(&telemetry), &signer, &mut buffer);
            let mut n = 0;
            decoder.push(black_box(&buffer), &signer, |f| n += usize::from(f.is_ok()));
            assert_eq!(n, 2);
        })
    });
}

criterion_group!(benches, codec);
criterion_main!(benches);
