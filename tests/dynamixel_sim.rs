//! The simulated DYNAMIXEL bus driven as real servos by an independent
//! master, the `dynamixel2` crate, through the pty the bus opens. Expected
//! values come from the X-series manual (units, factory values, error
//! numbers) and from kinematics; timings are checked as orderings or with
//! generous bounds, since the machine may be loaded.

use std::thread::sleep;
use std::time::{Duration, Instant};

use dynamixel2::instructions::{Ping, SyncWriteData};
use dynamixel2::serial2::SerialPort;
use dynamixel2::{Bus, ReadError, Response, TransferError};
use tendon::dynamixel::packet::{BROADCAST, instruction};
use tendon::dynamixel::sim::SimServo;
use tendon::dynamixel::simbus::{self, SimBus};
use tendon::dynamixel::table::{
    BUS_WATCHDOG, GOAL_POSITION, HARDWARE_ERROR_STATUS, MOVING, OPERATING_MODE, PRESENT_CURRENT, PRESENT_POSITION,
    PRESENT_TEMPERATURE, PRESENT_VELOCITY, PROFILE_ACCELERATION, PROFILE_VELOCITY, RETURN_DELAY_TIME, TORQUE_ENABLE,
    hardware_error,
};

const XM430_W350: u16 = 1020;

/// One simulated bus at a time: dynamixel2 waits 34 ms for a status, and
/// ten buses and their masters on a loaded 2-core machine can starve one
/// for that long.
fn one_at_a_time() -> std::sync::MutexGuard<'static, ()> {
    static ONE: std::sync::Mutex<()> = std::sync::Mutex::new(());
    ONE.lock().unwrap_or_else(|poisoned| poisoned.into_inner())
}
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

fn open(sim: &SimBus, baud: u32) -> Master {
    Master { bus: Bus::open(sim.path(), baud).expect("dynamixel2 opens the pty") }
}

/// How long the tests wait for a status. dynamixel2's own calls wait the
/// status's wire time and 34 ms, which a loaded machine's scheduler can
/// take from the bus thread and the master between them; the tests go
/// through the crate's `write_instruction` and `read_status_response_deadline`
/// (its framing, CRC, unstuffing and error checks) with more patience.
const PATIENCE: Duration = Duration::from_millis(500);

/// dynamixel2's `Bus`, its single-servo calls with `PATIENCE`.
struct Master {
    bus: Bus<Vec<u8>, Vec<u8>>,
}

impl std::ops::Deref for Master {
    type Target = Bus<Vec<u8>, Vec<u8>>;
    fn deref(&self) -> &Self::Target {
        &self.bus
    }
}

impl std::ops::DerefMut for Master {
    fn deref_mut(&mut self) -> &mut Self::Target {
        &mut self.bus
    }
}

impl Master {
    fn status(&mut self) -> Result<Response<Vec<u8>>, ReadError> {
        let s = self.bus.read_status_response_deadline(Instant::now() + PATIENCE)?;
        Ok(Response { motor_id: s.packet_id(), alert: s.alert(), data: s.parameters().to_vec() })
    }

    fn transfer(&mut self, id: u8, instruction: u8, params: &[u8]) -> Result<Response<Vec<u8>>, TransferError> {
        self.bus
            .write_instruction(id, instruction, params.len(), |b| b.copy_from_slice(params))
            .map_err(TransferError::WriteError)?;
        let r = self.status().map_err(TransferError::ReadError)?;
        assert_eq!(r.motor_id, id, "the status of the servo asked");
        Ok(r)
    }

    fn ping(&mut self, id: u8) -> Result<Response<Ping>, TransferError> {
        let r = self.transfer(id, instruction::PING, &[])?;
        assert_eq!(r.data.len(), 3);
        let data = Ping { model: u16::from_le_bytes([r.data[0], r.data[1]]), firmware: r.data[2] };
        Ok(Response { motor_id: r.motor_id, alert: r.alert, data })
    }

    fn read(&mut self, id: u8, address: u16, count: u16) -> Result<Response<Vec<u8>>, TransferError> {
        let [a, b] = address.to_le_bytes();
        let [c, d] = count.to_le_bytes();
        let r = self.transfer(id, instruction::READ, &[a, b, c, d])?;
        assert_eq!(r.data.len(), usize::from(count));
        Ok(r)
    }

    fn read_u8(&mut self, id: u8, address: u16) -> Result<Response<u8>, TransferError> {
        let r = self.read(id, address, 1)?;
        Ok(Response { motor_id: r.motor_id, alert: r.alert, data: r.data[0] })
    }

    fn read_u32(&mut self, id: u8, address: u16) -> Result<Response<u32>, TransferError> {
        let r = self.read(id, address, 4)?;
        let data = u32::from_le_bytes([r.data[0], r.data[1], r.data[2], r.data[3]]);
        Ok(Response { motor_id: r.motor_id, alert: r.alert, data })
    }

    fn write(&mut self, id: u8, address: u16, data: &[u8]) -> Result<Response<()>, TransferError> {
        let mut params = address.to_le_bytes().to_vec();
        params.extend_from_slice(data);
        let r = self.transfer(id, instruction::WRITE, &params)?;
        Ok(Response { motor_id: r.motor_id, alert: r.alert, data: () })
    }

    fn write_u8(&mut self, id: u8, address: u16, value: u8) -> Result<Response<()>, TransferError> {
        self.write(id, address, &[value])
    }

    fn write_u32(&mut self, id: u8, address: u16, value: u32) -> Result<Response<()>, TransferError> {
        self.write(id, address, &value.to_le_bytes())
    }

    fn reboot(&mut self, id: u8) -> Result<Response<()>, TransferError> {
        let r = self.transfer(id, instruction::REBOOT, &[])?;
        Ok(Response { motor_id: r.motor_id, alert: r.alert, data: () })
    }

    /// Sync read: a status for each id, as they come.
    fn sync_read(&mut self, ids: &[u8], address: u16, count: u16) -> Vec<Result<Response<Vec<u8>>, ReadError>> {
        let mut params = address.to_le_bytes().to_vec();
        params.extend_from_slice(&count.to_le_bytes());
        params.extend_from_slice(ids);
        self.bus.write_instruction(BROADCAST, 0x82, params.len(), |b| b.copy_from_slice(&params)).expect("request");
        ids.iter().map(|_| self.status()).collect()
    }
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
    let _one = one_at_a_time();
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
    let _one = one_at_a_time();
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
        let read: Vec<_> = bus
            .sync_read(&ids, BLOCK, BLOCK_LEN)
            .into_iter()
            .map(|r| r.map(|r| (r.motor_id, r.data)).expect("every servo answers"))
            .collect();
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
    // (Sampled every few ms, the triangle's peak may fall between samples:
    // only its bound is checked.)
    let peak = (a * f64::from(distances[3])).sqrt() / 4096.0 * 60.0 / 0.229;
    assert!(f64::from(fastest[3]) <= peak + 1.0 && fastest[3] > 0, "{} vs {peak}", fastest[3]);
}

#[test]
fn current_and_temperature_come_from_the_load() {
    let _one = one_at_a_time();
    let sim = simbus::spawn(winches(2), 1_000_000).expect("pty");
    let mut bus = open(&sim, 1_000_000);
    bus.write_u8(1, TORQUE_ENABLE.address, 1).expect("torque");
    // 538 mA of cable tension: 200 units of about 2.69 mA.
    sim.with_servo(1, |s| s.set_load_ma(538.0));
    sleep(Duration::from_millis(20));
    let read: Vec<Vec<u8>> =
        bus.sync_read(&[1, 2], BLOCK, BLOCK_LEN).into_iter().map(|r| r.expect("sync read").data).collect();
    assert_eq!(state(&read[0]).current, 200);
    assert_eq!(state(&read[1]).current, 0, "torque off draws nothing");
    assert_eq!(state(&read[1]).temperature, 25);
}

#[test]
fn torque_locks_the_eeprom_and_reboot_clears_a_hardware_error() {
    let _one = one_at_a_time();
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
    let _one = one_at_a_time();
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
    // Past the limit of 80 C; Present Temperature holds whole degrees
    // (rounded), so a winding at 80.3 C reads 80.
    let t = bus.read_u8(1, PRESENT_TEMPERATURE.address).expect("read").data;
    assert!(t >= 80, "{t} C: not at the limit of 80 C");
    assert_eq!(bus.read_u8(1, TORQUE_ENABLE.address).expect("read").data, 0, "Shutdown has bit 2");
}

#[test]
fn the_bus_watchdog_stops_a_servo_when_the_bus_goes_quiet() {
    let _one = one_at_a_time();
    let sim = simbus::spawn(winches(1), 1_000_000).expect("pty");
    let mut bus = open(&sim, 1_000_000);
    bus.write_u32(1, PROFILE_VELOCITY.address, 60).expect("profile");
    bus.write_u8(1, TORQUE_ENABLE.address, 1).expect("torque on");
    // 25 x 20 ms: long enough that a loaded machine's stalls do not trip it.
    bus.write_u8(1, BUS_WATCHDOG.address, 25).expect("watchdog");
    bus.write_u32(1, GOAL_POSITION.address, 1_000_000).expect("a long move");
    // Fed every 40 ms it keeps going.
    for _ in 0..10 {
        sleep(Duration::from_millis(40));
        assert_eq!(bus.read_u8(1, BUS_WATCHDOG.address).expect("read").data, 25);
    }
    let moved = bus.read_u32(1, PRESENT_POSITION.address).expect("read").data;
    assert!(moved > 0);
    sleep(Duration::from_millis(1500));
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
    let _one = one_at_a_time();
    let sim = simbus::spawn(winches(3), 1_000_000).expect("pty");
    let mut bus = open(&sim, 1_000_000);
    sim.with_servo(2, |s| s.set_silent(true));
    let start = Instant::now();
    // dynamixel2's own ping, with its own timeout.
    match bus.bus.ping(2) {
        Err(TransferError::ReadError(ReadError::Io(e))) => assert_eq!(e.kind(), std::io::ErrorKind::TimedOut),
        other => panic!("{other:?}"),
    }
    // dynamixel2 waits the status's wire time and 34 ms.
    assert!(start.elapsed() >= Duration::from_millis(30));
    // In a sync read the others still answer; the silent one is missing.
    // In a sync read the others answer in turn: where servo 2's status
    // should be comes servo 3's, and then nothing.
    let got: Vec<Option<u8>> = bus
        .sync_read(&[1, 2, 3], PRESENT_POSITION.address, 4)
        .into_iter()
        .map(|r| r.ok().map(|r| r.motor_id))
        .collect();
    assert_eq!(got, [Some(1), Some(3), None]);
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

/// The return delay time shows in the round trip: every ping of the servo
/// with the factory's 250 (500 us) takes at least that and its 24 bytes'
/// wire time, and, pinged in turn with one set to 0, it is the slower.
#[test]
fn the_return_delay_shows_in_the_round_trip() {
    let _one = one_at_a_time();
    let mut servos = winches(2);
    servos[1].table_mut().set(RETURN_DELAY_TIME, 0);
    let sim = simbus::spawn(servos, 1_000_000).expect("pty");
    let mut bus = open(&sim, 1_000_000);
    let mut round_trip = |id: u8| {
        let start = Instant::now();
        bus.ping(id).expect("ping");
        start.elapsed()
    };
    let (mut slow, mut quick) = (Vec::new(), Vec::new());
    for _ in 0..60 {
        slow.push(round_trip(1));
        quick.push(round_trip(2));
    }
    slow.sort();
    quick.sort();
    // Ping: 10 bytes in, 14 out, 24 us at 1 Mbps.
    assert!(slow[0] >= Duration::from_micros(524), "{:?}", slow[0]);
    assert!(quick[0] >= Duration::from_micros(24), "{:?}", quick[0]);
    // The fastest of each: on a quiet machine some 0.6 and 0.1 ms, 0.5 ms
    // apart. On a machine so loaded that even the quick one never came back
    // within 1 ms the scheduler's delays (ms) hide the 0.5 ms: then the
    // bound above is all this checks.
    if quick[0] < Duration::from_millis(1) {
        assert!(slow[0] > quick[0] + Duration::from_micros(300), "{:?} and {:?}", slow[0], quick[0]);
    } else {
        eprintln!("a loaded machine: the fastest pings took {:?} and {:?}", slow[0], quick[0]);
    }
}

/// Fast sync read (0x8A) of 20 servos: one status packet, id 0xFE, whose CRC
/// dynamixel2 checks over the whole packet, with every servo's slot.
#[test]
fn fast_sync_read_of_twenty_servos_is_one_status_packet() {
    let _one = one_at_a_time();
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
        bus.read_status_response_deadline(Instant::now() + PATIENCE).map(|status| {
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
    let _one = one_at_a_time();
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
    let [a, b] = GOAL_CURRENT.address.to_le_bytes();
    let r = bus.transfer(1, instruction::READ, &[a, b, 6, 0]).expect("the status's CRC is good");
    assert_eq!(r.data, [0xFF, 0xFF, 0xFF, 0xFD, 0xFD, 0x00, 0x00], "dynamixel2 unstuffs this now?");
}
