//! The DYNAMIXEL bus cycle of 20 servos on the simulated bus (issue 14),
//! measured through `dynamixel2` as the pack's master would run it: a sync
//! write of 20 goals (4 bytes), then the state block (Moving to Present
//! Temperature, 25 bytes) by sync read, or by fast sync read; with the
//! return delay at 0 and at the factory's 250 (500 us). Printed next to the
//! figure computed from the bytes (budget.rs). The sim holds each answer
//! until its wire time is up, so the measured cycle is the computed one plus
//! the pty's and the two threads' latency.

use std::time::{Duration, Instant};

use dynamixel2::Bus;
use dynamixel2::instructions::SyncWriteData;
use dynamixel2::serial2::SerialPort;
use tendon::dynamixel::budget;
use tendon::dynamixel::packet::{BROADCAST, instruction};
use tendon::dynamixel::sim::SimServo;
use tendon::dynamixel::simbus;
use tendon::dynamixel::table::{GOAL_POSITION, OPERATING_MODE, RETURN_DELAY_TIME, TORQUE_ENABLE};

const SERVOS: u8 = 20;
const BLOCK: u16 = 122;
const BLOCK_LEN: u16 = 25;
const CYCLES: usize = 300;

fn main() {
    if std::env::args().any(|a| a == "--list") {
        return;
    }
    println!("DYNAMIXEL bus cycle, {SERVOS} servos: sync write of 4-byte goals + read of {BLOCK_LEN} bytes each");
    println!("{:>6} {:>6} {:>10} {:>10} {:>10} {:>10}", "Mbps", "delay", "read", "computed", "median", "p99");
    for baud in [1_000_000u32, 4_000_000] {
        for delay in [0u8, 250] {
            for fast in [false, true] {
                let (median, p99) = measure(baud, delay, fast);
                let b = budget::Bus { baud, return_delay_us: f64::from(delay) * 2.0 };
                let (n, w, r) = (usize::from(SERVOS), 4, usize::from(BLOCK_LEN));
                let computed = if fast { b.fast_cycle(n, w, r) } else { b.cycle(n, w, r) };
                println!(
                    "{:>6} {:>4}us {:>10} {:>8.2}ms {:>8.2}ms {:>8.2}ms",
                    baud / 1_000_000,
                    u32::from(delay) * 2,
                    if fast { "fast sync" } else { "sync" },
                    computed * 1e3,
                    median.as_secs_f64() * 1e3,
                    p99.as_secs_f64() * 1e3
                );
            }
        }
    }
}

/// Median and 99th percentile of `CYCLES` cycles.
fn measure(baud: u32, delay: u8, fast: bool) -> (Duration, Duration) {
    let servos = (1..=SERVOS)
        .map(|id| {
            let mut s = SimServo::new(1020, id);
            s.table_mut().set(OPERATING_MODE, 4);
            s.table_mut().set(RETURN_DELAY_TIME, u32::from(delay));
            s.table_mut().set(TORQUE_ENABLE, 1);
            s
        })
        .collect();
    let sim = simbus::spawn(servos, baud).expect("a pty");
    let port = SerialPort::open(sim.path(), baud).expect("the pty");
    let mut bus = Bus::with_buffers(port, vec![0u8; 1024], vec![0u8; 1024]).expect("a bus");
    let ids: Vec<u8> = (1..=SERVOS).collect();
    let mut times = Vec::with_capacity(CYCLES);
    for k in 0..CYCLES + 20 {
        let goals: Vec<SyncWriteData<u32>> =
            ids.iter().map(|&motor_id| SyncWriteData { motor_id, data: (k % 4000) as u32 }).collect();
        let start = Instant::now();
        bus.sync_write_u32(GOAL_POSITION.address, &goals).expect("goals");
        if fast {
            bus.write_instruction(BROADCAST, instruction::FAST_SYNC_READ, 4 + ids.len(), |p| {
                p[..2].copy_from_slice(&BLOCK.to_le_bytes());
                p[2..4].copy_from_slice(&BLOCK_LEN.to_le_bytes());
                p[4..].copy_from_slice(&ids);
            })
            .expect("request");
            let expected = (ids.len() * (usize::from(BLOCK_LEN) + 4)) as u16;
            bus.read_status_response(expected).expect("the fast answer");
        } else {
            let mut answered = 0;
            bus.sync_read_cb(&ids, BLOCK, BLOCK_LEN, |r| answered += usize::from(r.is_ok())).expect("sync read");
            assert_eq!(answered, ids.len());
        }
        // The first cycles warm the threads up.
        if k >= 20 {
            times.push(start.elapsed());
        }
    }
    times.sort();
    (times[CYCLES / 2], times[CYCLES * 99 / 100])
}
