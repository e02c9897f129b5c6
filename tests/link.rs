//! The link end to end, in real time on loopback: the console's `Link` against
//! the mock pack over an in-process channel, UDP and a pseudo-terminal pair.

use std::time::Duration;
use tendon::link::protocol::{Command, Frame, MOTION_ENABLED, MOTORS, Message, PackState, Reply, Setpoint, Telemetry};
use tendon::link::transport::Link;
use tendon::mock::serve::{Impairments, PackWire, in_process, spawn};
use tendon::mock::{Pack, PackConfig};
use tendon::profile::Profile;
use tokio::net::UdpSocket;
use tokio::time::{Instant, MissedTickBehavior, interval};

/// These tests measure real time: one at a time, so that they do not share the
/// machine's two cores with each other.
static SERIAL: tokio::sync::Mutex<()> = tokio::sync::Mutex::const_new(());

fn pack() -> Pack {
    Pack::new(PackConfig::from_profile(&Profile::builtin().expect("valid")))
}

fn setpoint(positions: [i32; MOTORS]) -> Message {
    Message::Setpoint(Setpoint { time_us: 0, positions, spindle_rpm: 0, flags: MOTION_ENABLED })
}

/// Send a command and wait for its acknowledgement (telemetry in between is skipped).
async fn command(link: &mut Link, command: Command) -> Reply {
    let sequence = link.send(Message::command(command, 0)).await.expect("sent");
    let deadline = Instant::now() + Duration::from_secs(2);
    while Instant::now() < deadline {
        if let Ok(Some(Frame { message: Message::Ack { sequence: s, reply, .. }, .. })) =
            link.recv(Duration::from_millis(100)).await
            && s == sequence
        {
            return reply;
        }
    }
    panic!("no acknowledgement of {command:?}");
}

/// Send `goal` (if any) at 1 kHz until telemetry shows `done`, for at most
/// `within`; the telemetry that showed it. Waiting on a condition rather than a
/// clock: a loaded machine only makes it slower.
async fn drive_until(
    link: &mut Link,
    goal: Option<[i32; MOTORS]>,
    within: Duration,
    done: impl Fn(&Telemetry) -> bool,
) -> Telemetry {
    let deadline = Instant::now() + within;
    let mut tick = interval(Duration::from_millis(1));
    let mut last = None;
    while Instant::now() < deadline {
        tick.tick().await;
        if let Some(goal) = goal {
            link.send(setpoint(goal)).await.expect("sent");
        }
        while let Ok(Some(frame)) = link.recv(Duration::from_micros(200)).await {
            if let Message::Telemetry(t) = frame.message {
                if done(&t) {
                    return *t;
                }
                last = Some(*t);
            }
        }
    }
    panic!("not seen within {within:?}; the last telemetry: {last:?}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn in_process_the_pack_moves_as_told() {
    let _serial = SERIAL.lock().await;
    let (mut link, _pack) = in_process(pack(), Impairments::default());
    link.send(Message::Heartbeat { time_us: 0 }).await.expect("sent");
    assert_eq!(command(&mut link, Command::Enable).await, Reply::Accepted);
    let mut goal = [0; MOTORS];
    goal[2] = 1500;
    let t =
        drive_until(&mut link, Some(goal), Duration::from_secs(5), |t| (t.motors[2].position - 1500).abs() <= 3).await;
    assert_eq!(t.state, PackState::Armed);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn udp_ten_thousand_setpoints_at_1_khz_arrive_in_order_with_only_the_injected_loss() {
    let _serial = SERIAL.lock().await;
    let socket = UdpSocket::bind("127.0.0.1:0").await.expect("bind");
    let address = socket.local_addr().expect("address");
    let impairments = Impairments { drop: 0.05, seed: 7, ..Impairments::default() };
    let running = spawn(pack(), PackWire::Udp(socket), impairments);
    let mut link = Link::open(&format!("udp://{address}").parse().expect("address")).await.expect("open");
    link.send(Message::Heartbeat { time_us: 0 }).await.expect("sent");
    // Commands may be lost to the injected 5%: retry until acknowledged.
    let mut armed = false;
    for _ in 0..20 {
        let seq = link.send(Message::command(Command::Enable, 0)).await.expect("sent");
        let deadline = Instant::now() + Duration::from_millis(100);
        while Instant::now() < deadline && !armed {
            if let Ok(Some(Frame { message: Message::Ack { sequence, .. }, .. })) =
                link.recv(Duration::from_millis(20)).await
            {
                armed = sequence == seq;
            }
        }
        if armed {
            break;
        }
    }
    assert!(armed, "the pack never acknowledged enable");
    let before = running.pack.lock().expect("pack").stats.received;
    let dropped_before = running.counts.lock().expect("counts").dropped_in;
    let mut tick = interval(Duration::from_millis(1));
    tick.set_missed_tick_behavior(MissedTickBehavior::Burst);
    let mut positions = [0; MOTORS];
    let mut highest_applied = 0;
    let mut last_sent = 0;
    for k in 0..10_000 {
        tick.tick().await;
        positions[0] = k % 500;
        last_sent = link.send(setpoint(positions)).await.expect("sent");
        // Drain telemetry as it comes, checking the applied sequence never goes back.
        while let Ok(Some(frame)) = link.recv(Duration::ZERO).await {
            if let Message::Telemetry(t) = frame.message {
                assert!(t.last_setpoint >= highest_applied, "applied {} after {highest_applied}", t.last_setpoint);
                highest_applied = t.last_setpoint;
            }
        }
    }
    // Read what is on its way, then compare at once: the pack goes on sending, so
    // the two counts may differ by the last millisecond's frames.
    tokio::time::sleep(Duration::from_millis(20)).await;
    while let Ok(Some(_)) = link.recv(Duration::ZERO).await {}
    let counts = *running.counts.lock().expect("counts");
    let p = running.pack.lock().expect("pack");
    let taken = p.stats.received - before;
    let lost = counts.dropped_in - dropped_before;
    assert_eq!(taken + lost, 10_000, "taken {taken}, injected loss {lost}");
    assert!((300..=700).contains(&lost), "5% of 10,000 is about 500, got {lost}");
    assert_eq!(p.stats.stale, 0, "reordered or repeated frames");
    assert_eq!(p.stats.error_total(), 0);
    assert!(highest_applied <= last_sent);
    assert_eq!(p.state, PackState::Armed);
    // Each end sees the other's loss in the gaps of its sequence numbers (all but
    // a loss before the first frame taken or after the last: a few at most).
    assert!(
        p.stats.lost.abs_diff(counts.dropped_in) <= 3,
        "pack saw {} lost, {} dropped",
        p.stats.lost,
        counts.dropped_in
    );
    assert!(
        link.stats.lost.abs_diff(counts.dropped_out) <= 3,
        "console saw {} lost, {} dropped",
        link.stats.lost,
        counts.dropped_out
    );
    let rtt = link.stats.round_trip_mean.expect("a round-trip time");
    assert!(rtt > 0.0 && rtt < 0.5, "round trip {rtt} s on loopback");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn udp_watchdog_stops_the_pack_within_100_ms_of_silence() {
    let _serial = SERIAL.lock().await;
    let socket = UdpSocket::bind("127.0.0.1:0").await.expect("bind");
    let address = socket.local_addr().expect("address");
    let running = spawn(pack(), PackWire::Udp(socket), Impairments::default());
    let mut link = Link::open(&format!("udp://{address}").parse().expect("address")).await.expect("open");
    link.send(Message::Heartbeat { time_us: 0 }).await.expect("sent");
    assert_eq!(command(&mut link, Command::Enable).await, Reply::Accepted);
    let mut goal = [0; MOTORS];
    goal[0] = 5000;
    let mut tick = interval(Duration::from_millis(1));
    for _ in 0..200 {
        tick.tick().await;
        link.send(setpoint(goal)).await.expect("sent");
    }
    let silent = Instant::now();
    // Watch the pack itself: the moment it leaves Armed.
    let stopped_after = loop {
        tokio::time::sleep(Duration::from_millis(1)).await;
        if running.pack.lock().expect("pack").state != PackState::Armed {
            break silent.elapsed();
        }
        assert!(silent.elapsed() < Duration::from_secs(1), "the watchdog never fired");
    };
    let ms = stopped_after.as_secs_f64() * 1000.0;
    assert!((80.0..=120.0).contains(&ms), "stopped {ms:.1} ms after the last setpoint");
    // It ends in fault (every motor at rest, its watchdog bit set) and does not
    // move again until re-enabled.
    let t = drive_until(&mut link, None, Duration::from_secs(2), |t| t.state == PackState::Fault).await;
    assert!(t.motors.iter().all(|m| m.errors & tendon::link::protocol::errors::WATCHDOG != 0));
    assert_eq!(command(&mut link, Command::Enable).await, Reply::NotInThisState);
}

#[cfg(unix)]
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn serial_over_a_pseudo_terminal_pair() {
    let _serial = SERIAL.lock().await;
    let (console_end, pack_end) = tokio_serial::SerialStream::pair().expect("pty pair");
    let _running = spawn(pack(), PackWire::Serial(pack_end), Impairments::default());
    let mut link = Link::serial(console_end);
    link.send(Message::Heartbeat { time_us: 0 }).await.expect("sent");
    assert_eq!(command(&mut link, Command::Enable).await, Reply::Accepted);
    let mut goal = [0; MOTORS];
    goal[5] = -800;
    let t =
        drive_until(&mut link, Some(goal), Duration::from_secs(5), |t| (t.motors[5].position + 800).abs() <= 3).await;
    assert_eq!(t.state, PackState::Armed);
    assert_eq!(link.stats.error_total(), 0, "{:?}", link.stats);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_mock_pack_runs_as_its_own_process() {
    use std::io::BufRead;
    let _serial = SERIAL.lock().await;
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_tendon"))
        .args(["mock", "--udp", "127.0.0.1:0"])
        .stdout(std::process::Stdio::piped())
        .spawn()
        .expect("tendon mock starts");
    let mut first = String::new();
    let stdout = child.stdout.take().expect("stdout");
    // Kept open for the test's length: the pack's further lines have somewhere to go.
    let mut lines = std::io::BufReader::new(stdout);
    lines.read_line(&mut first).expect("it says where it listens");
    let address = first.trim().rsplit(' ').next().expect("an address").to_string();
    assert!(address.starts_with("udp://127.0.0.1:"), "{first}");
    let mut link = Link::open(&address.parse().expect("address")).await.expect("open");
    link.send(Message::Heartbeat { time_us: 0 }).await.expect("sent");
    let reply = command(&mut link, Command::Enable).await;
    let mut goal = [0; MOTORS];
    goal[1] = 700;
    let t =
        drive_until(&mut link, Some(goal), Duration::from_secs(5), |t| (t.motors[1].position - 700).abs() <= 3).await;
    let still_running = child.try_wait().expect("status").is_none();
    let _ = child.kill();
    let _ = child.wait();
    drop(lines);
    assert!(still_running, "the mock pack exited early");
    assert_eq!(reply, Reply::Accepted);
    assert_eq!(t.state, PackState::Armed);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn injected_delay_shows_in_the_round_trip() {
    let _serial = SERIAL.lock().await;
    let impairments = Impairments { delay: Duration::from_millis(20), ..Impairments::default() };
    let (mut link, _pack) = in_process(pack(), impairments);
    link.send(Message::Heartbeat { time_us: 0 }).await.expect("sent");
    assert_eq!(command(&mut link, Command::Enable).await, Reply::Accepted);
    let mut tick = interval(Duration::from_millis(1));
    for _ in 0..300 {
        tick.tick().await;
        link.send(setpoint([0; MOTORS])).await.expect("sent");
        while let Ok(Some(_)) = link.recv(Duration::ZERO).await {}
    }
    // 20 ms each way: never less than 40 ms (a busy machine may add more).
    let rtt = link.stats.round_trip_mean.expect("a round-trip time");
    assert!((0.039..1.0).contains(&rtt), "round trip {rtt} s with 20 ms each way");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn connect_mock_starts_an_in_process_pack() {
    let _serial = SERIAL.lock().await;
    let profile = Profile::builtin().expect("valid");
    let (mut link, running) =
        tendon::mock::serve::connect(&"mock".parse().expect("address"), &profile).await.expect("connect");
    assert!(running.is_some());
    link.send(Message::Heartbeat { time_us: 0 }).await.expect("sent");
    assert_eq!(command(&mut link, Command::Enable).await, Reply::Accepted);
    let refused =
        tendon::mock::serve::connect(&"serial:/nonexistent/tty@9600".parse().expect("address"), &profile).await;
    assert!(refused.err().is_some_and(|e| e.to_string().contains("cannot open serial:/nonexistent/tty@9600")));
}

#[cfg(unix)]
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn serial_frames_split_across_reads_and_two_in_one_read_over_a_pty() {
    use tendon::link::framing::encode_serial;
    use tendon::link::protocol::MotorReport;
    use tokio::io::AsyncWriteExt;
    let _serial = SERIAL.lock().await;
    let (console_end, mut pack_end) = tokio_serial::SerialStream::pair().expect("pty pair");
    let mut link = Link::serial(console_end);
    let telemetry = |sequence: u32, position: i32| {
        let mut motors = [MotorReport::default(); MOTORS];
        motors[0].position = position;
        Frame {
            sequence,
            message: Message::Telemetry(Box::new(Telemetry {
                time_us: 0,
                last_setpoint: 0,
                state: PackState::Idle,
                spindle_rpm: 0,
                motors,
            })),
        }
    };
    let mut first = Vec::new();
    encode_serial(&telemetry(1, 11), &mut first);
    let mut two = Vec::new();
    encode_serial(&telemetry(2, 22), &mut two);
    encode_serial(&telemetry(3, 33), &mut two);
    // Half a frame, a pause long enough for the reader to take it, the rest; then two at once.
    let (head, tail) = first.split_at(first.len() / 2);
    pack_end.write_all(head).await.expect("write");
    pack_end.flush().await.expect("flush");
    tokio::time::sleep(Duration::from_millis(30)).await;
    pack_end.write_all(tail).await.expect("write");
    pack_end.write_all(&two).await.expect("write");
    pack_end.flush().await.expect("flush");
    let mut positions = Vec::new();
    while positions.len() < 3 {
        match link.recv(Duration::from_secs(2)).await.expect("link") {
            Some(Frame { message: Message::Telemetry(t), .. }) => positions.push(t.motors[0].position),
            other => panic!("expected telemetry, got {other:?}"),
        }
    }
    assert_eq!(positions, [11, 22, 33]);
    assert_eq!(link.stats.error_total(), 0);
}

/// A pack restarted mid-session numbers its frames from 1 again. Within the
/// resync gap those are refused as stale (they may be replays); after a silence
/// longer than the gap (the console's link timeout, 250 ms by default) the next
/// valid frame is taken and the filter restarts from it (docs/protocol.md,
/// "Sequence numbers").
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_restarted_pack_is_heard_again_after_the_resync_gap() {
    use tendon::link::protocol::encode;
    use tendon::link::transport::Channel;
    let _serial = SERIAL.lock().await;
    let (console_end, pack_end) = Channel::pair();
    let mut link = Link::channel(console_end);
    let send = |pack: &mut Pack| {
        let mut bytes = Vec::new();
        encode(&pack.telemetry(), &mut bytes);
        pack_end.tx.send(bytes).expect("the link's end is open");
    };
    let take = async |link: &mut Link| link.recv(Duration::from_millis(50)).await.expect("link open");

    let mut first = pack();
    for _ in 0..300 {
        send(&mut first);
    }
    for expected in 1..=300 {
        assert_eq!(take(&mut link).await.map(|f| f.sequence), Some(expected));
    }

    // The pack reboots: its frames start at 1, below the 300 already taken.
    let mut rebooted = pack();
    for _ in 0..5 {
        send(&mut rebooted);
    }
    assert!(take(&mut link).await.is_none(), "taken within the gap");
    assert_eq!(link.stats.stale, 5);
    assert_eq!(link.stats.resyncs, 0);

    // Silent for longer than the default gap of 250 ms.
    tokio::time::sleep(Duration::from_millis(300)).await;
    send(&mut rebooted);
    send(&mut rebooted);
    assert_eq!(take(&mut link).await.map(|f| f.sequence), Some(6));
    assert_eq!(take(&mut link).await.map(|f| f.sequence), Some(7));
    assert_eq!(link.stats.resyncs, 1);
    assert_eq!(link.stats.stale, 5);

    // From then on the filter works from the new sequence: a replay of an old
    // frame of the rebooted pack, within the gap, is refused.
    let mut bytes = Vec::new();
    encode(&Frame { sequence: 3, ..rebooted.telemetry() }, &mut bytes);
    pack_end.tx.send(bytes).expect("open");
    assert!(take(&mut link).await.is_none(), "a replay taken after the resync");
    assert_eq!(link.stats.stale, 6);
    assert_eq!(link.stats.resyncs, 1);
}

/// The gap is the console's to set (it uses its link timeout). A plain outage of
/// the same pack, whose sequence carries on, is no resync: its loss is counted.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_resync_gap_is_settable_and_an_outage_is_not_a_resync() {
    use tendon::link::protocol::encode;
    use tendon::link::transport::Channel;
    let _serial = SERIAL.lock().await;
    let (console_end, pack_end) = Channel::pair();
    let mut link = Link::channel(console_end);
    link.set_resync_after(Duration::from_millis(100));
    let send_as = |frame: Frame| {
        let mut bytes = Vec::new();
        encode(&frame, &mut bytes);
        pack_end.tx.send(bytes).expect("open");
    };
    let mut p = pack();
    let telemetry = p.telemetry();
    let at = |sequence: u32| Frame { sequence, ..telemetry.clone() };
    let take = async |link: &mut Link| link.recv(Duration::from_millis(20)).await.expect("link open");

    send_as(at(100));
    assert_eq!(take(&mut link).await.map(|f| f.sequence), Some(100));
    tokio::time::sleep(Duration::from_millis(150)).await;
    // The same pack after an outage: newer, taken, its gap counted as lost.
    send_as(at(110));
    assert_eq!(take(&mut link).await.map(|f| f.sequence), Some(110));
    assert_eq!((link.stats.lost, link.stats.resyncs), (9, 0));
    // Within the gap, an old frame is stale.
    send_as(at(2));
    assert!(take(&mut link).await.is_none());
    tokio::time::sleep(Duration::from_millis(150)).await;
    // After the (shorter) gap it starts the sequence afresh.
    send_as(at(2));
    assert_eq!(take(&mut link).await.map(|f| f.sequence), Some(2));
    assert_eq!((link.stats.stale, link.stats.resyncs), (1, 1));
}
