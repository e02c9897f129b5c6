//! The link end to end, in real time on loopback: the console's `Link` against
//! the mock pack over an in-process channel, UDP and a pseudo-terminal pair.

use std::time::Duration;
use tendon::link::auth::Key;
use tendon::link::protocol::{Command, Frame, MOTION_ENABLED, MOTORS, Message, PackState, Reply, Setpoint, Telemetry};
use tendon::link::transport::Link;
use tendon::pack::serve::{Impairments, PackWire, in_process, spawn};
use tendon::pack::{Pack, PackConfig};
use tendon::profile::Profile;
use tokio::net::UdpSocket;
use tokio::time::{Instant, MissedTickBehavior, interval};

/// These tests measure real time: one at a time, so that they do not share the
/// machine's two cores with each other.
static SERIAL: tokio::sync::Mutex<()> = tokio::sync::Mutex::const_new(());

fn pack() -> Pack {
    Pack::new(PackConfig::from_profile(&Profile::builtin().expect("valid")))
}

/// A key both ends share, as `tendon keygen` makes them.
fn key() -> Key {
    Key::random().expect("system randomness")
}

/// Time enough for a welcome on a loaded machine (hellos go every 50 ms).
const CONNECT: Duration = Duration::from_secs(2);

fn setpoint(positions: [i32; MOTORS]) -> Message {
    Message::Setpoint(Setpoint { time_us: 0, positions, spindle_rpm: 0, flags: MOTION_ENABLED })
}

/// Send a command and wait for its acknowledgement (telemetry in between is skipped).
async fn command(link: &mut Link, command: Command) -> Reply {
    command_with(link, command, 0).await
}

/// Arm with the longest watchdog: a test whose own loop feeds the pack may
/// stall past the 100 ms default on a loaded machine, and a watchdog stop is
/// not what such a test is about (the watchdog has tests of its own).
async fn arm_patiently(link: &mut Link) -> Reply {
    assert_eq!(command_with(link, Command::SetWatchdog, 1000).await, Reply::Accepted);
    command(link, Command::Enable).await
}

async fn command_with(link: &mut Link, command: Command, argument: u16) -> Reply {
    let sequence = link.send(Message::command(command, argument)).await.expect("sent").expect("in a session");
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
    link.connect(CONNECT).await.expect("welcomed");
    assert_eq!(arm_patiently(&mut link).await, Reply::Accepted);
    let mut goal = [0; MOTORS];
    goal[2] = 1500;
    let t =
        drive_until(&mut link, Some(goal), Duration::from_secs(5), |t| (t.motors[2].position - 1500).abs() <= 3).await;
    assert_eq!(t.state, PackState::Armed);
}

/// In real time, however late the pack's loop wakes: its velocity field is
/// the positions' own slope, and its current is positive while the torque
/// drives towards increasing counts (docs/protocol.md, telemetry).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn in_real_time_velocity_is_the_positions_slope_and_current_has_the_torques_sign() {
    let _serial = SERIAL.lock().await;
    let (mut link, _pack) = in_process(pack(), Impairments::default());
    link.connect(CONNECT).await.expect("welcomed");
    assert_eq!(arm_patiently(&mut link).await, Reply::Accepted);
    let mut goal = [0; MOTORS];
    goal[0] = 10_000;
    let mut frames = Vec::new();
    let mut tick = interval(Duration::from_millis(1));
    let start = Instant::now();
    while start.elapsed() < Duration::from_millis(1500) {
        tick.tick().await;
        link.send(setpoint(goal)).await.expect("sent");
        while let Ok(Some(frame)) = link.recv(Duration::ZERO).await {
            if let Message::Telemetry(t) = frame.message {
                frames.push(*t);
            }
        }
    }
    // Motor 1 at 5215 counts/s reaches it after about 1.9 s: still cruising.
    // Only while armed: on a loaded machine this loop may miss the pack's
    // 100 ms watchdog, and a watchdog stop decelerates (the current turns).
    let cruise: Vec<_> = frames
        .windows(2)
        .filter(|w| w.iter().all(|t| t.state == PackState::Armed) && w[0].motors[0].velocity > 5000)
        .collect();
    assert!(cruise.len() > 200, "{} frames at cruise", cruise.len());
    let (first, last) = (cruise[0][0], cruise[cruise.len() - 1][1]);
    let slope =
        f64::from(last.motors[0].position - first.motors[0].position) / ((last.time_us - first.time_us) as f64 * 1e-6);
    let mean = cruise.iter().map(|w| f64::from(w[1].motors[0].velocity)).sum::<f64>() / cruise.len() as f64;
    assert!((mean / slope - 1.0).abs() < 0.02, "velocity field {mean:.0} against the positions' slope {slope:.0}");
    let positive = cruise.iter().filter(|w| w[1].motors[0].current_ma > 0).count();
    assert_eq!(positive, cruise.len(), "moving towards increasing counts against friction: current positive");
    assert!(cruise.iter().all(|w| w[1].motors[0].current_ma < 5000), "not saturated at cruise");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn udp_ten_thousand_setpoints_at_1_khz_arrive_in_order_with_only_the_injected_loss() {
    let _serial = SERIAL.lock().await;
    let socket = UdpSocket::bind("127.0.0.1:0").await.expect("bind");
    let address = socket.local_addr().expect("address");
    let impairments = Impairments { drop: 0.05, seed: 7, ..Impairments::default() };
    let key = key();
    let running = spawn(pack().with_key(&key), PackWire::Udp(socket), impairments);
    let mut link = Link::open(&format!("udp://{address}").parse().expect("address"), &key).await.expect("open");
    // Hellos and welcomes may be lost to the injected 5% too: connect retries.
    link.connect(CONNECT).await.expect("welcomed");
    // Commands may be lost: enable every 100 ms until acknowledged, feeding the
    // watchdog meanwhile (the pack may be armed and its acknowledgement lost).
    let (mut enables, mut armed) = (Vec::new(), false);
    let mut tick = interval(Duration::from_millis(1));
    for k in 0..2000 {
        if armed {
            break;
        }
        tick.tick().await;
        let message =
            if k % 100 == 0 { Message::command(Command::Enable, 0) } else { Message::Heartbeat { time_us: 0 } };
        let seq = link.send(message.clone()).await.expect("sent").expect("in a session");
        if matches!(message, Message::Command { .. }) {
            enables.push(seq);
        }
        while let Ok(Some(frame)) = link.recv(Duration::ZERO).await {
            if let Message::Ack { sequence, reply, .. } = frame.message {
                armed |= enables.contains(&sequence) && reply == Reply::Accepted;
            }
        }
    }
    assert!(armed, "the pack never acknowledged enable");
    // The last heartbeat may still be on its way: let it land before counting.
    tokio::time::sleep(Duration::from_millis(20)).await;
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
        last_sent = link.send(setpoint(positions)).await.expect("sent").expect("in a session");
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
    let key = key();
    let running = spawn(pack().with_key(&key), PackWire::Udp(socket), Impairments::default());
    let mut link = Link::open(&format!("udp://{address}").parse().expect("address"), &key).await.expect("open");
    link.connect(CONNECT).await.expect("welcomed");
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
    let key = key();
    let _running = spawn(pack().with_key(&key), PackWire::Serial(pack_end), Impairments::default());
    let mut link = Link::serial(console_end, &key);
    link.connect(CONNECT).await.expect("welcomed");
    assert_eq!(arm_patiently(&mut link).await, Reply::Accepted);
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
    // No --key: the all-zero key, allowed on this machine.
    let mut link = Link::open(&address.parse().expect("address"), &Key::unauthenticated()).await.expect("open");
    link.connect(CONNECT).await.expect("welcomed");
    let reply = arm_patiently(&mut link).await;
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
    // Why it stopped, if it did: the motors' error bits (a watchdog stop sets none).
    let errors: Vec<(usize, u16)> =
        t.motors.iter().enumerate().filter(|(_, m)| m.errors != 0).map(|(i, m)| (i + 1, m.errors)).collect();
    assert_eq!(t.state, PackState::Armed, "motor error bits {errors:?}; link {:?}", link.stats);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn injected_delay_shows_in_the_round_trip() {
    let _serial = SERIAL.lock().await;
    let impairments = Impairments { delay: Duration::from_millis(20), ..Impairments::default() };
    let (mut link, _pack) = in_process(pack(), impairments);
    link.connect(CONNECT).await.expect("welcomed");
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
    let key = key();
    let (mut link, running) =
        tendon::pack::serve::connect(&"mock".parse().expect("address"), &profile, &key).await.expect("connect");
    assert!(running.is_some());
    // Before the welcome nothing but a hello goes out: the message is not sent.
    assert_eq!(link.send(Message::Heartbeat { time_us: 0 }).await.expect("sent"), None);
    link.connect(CONNECT).await.expect("welcomed");
    assert!(link.session().is_some_and(|s| s != 0));
    // The in-process pack simulates the profile the console was given: its
    // welcome names the same limits.
    let limits = tendon::link::limits::Limits::from_profile(&profile).digest();
    assert_eq!(link.pack_limits(), Some(limits));
    assert_eq!(command(&mut link, Command::Enable).await, Reply::Accepted);
    let refused =
        tendon::pack::serve::connect(&"serial:/nonexistent/tty@9600".parse().expect("address"), &profile, &key).await;
    assert!(refused.err().is_some_and(|e| e.to_string().contains("cannot open serial:/nonexistent/tty@9600")));
}

#[cfg(unix)]
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn serial_frames_split_across_reads_and_two_in_one_read_over_a_pty() {
    use tendon::link::framing::{SerialDecoder, encode_serial};
    use tendon::link::protocol::MotorReport;
    use tendon::link::session::{Admitted, PackSession, PackView};
    use tendon::link::stats::LinkStats;
    use tokio::io::{AsyncReadExt, AsyncWriteExt};
    let _serial = SERIAL.lock().await;
    let key = key();
    let signer = tendon::link::auth::Signer::new(&key);
    let (console_end, mut pack_end) = tokio_serial::SerialStream::pair().expect("pty pair");
    let mut link = Link::serial(console_end, &key);

    // The handshake by hand: the console's first send is a hello instead...
    assert_eq!(link.send(Message::Heartbeat { time_us: 0 }).await.expect("sent"), None);
    let mut decoder = SerialDecoder::new();
    let mut heard = Vec::new();
    let mut chunk = [0u8; 512];
    while heard.is_empty() {
        let n = tokio::time::timeout(Duration::from_secs(2), pack_end.read(&mut chunk))
            .await
            .expect("the console's hello within 2 s")
            .expect("read");
        decoder.push(&chunk[..n], &signer, |f| heard.push(f));
    }
    let hello = heard.remove(0).expect("a valid frame");
    assert_eq!(hello.session, 0, "a hello is outside any session");
    // ...which a pack's session answers with a welcome echoing its nonce.
    let mut session = PackSession::default();
    let view = PackView { armed: false, quiet_after: 0.1, unauthenticated: false };
    let Ok(Admitted::Hello { nonce, session: offered, sequence }) =
        session.admit(hello, None, 0.0, view, &mut LinkStats::default())
    else {
        panic!("the hello was refused")
    };
    let limits = [7; 8];
    let mut welcome = Vec::new();
    let answer = Frame { session: offered, sequence, message: Message::Welcome { nonce, limits } };
    encode_serial(&answer, &signer, &mut welcome);
    pack_end.write_all(&welcome).await.expect("write");

    // The pack's next frames of the offered session (the console has it now).
    let mut sent = sequence;
    let mut telemetry = |position: i32| {
        let mut motors = [MotorReport::default(); MOTORS];
        motors[0].position = position;
        sent += 1;
        Frame {
            session: offered,
            sequence: sent,
            message: Message::Telemetry(Box::new(Telemetry {
                time_us: 0,
                last_setpoint: 0,
                state: PackState::Idle,
                flags: 0,
                spindle_rpm: 0,
                refused: 0,
                motors,
            })),
        }
    };
    let mut first = Vec::new();
    encode_serial(&telemetry(11), &signer, &mut first);
    let mut two = Vec::new();
    encode_serial(&telemetry(22), &signer, &mut two);
    encode_serial(&telemetry(33), &signer, &mut two);
    // Half a frame, a pause long enough for the reader to take it, the rest; then two at once.
    let (head, tail) = first.split_at(first.len() / 2);
    pack_end.write_all(head).await.expect("write");
    pack_end.flush().await.expect("flush");
    tokio::time::sleep(Duration::from_millis(30)).await;
    pack_end.write_all(tail).await.expect("write");
    pack_end.write_all(&two).await.expect("write");
    pack_end.flush().await.expect("flush");
    match link.recv(Duration::from_secs(2)).await.expect("link") {
        Some(Frame { message: Message::Welcome { limits: got, .. }, .. }) => assert_eq!(got, limits),
        other => panic!("expected the welcome, got {other:?}"),
    }
    assert_eq!(link.session(), Some(offered));
    assert_eq!(link.pack_limits(), Some(limits));
    let mut positions = Vec::new();
    while positions.len() < 3 {
        match link.recv(Duration::from_secs(2)).await.expect("link") {
            Some(Frame { message: Message::Telemetry(t), .. }) => positions.push(t.motors[0].position),
            other => panic!("expected telemetry, got {other:?}"),
        }
    }
    assert_eq!(positions, [11, 22, 33]);
    assert_eq!(link.stats.error_total(), 0);
    assert_eq!((link.stats.sessions, link.stats.lost), (1, 0));
}

/// A pack at the far end of an in-process channel, driven by hand: it takes
/// what the console sent when pumped, in real time (the console's clock), and
/// sends only what the test delivers. Rebooting it is replacing `pack`.
struct HandPack {
    pack: Pack,
    end: tendon::link::transport::Channel,
    start: Instant,
}

impl HandPack {
    fn now(&self) -> f64 {
        self.start.elapsed().as_secs_f64()
    }

    /// Take every frame the console has sent; send back the replies (welcomes,
    /// acknowledgements), which it returns.
    fn pump(&mut self) -> Vec<Frame> {
        let mut replies = Vec::new();
        while let Ok(bytes) = self.end.rx.try_recv() {
            let now = self.now();
            replies.extend(self.pack.receive(&bytes, None, now));
        }
        self.pack.step(self.now());
        for r in &replies {
            let bytes = self.bytes(r);
            self.end.tx.send(bytes).expect("the link's end is open");
        }
        replies
    }

    fn bytes(&self, frame: &Frame) -> Vec<u8> {
        let mut bytes = Vec::new();
        tendon::link::protocol::encode(frame, self.pack.signer(), &mut bytes);
        bytes
    }

    /// The pack's telemetry for now, signed, not yet sent.
    fn telemetry(&mut self) -> Vec<u8> {
        self.pack.step(self.now());
        let frame = self.pack.telemetry();
        self.bytes(&frame)
    }

    fn deliver(&self, bytes: Vec<u8>) {
        self.end.tx.send(bytes).expect("the link's end is open");
    }
}

/// The console's next frame from the pack, if one comes within 50 ms.
async fn take(link: &mut Link) -> Option<Frame> {
    link.recv(Duration::from_millis(50)).await.expect("link open")
}

fn refused(stats: &tendon::link::stats::LinkStats, name: &str) -> u64 {
    stats.errors.get(name).copied().unwrap_or(0)
}

/// A pack restarted mid-session has forgotten the session: it refuses the
/// console's frames as another session's and sends nothing. After a silence
/// longer than its gap (its link timeout; 100 ms here) the console says hello
/// again beside its frames, the rebooted pack welcomes it into a new session,
/// and from then on the old session's frames mean nothing (docs/protocol.md,
/// "Sessions").
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_restarted_pack_is_heard_again_after_the_silence_gap_in_a_new_session() {
    use tendon::link::transport::Channel;
    let _serial = SERIAL.lock().await;
    let key = key();
    let (console_end, pack_end) = Channel::pair();
    let mut link = Link::channel(console_end, &key);
    link.set_resync_after(Duration::from_millis(100));
    let mut hand = HandPack { pack: pack().with_key(&key), end: pack_end, start: Instant::now() };

    assert_eq!(link.send(Message::Heartbeat { time_us: 0 }).await.expect("sent"), None, "a hello first");
    assert!(matches!(hand.pump().as_slice(), [Frame { message: Message::Welcome { .. }, .. }]));
    assert!(matches!(take(&mut link).await, Some(Frame { message: Message::Welcome { .. }, .. })));
    let first = link.session().expect("a session");
    // The console's first frame of the offered session opens it at the pack.
    assert!(link.send(Message::Heartbeat { time_us: 0 }).await.expect("sent").is_some());
    assert!(hand.pump().is_empty());
    assert_eq!(hand.pack.stats.sessions, 1);
    for _ in 0..100 {
        let bytes = hand.telemetry();
        hand.deliver(bytes);
        assert!(matches!(take(&mut link).await, Some(Frame { message: Message::Telemetry(_), .. })));
    }
    // A frame of the first session, on its way when the pack went down.
    let late = hand.telemetry();

    // The pack reboots.
    hand.pack = pack().with_key(&key);
    // Within the gap the console goes on in its session, without a hello; the
    // rebooted pack refuses that and, knowing no console, sends nothing.
    assert!(link.send(Message::Heartbeat { time_us: 1 }).await.expect("sent").is_some());
    assert!(hand.pump().is_empty());
    assert_eq!(refused(&hand.pack.stats, "OtherSession"), 1);
    assert_eq!((hand.pack.stats.sessions, hand.pack.peer()), (0, None));
    assert!(take(&mut link).await.is_none());

    // Silent for longer than the gap: a hello goes out beside the session's frame.
    tokio::time::sleep(Duration::from_millis(150)).await;
    assert!(link.send(Message::Heartbeat { time_us: 2 }).await.expect("sent").is_some());
    assert!(matches!(hand.pump().as_slice(), [Frame { message: Message::Welcome { .. }, .. }]));
    assert_eq!(refused(&hand.pack.stats, "OtherSession"), 2, "the old session's heartbeat");
    assert!(matches!(take(&mut link).await, Some(Frame { message: Message::Welcome { .. }, .. })));
    let second = link.session().expect("a session");
    assert_ne!(second, first);
    assert_eq!(link.stats.sessions, 2);
    // Offered, not opened: the rebooted pack has no session until the console speaks in it.
    assert_eq!((hand.pack.stats.sessions, hand.pack.peer()), (0, None));
    let received = hand.pack.stats.received;
    assert_eq!(link.send(Message::Heartbeat { time_us: 3 }).await.expect("sent"), Some(1), "numbered afresh");
    assert!(hand.pump().is_empty());
    assert_eq!(hand.pack.stats.received, received + 1, "taken by the rebooted pack");
    assert_eq!(hand.pack.stats.sessions, 1);

    // The first session's frame, arriving now, is refused as another session's.
    hand.deliver(late);
    assert!(take(&mut link).await.is_none());
    assert_eq!(refused(&link.stats, "OtherSession"), 1);
    // The new session's are taken, both ways, numbered afresh.
    let bytes = hand.telemetry();
    hand.deliver(bytes);
    assert!(
        matches!(take(&mut link).await, Some(Frame { session, message: Message::Telemetry(_), .. }) if session == second)
    );
    assert_eq!((hand.pack.stats.stale, refused(&hand.pack.stats, "OtherSession")), (0, 2));
    assert_eq!((link.stats.stale, link.stats.lost), (0, 0));
}

/// An outage of the same pack is no restart: its sequence carries on in the
/// session, and what it sent meanwhile is counted lost. Quiet, the console
/// just takes the next frame; sending past its gap, it says hello, which an
/// armed pack refuses, and the session goes on.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_outage_within_the_session_counts_its_loss_and_needs_no_new_session() {
    use tendon::link::transport::Channel;
    let _serial = SERIAL.lock().await;
    let key = key();
    let (console_end, pack_end) = Channel::pair();
    let mut link = Link::channel(console_end, &key);
    link.set_resync_after(Duration::from_millis(100));
    let mut hand = HandPack { pack: pack().with_key(&key), end: pack_end, start: Instant::now() };
    link.send(Message::Heartbeat { time_us: 0 }).await.expect("sent");
    hand.pump();
    assert!(matches!(take(&mut link).await, Some(Frame { message: Message::Welcome { .. }, .. })));
    let session = link.session().expect("a session");
    // The console's first frame of the offered session opens it at the pack.
    link.send(Message::Heartbeat { time_us: 0 }).await.expect("sent");
    hand.pump();
    for _ in 0..2 {
        let bytes = hand.telemetry();
        hand.deliver(bytes);
        assert!(take(&mut link).await.is_some());
    }

    // Nine frames lost, and a silence longer than the gap with nothing sent.
    for _ in 0..9 {
        hand.telemetry();
    }
    tokio::time::sleep(Duration::from_millis(150)).await;
    let bytes = hand.telemetry();
    hand.deliver(bytes);
    assert!(matches!(take(&mut link).await, Some(Frame { message: Message::Telemetry(_), .. })));
    assert_eq!(link.stats.lost, 9);
    assert_eq!((link.session(), link.stats.sessions), (Some(session), 1));

    // Armed, the console feeding the watchdog every 5 ms while the pack's frames
    // are lost, for longer than the gap.
    link.send(Message::command(Command::Enable, 0)).await.expect("sent");
    hand.pump();
    assert!(matches!(take(&mut link).await, Some(Frame { message: Message::Ack { reply: Reply::Accepted, .. }, .. })));
    assert_eq!(hand.pack.state, PackState::Armed);
    let (mut dropped, outage) = (0, Instant::now());
    while outage.elapsed() < Duration::from_millis(200) {
        link.send(Message::Heartbeat { time_us: 4 }).await.expect("sent");
        hand.pump();
        hand.telemetry();
        dropped += 1;
        tokio::time::sleep(Duration::from_millis(5)).await;
    }
    // The console said hello past its gap; the armed pack refused it, and stayed in the session.
    assert!(refused(&hand.pack.stats, "HelloRefused") >= 1, "{:?}", hand.pack.stats);
    assert_eq!(hand.pack.stats.sessions, 1);
    assert_eq!(hand.pack.state, PackState::Armed);
    let bytes = hand.telemetry();
    hand.deliver(bytes);
    assert!(
        matches!(take(&mut link).await, Some(Frame { message: Message::Telemetry(t), .. }) if t.state == PackState::Armed)
    );
    assert_eq!(link.stats.lost, 9 + dropped);
    assert_eq!((link.session(), link.stats.sessions), (Some(session), 1));
    assert_eq!((link.stats.error_total(), hand.pack.stats.stale), (0, 0));
    assert_eq!(refused(&hand.pack.stats, "OtherSession"), 0);
}
