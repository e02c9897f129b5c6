//! What watching for warnings costs. The current's RMS is kept on every
//! telemetry frame, in the stream's real-time path (1000 a second): it must
//! stay far below the 1 ms period. The readings, the closest limit and the
//! tools' state are made once per drawn screen (30 a second at most).

use criterion::{Criterion, criterion_group, criterion_main};
use std::hint::black_box;
use tendon::console::state::Console;
use tendon::console::tools::{TipSpeed, gripper_state};
use tendon::console::watch::{CurrentRms, Inputs, closest, readings};
use tendon::link::protocol::{MOTORS, MotorReport, MotorState, PackState, Telemetry};
use tendon::math::Vec3;
use tendon::profile::Profile;

fn telemetry(time_us: u64) -> Telemetry {
    let report = |m: usize| MotorReport {
        position: 100 * m as i32,
        velocity: 50,
        current_ma: 400 + 10 * m as i16,
        temperature_decidegrees: 300 + m as i16,
        state: MotorState::Enabled,
        errors: 0,
    };
    Telemetry {
        time_us,
        last_setpoint: 1,
        state: PackState::Armed,
        flags: 0,
        spindle_rpm: 3000,
        refused: 0,
        motors: std::array::from_fn(report),
    }
}

fn watch(c: &mut Criterion) {
    let mut rms = CurrentRms::default();
    let mut time_us = 0;
    c.bench_function("current RMS, one telemetry frame (19 motors)", |b| {
        b.iter(|| {
            time_us += 1000;
            rms.update(black_box(&telemetry(time_us)));
        })
    });
    let profile = Profile::builtin().expect("valid");
    let mut console = Console::new(profile.clone());
    console.pack = Some(telemetry(1000));
    console.current_rms.update(&telemetry(1000));
    c.bench_function("readings and the closest limit, one screen", |b| {
        b.iter(|| {
            let all = readings(black_box(&Inputs::of(&console)));
            black_box(closest(&all).map(|r| r.used));
        })
    });
    let mut speed = TipSpeed::default();
    for k in 0..32 {
        speed.update(f64::from(k) * 0.02, Vec3::new(f64::from(k) * 0.2, 0.0, 500.0));
    }
    c.bench_function("tip speed (32 positions) and gripper state, one screen", |b| {
        b.iter(|| {
            black_box(speed.mm_s());
            black_box(gripper_state(&profile, true, console.pack.as_ref().map(|t| &t.motors[MOTORS - 1])));
        })
    });
}

criterion_group!(benches, watch);
criterion_main!(benches);
