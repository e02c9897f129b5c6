//! The simulated DYNAMIXEL bus driven as real servos by an independent
//! master, the `dynamixel2` crate, through the pty the bus opens. Expected
//! values come from the X-series manual (units, factory values, error
//! numbers) and from kinematics; timings are checked as orderings or with
//! generous bounds, since the machine may be loaded.

use std::thread::sleep;
use std::time::{Duration, Instant};

use dynamixel2::instructions::SyncWriteData;
use dynamixel2::serial2::SerialPort;
use dynamixel2::{Bus, ReadError, TransferError};
use tendon::dynamixel::packet::{BROADCAST, instruction};
use tendon::dynamixel::sim::SimServo;
use tendon::dynamixel::simbus::{self, SimBus};
use tendon::dynamixel::table::{
    BUS_WATCHDOG, GOAL_POSITION, HARDWARE_ERROR_STATUS, MOVING, OPERATING_MODE, PRESENT_CURRENT, PRESENT_POSITION,
    PRESENT_TEMPERATURE, PRESENT_VELOCITY, PROFILE_ACCELERATION, PROFILE_VELOCITY, RETURN_DELAY_TIME, TORQUE_ENABLE,
    hardware_error,
};

const XM430_W350: u16 = 1020;
/// Moving (122) to Present Temperature (146): 25 bytes.
const BLOCK: u16 = 122;
const BLOCK_LEN: u16 = 25;

/// `n` servos, ids 1..=n, in extended position mode.
fn winches(n: u8) -> Vec<SimServo> {
    (1..=n)
        .map(|id| {
            let mut s = SimServo::new(XM430_W350, id);
            s.table_mut().set(OPERATING_MODE, 4);
            s
        })
        .collect()
}

fn open(sim: &SimBus, baud: u32) -> Bus<Vec<u8>, Vec<u8>> {
    Bus::open(sim.path(), baud).expect("dynamixel2 opens the pty")
}

fn motor_error(e: &TransferError) -> Option<u8> {
    match e {
        TransferError::ReadError(ReadError::MotorError(m)) => Some(m.error_number()),
        _ => None,
    }
}

/// The block's fields at their offsets from 122.
struct State {
    moving: u8,
    current: i16,
    velocity: i32,
    position: i32,
    temperature: u8,
}

fn state(block: &[u8]) -> State {
    let at = |item: u16| usize::from(item - BLOCK);
    let i32_at = |a: usize| i32::from_le_bytes([block[a], block[a + 1], block[a + 2], block[a + 3]]);
    State {
        moving: block[at(MOVING.address)],
        current: i16::from_le_bytes([block[at(PRESENT_CURRENT.address)], block[at(PRESENT_CURRENT.address) + 1]]),
        velocity: i32_at(at(PRESENT_VELOCITY.address)),
        position: i32_at(at(PRESENT_POSITION.address)),
        temperature: block[at(PRESENT_TEMPERATURE.address)],
    }
}

#[test]
fn ping_read_and_write_at_1_and_4_mbps() {
    for baud in [1_000_000, 4_000_000] {
        let sim = simbus::spawn(winches(3), baud).expect("pty");
        let mut bus = open(&sim, baud);
        for id in 1..=3 {
            let ping = bus.ping(id).expect("ping");
            assert_eq!((ping.motor_id, ping.data.model), (id, XM430_W350));
            assert!(ping.data.firmware >= 45, "fast sync read needs v45");
        }
        // The factory's return delay, 250 (500 us), and the mode set above.
        assert_eq!(bus.read_u8(2, RETURN_DELAY_TIME.address).expect("read").data, 250);
        assert_eq!(bus.read_u8(2, OPERATING_MODE.address).expect("read").data, 4);
        bus.write_u32(3, PROFILE_VELOCITY.address, 123).expect("write");
        assert_eq!(bus.read_u32(3, PROFILE_VELOCITY.address).expect("read").data, 123);
        assert_eq!(sim.with_servo(3, |s| s.table().get(PROFILE_VELOCITY)), Some(123));
        // A read-only item refuses a write: access error (0x07).
        let e = bus.write_u32(3, PRESENT_POSITION.address, 0).expect_err("read only");
        assert_eq!(motor_error(&e), Some(0x07), "{e:?}");
        assert!(sim.seen().instructions >= 8);
        assert_eq!(sim.seen().bad_packets, 0);
    }
}

/// Sync write of goals, then sync read of the state block until the moves
/// end: each takes the trapezoid's time D / v + v / a, and no present
/// velocity exceeds the profile velocity.
#[test]
fn moves_by_sync_write_follow_the_profile() {
    let ids = [1u8, 2, 3, 4];
    let sim = simbus::spawn(winches(4), 1_000_000).expect("pty");
    let mut bus = open(&sim, 1_000_000);
    let (v_units, a_units) = (120u32, 60u32);
    bus.sync_write_u32(PROFILE_VELOCITY.address, ids.map(|motor_id| SyncWriteData { motor_id, data: v_units }))
        .expect("profile velocity");
    bus.sync_write_u32(PROFILE_ACCELERATION.address, ids.map(|motor_id| SyncWriteData { motor_id, data: a_units }))
        .expect("profile acceleration");
    bus.sync_write_u8(TORQUE_ENABLE.address, ids.map(|motor_id| SyncWriteData { motor_id, data: 1 })).expect("torque");
    // Manual units: 0.229 rpm, 214.577 rev/min^2, 4096 counts a turn.
    let v = f64::from(v_units) * 0.229 / 60.0 * 4096.0;
    let a = f64::from(a_units) * 214.577 / 3600.0 * 4096.0;
    // Forward moves only: a negative velocity next to a negative current
    // trips dynamixel2's unstuffing (see the test below).
    let distances = [4096i32, 2048, 8192, 150];
    let expected: Vec<f64> = distances
        .iter()
        .map(|&d| {
            let d = f64::from(d);
            if d >= v * v / a { d / v + v / a } else { 2.0 * (d / a).sqrt() }
        })
        .collect();
    let goals: Vec<SyncWriteData<u32>> =
        ids.iter().zip(distances).map(|(&motor_id, d)| SyncWriteData { motor_id, data: d as u32 }).collect();
    let start = Instant::now();
    bus.sync_write_u32(GOAL_POSITION.address, &goals).expect("goals");
    let mut done: Vec<Option<f64>> = vec![None; ids.len()];
    let mut fastest = [0i32; 4];
    while done.iter().any(Option::is_none) {
        assert!(start.elapsed() < Duration::from_secs(20), "still moving: {done:?}");
        let t = start.elapsed().as_secs_f64();
        let mut read = Vec::new();
        bus.sync_read_cb(&ids, BLOCK, BLOCK_LEN, |r| read.push(r.map(|r| (r.motor_id, r.data.to_vec()))))
            .expect("sync read");
        let read: Vec<_> = read.into_iter().map(|r| r.expect("every servo answers")).collect();
        for (i, (id, data)) in read.iter().enumerate() {
            assert_eq!(*id, ids[i], "in the order asked");
            let s = state(data);
            fastest[i] = fastest[i].max(s.velocity.abs());
            if s.moving == 0 && done[i].is_none() {
                assert_eq!(s.position, distances[i], "servo {} at its goal", ids[i]);
                done[i] = Some(t);
            }
        }
        sleep(Duration::from_millis(5));
    }
    for i in 0..ids.len() {
        let took = done[i].unwrap_or_default();
        // Seen no earlier than the profile allows, and within a loaded
        // machine's slack of it.
        assert!(
            took > expected[i] - 0.05 && took < expected[i] * 1.3 + 0.3,
            "servo {}: {took} s, {} s",
            ids[i],
            expected[i]
        );
        assert!(fastest[i] <= v_units as i32, "servo {}: {} > {v_units}", ids[i], fastest[i]);
    }
    // The long moves cruised at the profile velocity; the 150-count one, shorter
    // than v^2 / a (240 counts), peaked at sqrt(a D), 95 units.
    assert!(fastest[2] >= v_units as i32 - 2);
    let peak = (a * f64::from(distances[3])).sqrt() / 4096.0 * 60.0 / 0.229;
    assert!((f64::from(fastest[3]) - peak).abs() <= 4.0, "{} vs {peak}", fastest[3]);
}

#[test]
fn current_and_temperature_come_from_the_load() {
    let sim = simbus::spawn(winches(2), 1_000_000).expect("pty");
    let mut bus = open(&sim, 1_000_000);
    bus.write_u8(1, TORQUE_ENABLE.address, 1).expect("torque");
    // 538 mA of cable tension: 200 units of about 2.69 mA.
    sim.with_servo(1, |s| s.set_load_ma(538.0));
    sleep(Duration::from_millis(20));
    let read = bus.sync_read(&[1, 2], BLOCK, BLOCK_LEN).expect("sync read");
    assert_eq!(state(&read[0].data).current, 200);
    assert_eq!(state(&read[1].data).current, 0, "torque off draws nothing");
    assert_eq!(state(&read[1].data).temperature, 25);
}

#[test]
fn torque_locks_the_eeprom_and_reboot_clears_a_hardware_error() {
    let sim = simbus::spawn(winches(2), 1_000_000).expect("pty");
    let mut bus = open(&sim, 1_000_000);
    bus.write_u8(1, TORQUE_ENABLE.address, 1).expect("torque on");
    let e = bus.write_u8(1, OPERATING_MODE.address, 3).expect_err("EEPROM while torque on");
    assert_eq!(motor_error(&e), Some(0x07));
    // A jammed drum: after a second at its maximum output, overload.
    sim.with_servo(1, |s| s.inject_overload());
    let start = Instant::now();
    loop {
        let r = bus.read_u8(1, HARDWARE_ERROR_STATUS.address).expect("read");
        if r.alert {
            assert_eq!(r.data, hardware_error::OVERLOAD);
            break;
        }
        assert!(start.elapsed() < Duration::from_secs(10), "no overload");
        sleep(Duration::from_millis(20));
    }
    assert!(start.elapsed() >= Duration::from_millis(900), "overload took {:?}", start.elapsed());
    sim.with_servo(1, |s| s.restore());
    // Shutdown (52 has bit 5): torque went off, and stays off.
    assert_eq!(bus.read_u8(1, TORQUE_ENABLE.address).expect("read").data, 0);
    let on = bus.write_u8(1, TORQUE_ENABLE.address, 1).expect("write taken");
    assert!(on.alert);
    assert_eq!(bus.read_u8(1, TORQUE_ENABLE.address).expect("read").data, 0);
    // The other servo never saw it.
    assert!(!bus.ping(2).expect("ping").alert);
    bus.reboot(1).expect("reboot");
    let r = bus.read_u8(1, HARDWARE_ERROR_STATUS.address).expect("read");
    assert_eq!((r.data, r.alert), (0, false));
    assert_eq!(bus.read_u8(1, OPERATING_MODE.address).expect("read").data, 4, "EEPROM kept");
    bus.write_u8(1, TORQUE_ENABLE.address, 1).expect("torque on again");
    assert_eq!(bus.read_u8(1, TORQUE_ENABLE.address).expect("read").data, 1);
}

#[test]
fn overheating_shows_as_the_alert_and_its_bit() {
    let sim = simbus::spawn(winches(1), 1_000_000).expect("pty");
    let mut bus = open(&sim, 1_000_000);
    bus.write_u8(1, TORQUE_ENABLE.address, 1).expect("torque on");
    sim.with_servo(1, |s| s.inject_overheating(5_000.0));
    let start = Instant::now();
    let r = loop {
        let r = bus.read_u8(1, HARDWARE_ERROR_STATUS.address).expect("read");
        if r.alert {
            break r;
        }
        assert!(start.elapsed() < Duration::from_secs(10), "no overheating");
        sleep(Duration::from_millis(10));
    };
    assert_eq!(r.data, hardware_error::OVERHEATING);
    assert!(bus.read_u8(1, PRESENT_TEMPERATURE.address).expect("read").data > 80, "above the limit of 80 C");
    assert_eq!(bus.read_u8(1, TORQUE_ENABLE.address).expect("read").data, 0, "Shutdown has bit 2");
}

#[test]
fn the_bus_watchdog_stops_a_servo_when_the_bus_goes_quiet() {
    let sim = simbus::spawn(winches(1), 1_000_000).expect("pty");
    let mut bus = open(&sim, 1_000_000);
    bus.write_u32(1, PROFILE_VELOCITY.address, 60).expect("profile");
    bus.write_u8(1, TORQUE_ENABLE.address, 1).expect("torque on");
    // 5 x 20 ms.
    bus.write_u8(1, BUS_WATCHDOG.address, 5).expect("watchdog");
    bus.write_u32(1, GOAL_POSITION.address, 1_000_000).expect("a long move");
    // Fed every 40 ms it keeps going.
    for _ in 0..5 {
        sleep(Duration::from_millis(40));
        assert_eq!(bus.read_u8(1, BUS_WATCHDOG.address).expect("read").data, 5);
    }
    sleep(Duration::from_millis(400));
    assert_eq!(bus.read_u8(1, BUS_WATCHDOG.address).expect("read").data, 0xFF, "-1: bus watchdog error");
    let here = bus.read_u32(1, PRESENT_POSITION.address).expect("read").data;
    sleep(Duration::from_millis(100));
    assert_eq!(bus.read_u32(1, PRESENT_POSITION.address).expect("read").data, here, "stopped");
    assert_eq!(bus.read_u32(1, GOAL_POSITION.address).expect("read").data, here);
    // Goals are read-only until it is written 0: data range error (0x04).
    let e = bus.write_u32(1, GOAL_POSITION.address, 0).expect_err("locked");
    assert_eq!(motor_error(&e), Some(0x04));
    bus.write_u8(1, BUS_WATCHDOG.address, 0).expect("clear");
    bus.write_u32(1, GOAL_POSITION.address, 0).expect("a goal again");
}

#[test]
fn a_silent_servo_times_out_and_a_corrupted_status_fails_its_crc() {
    let sim = simbus::spawn(winches(3), 1_000_000).expect("pty");
    let mut bus = open(&sim, 1_000_000);
    sim.with_servo(2, |s| s.set_silent(true));
    let start = Instant::now();
    match bus.ping(2) {
        Err(TransferError::ReadError(ReadError::Io(e))) => assert_eq!(e.kind(), std::io::ErrorKind::TimedOut),
        other => panic!("{other:?}"),
    }
    // dynamixel2 waits the status's wire time and 34 ms.
    assert!(start.elapsed() >= Duration::from_millis(30));
    // In a sync read the others still answer; the silent one is missing.
    let mut got = Vec::new();
    bus.sync_read_cb(&[1, 2, 3], PRESENT_POSITION.address, 4, |r| got.push(r.map(|r| r.motor_id).ok()))
        .expect("sync read");
    assert_eq!(got[0], Some(1));
    assert!(got.iter().filter(|r| r.is_some()).count() < 3, "{got:?}");
    sim.with_servo(2, |s| s.restore());
    assert!(bus.ping(2).is_ok());
    // The next status from servo 3 has a byte flipped after its CRC.
    sim.with_servo(3, |s| s.corrupt_next(1));
    match bus.read_u32(3, PRESENT_POSITION.address) {
        Err(TransferError::ReadError(ReadError::InvalidMessage(dynamixel2::InvalidMessage::InvalidChecksum(_)))) => {}
        other => panic!("{other:?}"),
    }
    assert!(bus.read_u32(3, PRESENT_POSITION.address).is_ok(), "only the one");
}

/// The return delay time shows in the round trip: the shortest of many
/// pings is longer by about 500 us with the factory's 250 than with 0.
#[test]
fn the_return_delay_shows_in_the_round_trip() {
    let mut servos = winches(2);
    servos[1].table_mut().set(RETURN_DELAY_TIME, 0);
    let sim = simbus::spawn(servos, 1_000_000).expect("pty");
    let mut bus = open(&sim, 1_000_000);
    let fastest = |bus: &mut Bus<Vec<u8>, Vec<u8>>, id: u8| {
        (0..40)
            .map(|_| {
                let start = Instant::now();
                bus.ping(id).expect("ping");
                start.elapsed()
            })
            .min()
            .unwrap_or_default()
    };
    let (slow, quick) = (fastest(&mut bus, 1), fastest(&mut bus, 2));
    // Ping: 10 bytes in, 14 out, 24 us at 1 Mbps, whatever the delay.
    assert!(slow >= Duration::from_micros(524), "{slow:?}");
    assert!(quick >= Duration::from_micros(24), "{quick:?}");
    let extra = slow.saturating_sub(quick);
    assert!(extra > Duration::from_micros(350) && extra < Duration::from_millis(3), "{slow:?} - {quick:?}");
}

/// Fast sync read (0x8A) of 20 servos: one status packet, id 0xFE, whose CRC
/// dynamixel2 checks over the whole packet, with every servo's slot.
#[test]
fn fast_sync_read_of_twenty_servos_is_one_status_packet() {
    let ids: Vec<u8> = (1..=20).collect();
    let mut servos = winches(20);
    for (i, s) in servos.iter_mut().enumerate() {
        s.set_position(100.0 * i as f64 + 7.0);
    }
    let sim = simbus::spawn(servos, 4_000_000).expect("pty");
    let port = SerialPort::open(sim.path(), 4_000_000).expect("serial2 at 4 Mbps on a pty");
    let mut bus = Bus::with_buffers(port, vec![0u8; 1024], vec![0u8; 1024]).expect("bus");
    let length = usize::from(BLOCK_LEN);
    let fast_read = |bus: &mut Bus<Vec<u8>, Vec<u8>>| {
        bus.write_instruction(BROADCAST, instruction::FAST_SYNC_READ, 4 + ids.len(), |p| {
            p[..2].copy_from_slice(&BLOCK.to_le_bytes());
            p[2..4].copy_from_slice(&BLOCK_LEN.to_le_bytes());
            p[4..].copy_from_slice(&ids);
        })
        .expect("request");
        // What dynamixel2 calls parameters: after the first error byte,
        // before the last CRC: N (L + 4) - 3 bytes.
        let expected = (ids.len() * (length + 4)) as u16;
        bus.read_status_response(expected).map(|status| {
            assert_eq!(status.packet_id(), BROADCAST);
            assert_eq!(status.error(), 0);
            status.parameters().to_vec()
        })
    };
    let params = fast_read(&mut bus).expect("one status packet with a good CRC");
    assert_eq!(params.len(), ids.len() * (length + 4) - 3);
    // Slot i (after the first): error, id, data, CRC; the first lost its
    // error byte to the packet's error field.
    for (i, &id) in ids.iter().enumerate() {
        let at = if i == 0 { 0 } else { i * (length + 4) - 1 };
        let (id_at, data_at) = if i == 0 { (at, at + 1) } else { (at + 1, at + 2) };
        if i > 0 {
            assert_eq!(params[at], 0, "slot {i}'s error");
        }
        assert_eq!(params[id_at], id, "slot {i}");
        let s = state(&params[data_at..data_at + length]);
        assert_eq!(s.position, 100 * i as i32 + 7, "servo {id}");
    }
    // A servo that does not answer its turn cuts the packet short: the
    // master waits for the rest, and times out.
    sim.with_servo(11, |s| s.set_silent(true));
    match fast_read(&mut bus) {
        Err(ReadError::Io(e)) => assert_eq!(e.kind(), std::io::ErrorKind::TimedOut),
        other => panic!("{other:?}"),
    }
    sim.with_servo(11, |s| s.restore());
    assert!(fast_read(&mut bus).is_ok());
    // A corrupted slot fails the whole packet's CRC.
    sim.with_servo(5, |s| s.corrupt_next(1));
    match fast_read(&mut bus) {
        Err(ReadError::InvalidMessage(dynamixel2::InvalidMessage::InvalidChecksum(_))) => {}
        other => panic!("{other:?}"),
    }
    assert!(sim.seen().statuses >= 20 * 3);
}

/// dynamixel2 0.9.1 does not take out the stuffed FD when a third FF comes
/// before FF FF FD (its unstuffing state machine starts again at the third
/// FF instead of keeping two): a servo's status with, say, a negative
/// current before a velocity whose low byte is FD reads one byte too long.
/// The sim stuffs as the manual says ("when the pattern FF FF FD appears,
/// add FD"), as a servo does; this test keeps the crate's behaviour in
/// sight, for the pack's backend to work around (read blocks that cannot
/// hold the pattern, or check the lengths) until the crate is fixed.
#[test]
fn dynamixel2_0_9_1_leaves_a_stuffed_byte_after_three_ff() {
    use tendon::dynamixel::packet::{Decoder, Packet};
    use tendon::dynamixel::table::{GOAL_CURRENT, GOAL_VELOCITY};
    let sim = simbus::spawn(winches(1), 1_000_000).expect("pty");
    // Goal Current -1 (FF FF), Goal Velocity 0xFDFF (FF FD 00 00).
    sim.with_servo(1, |s| {
        s.table_mut().set(GOAL_CURRENT, 0xFFFF);
        s.table_mut().set(GOAL_VELOCITY, 0xFDFF);
    });
    let data = [0xFF, 0xFF, 0xFF, 0xFD, 0x00, 0x00];
    let wire = Packet::status(1, 0, &data).encode();
    assert_eq!(&wire[9..16], &[0xFF, 0xFF, 0xFF, 0xFD, 0xFD, 0x00, 0x00], "one FD stuffed");
    assert_eq!(Decoder::default().push(&wire), [Ok(Packet::status(1, 0, &data))], "and taken out by ours");
    let mut bus = open(&sim, 1_000_000);
    match bus.read(1, GOAL_CURRENT.address, 6) {
        Err(TransferError::ReadError(ReadError::InvalidMessage(
            dynamixel2::InvalidMessage::InvalidParameterCount(e),
        ))) => assert_eq!(e.actual, 7),
        other => panic!("dynamixel2 unstuffs this now? {other:?}"),
    }
}
