//! The console's link and the mock pack on a serial line at a real baud rate.
//! A pseudo-terminal carries bytes as fast as they are written, so the line
//! here is a relay between two pty pairs that holds each direction to baud / 10
//! bytes a second (8N1), as a UART does, and measures what queues in it.
//!
//! Expected values come from the line and the protocol's sizes: 921600 baud
//! carries 92160 bytes a second; on the line (frame + 1 COBS byte + the
//! delimiter) a setpoint is 130 bytes, a command 46, an acknowledgement 54,
//! telemetry 371.

use std::collections::VecDeque;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use tendon::console::metronome::Metronome;
use tendon::link::auth::Key;
use tendon::link::framing::SerialDecoder;
use tendon::link::protocol::{Command, MOTORS, Message, PackState, Reply, Setpoint};
use tendon::link::transport::Link;
use tendon::pack::serve::{Impairments, PackWire, Running, spawn};
use tendon::pack::{Pack, PackConfig};
use tendon::profile::Profile;
use tokio::io::{AsyncReadExt, AsyncWriteExt, ReadHalf, WriteHalf};
use tokio_serial::SerialStream;

const BAUD: u32 = 921_600;
/// 921600 baud / 10 bits a byte.
const BYTES_PER_SECOND: f64 = 92_160.0;
const SETPOINT: usize = 130;
const COMMAND: usize = 46;
const ACK: usize = 54;
const TELEMETRY: usize = 371;
/// 371 bytes at 80 % of 92160 B/s take 5.03 ms: telemetry every 6 whole ms.
const TELEMETRY_PERIOD: Duration = Duration::from_millis(6);
/// The relay moves bytes in slices of this length, as a UART's interrupts would.
const SLICE: Duration = Duration::from_millis(1);
/// The mock pack takes what came at its next 1 ms tick.
const PACK_LOOP: Duration = Duration::from_millis(1);
/// What a loaded test machine may add to any time bound (scheduling, timers).
const LOADED: Duration = Duration::from_millis(10);
/// The relay reads what a writer wrote a little late at times (the pty, the
/// scheduler): a late read bunches frames that left the writer apart, and the
/// gauge counts them as queued together. Most reads are late by less than a
/// slice; on a loaded machine the odd one by up to `LOADED`.
const READ_LATE: Duration = SLICE;

/// The timing tests run one at a time: each wants the machine to itself.
static ALONE: tokio::sync::Mutex<()> = tokio::sync::Mutex::const_new(());

fn line_time(bytes: usize) -> Duration {
    Duration::from_secs_f64(bytes as f64 / BYTES_PER_SECOND)
}

/// What one direction of the line holds and has held: bytes written to it
/// that have not yet left it, as a UART's transmit queue (when the relay
/// hands them on, at its next slice, is not the line's doing).
#[derive(Debug, Default)]
struct Gauge {
    /// When the line will have sent every byte that has reached it.
    free_at: Mutex<Option<Instant>>,
    most: AtomicUsize,
    /// The bytes queued as each read reached the line.
    samples: Mutex<Vec<usize>>,
    /// Frames other than setpoints and telemetry as they left the relay:
    /// (message type, sequence, when).
    delivered: Mutex<Vec<(u8, u64, Instant)>>,
}

fn bytes_in(time: Duration) -> usize {
    (time.as_secs_f64() * BYTES_PER_SECOND).round() as usize
}

impl Gauge {
    /// `n` bytes reached the line at `now`: they leave after what is queued.
    fn arrived(&self, n: usize, now: Instant) {
        let mut free_at = self.free_at.lock().unwrap_or_else(|e| e.into_inner());
        let free = free_at.map_or(now, |t| t.max(now)) + line_time(n);
        *free_at = Some(free);
        let queued = bytes_in(free - now);
        self.most.fetch_max(queued, Ordering::Relaxed);
        self.samples.lock().unwrap_or_else(|e| e.into_inner()).push(queued);
    }

    /// The bytes queued at the `q` quantile of the reads since the reset.
    fn quantile(&self, q: f64) -> usize {
        let mut samples = self.samples.lock().unwrap_or_else(|e| e.into_inner()).clone();
        samples.sort_unstable();
        samples.get(((samples.len() as f64 - 1.0) * q).round() as usize).copied().unwrap_or(0)
    }

    /// Bytes still to leave the line at `now`.
    fn queued(&self, now: Instant) -> usize {
        let free_at = self.free_at.lock().unwrap_or_else(|e| e.into_inner());
        free_at.map_or(0, |t| bytes_in(t.saturating_duration_since(now)))
    }

    fn most(&self) -> usize {
        self.most.load(Ordering::Relaxed)
    }

    fn reset(&self) {
        self.most.store(self.queued(Instant::now()), Ordering::Relaxed);
        self.samples.lock().unwrap_or_else(|e| e.into_inner()).clear();
    }

    /// When the frame of `kind` with `sequence` left the relay.
    fn delivered(&self, kind: u8, sequence: u64) -> Option<Instant> {
        let d = self.delivered.lock().unwrap_or_else(|e| e.into_inner());
        d.iter().find(|(k, s, _)| *k == kind && *s == sequence).map(|(_, _, at)| *at)
    }
}

/// One direction of a UART: each byte leaves one byte-time after the one
/// before it, or after it arrived if the line was idle; what has left by a
/// slice's end is written on.
async fn relay(mut from: ReadHalf<SerialStream>, mut to: WriteHalf<SerialStream>, gauge: Arc<Gauge>) {
    let mut queue: VecDeque<(Instant, Vec<u8>)> = VecDeque::new();
    let mut line_free = Instant::now();
    let mut slice = tokio::time::interval(SLICE);
    slice.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let mut chunk = [0u8; 4096];
    let mut tap = SerialDecoder::new();
    loop {
        tokio::select! {
            read = from.read(&mut chunk) => {
                let n = match read {
                    Ok(0) | Err(_) => return,
                    Ok(n) => n,
                };
                let now = Instant::now();
                queue.push_back((now, chunk[..n].to_vec()));
                gauge.arrived(n, now);
            }
            _ = slice.tick() => {
                let now = Instant::now();
                let mut out = Vec::new();
                while let Some((arrived, bytes)) = queue.front_mut() {
                    let start = line_free.max(*arrived);
                    let gone = (now.saturating_duration_since(start).as_secs_f64() * BYTES_PER_SECOND) as usize;
                    let k = gone.min(bytes.len());
                    if k == 0 {
                        break;
                    }
                    out.extend(bytes.drain(..k));
                    line_free = start + line_time(k);
                    if !bytes.is_empty() {
                        break;
                    }
                    queue.pop_front();
                }
                if out.is_empty() {
                    continue;
                }
                if to.write_all(&out).await.is_err() {
                    return;
                }
                let at = Instant::now();
                let mut d = gauge.delivered.lock().unwrap_or_else(|e| e.into_inner());
                tap.push_raw(&out, |raw| {
                    // Type at byte 2, the 48-bit sequence at 12 (docs/protocol.md, "Frame").
                    if let Ok(raw) = raw
                        && raw.len() >= 18
                        && raw[2] != 0x01
                        && raw[2] != 0x10
                    {
                        let mut sequence = [0u8; 8];
                        sequence[..6].copy_from_slice(&raw[12..18]);
                        d.push((raw[2], u64::from_le_bytes(sequence), at));
                    }
                });
            }
        }
    }
}

/// A line at 921600 baud to a mock pack, through the relay.
struct Wire {
    to_pack: Arc<Gauge>,
    to_console: Arc<Gauge>,
    pack: Running,
}

/// The line, and the console's end of it.
fn wire() -> (Wire, SerialStream) {
    let (console, relay_console) = SerialStream::pair().expect("a pty pair");
    let (relay_pack, pack_end) = SerialStream::pair().expect("a pty pair");
    let (to_pack, to_console) = (Arc::new(Gauge::default()), Arc::new(Gauge::default()));
    let (console_read, console_write) = tokio::io::split(relay_console);
    let (pack_read, pack_write) = tokio::io::split(relay_pack);
    tokio::spawn(relay(console_read, pack_write, to_pack.clone()));
    tokio::spawn(relay(pack_read, console_write, to_console.clone()));
    let profile = Profile::builtin().expect("the built-in profile");
    let pack = spawn(
        Pack::new(PackConfig::from_profile(&profile)),
        PackWire::SerialAt { stream: pack_end, baud: BAUD },
        Impairments::default(),
    );
    (Wire { to_pack, to_console, pack }, console)
}

fn hold() -> Message {
    Message::Setpoint(Setpoint { time_us: 0, positions: [0; MOTORS], spindle_rpm: 0, flags: 0 })
}

/// A quick-stop's times: from the console's send to its last byte leaving
/// the line at the pack, and to its acknowledgement back; and the bytes
/// queued on the line toward the pack when it was sent.
#[derive(Debug, Clone, Copy)]
struct Stop {
    to_pack: Duration,
    acknowledged: Duration,
    queued: usize,
}

/// What a stream did.
#[derive(Debug, Default)]
struct Stream {
    setpoints: u64,
    telemetry: u64,
    last_applied: u64,
    last_sent: u64,
    stops: Vec<Stop>,
}

/// Send a command and wait for its acknowledgement.
async fn command(link: &mut Link, command: Command) -> Reply {
    let sequence = link.send(Message::command(command, 0)).await.expect("sent").expect("in a session");
    let until = Instant::now() + Duration::from_secs(1);
    while Instant::now() < until {
        if let Ok(Some(frame)) = link.recv(Duration::from_millis(50)).await
            && let Message::Ack { sequence: s, reply, .. } = frame.message
            && s == sequence
        {
            return reply;
        }
    }
    panic!("no acknowledgement of {command:?}");
}

/// Stream setpoints at `rate_hz` for `length`, taking every frame as it comes;
/// a quick-stop goes out right after the setpoint of the tick at each time in
/// `stops` (the worst place for it: behind the freshest setpoint).
async fn stream(link: &mut Link, wire: &Wire, rate_hz: f64, length: Duration, stops: &[Duration]) -> Stream {
    let mut tick = Metronome::new(Duration::from_secs_f64(1.0 / rate_hz));
    let start = Instant::now();
    let mut out = Stream::default();
    let mut stops: VecDeque<Duration> = stops.iter().copied().collect();
    let mut waiting: Option<(u64, Instant, usize)> = None;
    let mut sent_stops: Vec<(u64, Instant, usize, Instant)> = Vec::new();
    loop {
        tokio::select! {
            _ = tick.tick() => {
                if start.elapsed() >= length && waiting.is_none() {
                    break;
                }
                if let Some(sequence) = link.send(hold()).await.expect("written") {
                    out.setpoints += 1;
                    out.last_sent = sequence;
                }
                if waiting.is_none() && stops.front().is_some_and(|at| start.elapsed() >= *at) {
                    stops.pop_front();
                    let at = Instant::now();
                    let queued = wire.to_pack.queued(at);
                    let sequence = link.send(Message::command(Command::QuickStop, 0)).await.expect("written");
                    waiting = Some((sequence.expect("in a session"), at, queued));
                }
            }
            frame = link.next_frame() => match frame.expect("the line stays up").message {
                Message::Telemetry(t) => {
                    out.telemetry += 1;
                    out.last_applied = t.last_setpoint;
                }
                Message::Ack { sequence, .. } => {
                    if let Some((s, at, queued)) = waiting
                        && s == sequence
                    {
                        sent_stops.push((s, at, queued, Instant::now()));
                        waiting = None;
                    }
                }
                _ => {}
            },
        }
    }
    for (sequence, at, queued, acknowledged) in sent_stops {
        let arrived = wire.to_pack.delivered(0x02, sequence).expect("the quick-stop crossed the line");
        out.stops.push(Stop { to_pack: arrived - at, acknowledged: acknowledged - at, queued });
    }
    out
}

/// Arm the pack (after a quick-stop, once it has come to rest).
async fn arm(link: &mut Link, wire: &Wire) {
    let until = Instant::now() + Duration::from_secs(2);
    loop {
        let state = wire.pack.pack.lock().map(|p| p.state).unwrap_or(PackState::Fault);
        if state == PackState::Idle {
            break;
        }
        assert!(Instant::now() < until, "the pack did not come to rest: {state:?}");
        link.send(hold()).await.expect("written");
        let _ = link.recv(Duration::from_millis(2)).await;
    }
    assert_eq!(command(link, Command::Enable).await, Reply::Accepted);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_console_streams_within_the_line_and_telemetry_is_decimated() {
    let _alone = ALONE.lock().await;
    let (wire, console) = wire();
    // 80 % of 92160 B/s = 73728 B/s = 567.1 setpoints of 130 bytes.
    let rate = tendon::link::line::max_setpoint_rate(BAUD);
    assert_eq!(rate, 567);
    let mut link = Link::serial_at(console, &Key::unauthenticated(), BAUD);
    link.connect(Duration::from_secs(2)).await.expect("a session");
    arm(&mut link, &wire).await;
    wire.to_pack.reset();
    wire.to_console.reset();
    let length = Duration::from_secs(3);
    let s = stream(&mut link, &wire, f64::from(rate), length, &[]).await;
    let seconds = length.as_secs_f64();
    let (to_pack, to_console) = (wire.to_pack.most(), wire.to_console.most());
    let (to_pack_p99, to_console_p99) = (wire.to_pack.quantile(0.99), wire.to_console.quantile(0.99));
    let (received, lost, pack_skipped) =
        wire.pack.pack.lock().map(|p| (p.stats.received, p.stats.lost, p.stats.skipped)).expect("the pack");
    println!(
        "paced at {rate} Hz for {seconds} s: {} setpoints written ({:.1} Hz), {} skipped; {} telemetry ({:.1} Hz), \
         {pack_skipped} deferred by the pack; queued toward the pack {to_pack_p99} bytes at the 99th percentile, \
         {to_pack} most ({:.2} setpoints), toward the console {to_console_p99} and {to_console} ({:.2} telemetry \
         frames); the pack took {received} frames, lost {lost}",
        s.setpoints,
        s.setpoints as f64 / seconds,
        link.stats.skipped,
        s.telemetry,
        s.telemetry as f64 / seconds,
        to_pack as f64 / SETPOINT as f64,
        to_console as f64 / TELEMETRY as f64,
    );
    // (a) At the lowered rate nearly every tick's setpoint goes out (a loaded
    // machine misses a few ticks; the pacing skips one now and then, when a
    // late tick is followed by a prompt one)...
    assert!(s.setpoints as f64 >= 0.9 * f64::from(rate) * seconds, "{} setpoints", s.setpoints);
    assert!(link.stats.skipped as f64 <= 0.02 * s.setpoints as f64, "{} skipped", link.stats.skipped);
    // ... and the line holds no more than the slack and one setpoint (2 x 130
    // bytes), give or take a late read.
    let bound = 2 * SETPOINT + bytes_in(READ_LATE);
    assert!(to_pack_p99 <= bound, "{to_pack_p99} bytes queued toward the pack (bound {bound})");
    assert!(to_pack <= bound + bytes_in(LOADED), "{to_pack} bytes queued toward the pack");
    // The pack took every frame written (no gap in the sequence): the hello,
    // the enable and each setpoint, but those still on the line or waiting
    // for its next tick (two setpoints' bytes, a slice, a loop: 4 at most).
    assert_eq!(lost, 0);
    let written = s.setpoints + 2;
    assert!(received <= written && written - received <= 4, "took {received} of {written}");
    // Its telemetry reports the setpoints applied, behind at most a telemetry
    // period, the telemetry's and two setpoints' line time and the loops.
    let behind = TELEMETRY_PERIOD + line_time(TELEMETRY + 2 * SETPOINT) + PACK_LOOP + 2 * SLICE + LOADED;
    let most_behind = (behind.as_secs_f64() * f64::from(rate)).ceil() as u64;
    assert!(
        s.last_applied > 0 && s.last_sent - s.last_applied <= most_behind,
        "applied {} of {}",
        s.last_applied,
        s.last_sent
    );
    // (c) Telemetry every 6 ms: 166.7 a second.
    let expected = seconds / TELEMETRY_PERIOD.as_secs_f64();
    let telemetry = s.telemetry as f64;
    assert!((0.8 * expected..=1.02 * expected).contains(&telemetry), "{} telemetry in {seconds} s", s.telemetry);
    // Toward the console: one telemetry frame, written only once the line is free.
    let bound = TELEMETRY + bytes_in(READ_LATE);
    assert!(to_console_p99 <= bound, "{to_console_p99} bytes queued toward the console (bound {bound})");
    assert!(to_console <= bound + bytes_in(LOADED), "{to_console} bytes queued toward the console");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_quick_stop_waits_behind_at_most_a_setpoint_and_the_slack() {
    let _alone = ALONE.lock().await;
    let (wire, console) = wire();
    let rate = f64::from(tendon::link::line::max_setpoint_rate(BAUD));
    let mut link = Link::serial_at(console, &Key::unauthenticated(), BAUD);
    link.connect(Duration::from_secs(2)).await.expect("a session");
    let mut stops = Vec::new();
    for _ in 0..20 {
        arm(&mut link, &wire).await;
        let s = stream(&mut link, &wire, rate, Duration::from_millis(300), &[Duration::from_millis(250)]).await;
        stops.extend(s.stops);
    }
    let mut to_pack: Vec<Duration> = stops.iter().map(|s| s.to_pack).collect();
    let mut acked: Vec<Duration> = stops.iter().map(|s| s.acknowledged).collect();
    to_pack.sort();
    acked.sort();
    println!(
        "paced: quick-stop at the pack after {:?} median, {:?} most; acknowledged after {:?} median, {:?} most; \
         queued toward the pack when sent: at most {} bytes",
        to_pack[to_pack.len() / 2],
        to_pack[to_pack.len() - 1],
        acked[acked.len() / 2],
        acked[acked.len() - 1],
        stops.iter().map(|s| s.queued).max().unwrap_or(0)
    );
    assert_eq!(stops.len(), 20);
    // Behind at most the slack and one setpoint, then its own bytes, then the
    // relay's slice: (2 x 130 + 46) bytes = 3.32 ms, + 1 ms.
    let at_pack = line_time(2 * SETPOINT + COMMAND) + SLICE;
    assert!(to_pack[to_pack.len() - 1] <= at_pack + LOADED, "{to_pack:?} (bound {at_pack:?})");
    // Back: the pack's 1 ms loop, then behind at most one telemetry frame,
    // the ack's own bytes, and a slice: 1 + 4.03 + 0.59 + 1 ms.
    let back = PACK_LOOP + line_time(TELEMETRY + ACK) + SLICE;
    assert!(acked[acked.len() - 1] <= at_pack + back + LOADED, "{acked:?} (bound {:?})", at_pack + back);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn unpaced_at_1_khz_the_line_queues_and_a_quick_stop_waits_behind_it() {
    let _alone = ALONE.lock().await;
    let (wire, console) = wire();
    // A pty's constructor: no baud, no pacing, as the console had before.
    let mut link = Link::serial(console, &Key::unauthenticated());
    link.connect(Duration::from_secs(2)).await.expect("a session");
    arm(&mut link, &wire).await;
    let since = Duration::from_millis(300);
    let s = stream(&mut link, &wire, 1000.0, since + Duration::from_millis(10), &[since]).await;
    let stop = s.stops[0];
    println!(
        "unpaced at 1 kHz: {} bytes ({:.1} ms of line) queued toward the pack after {since:?}; the quick-stop at \
         the pack after {:?}, acknowledged after {:?}; {} bytes queued at most",
        stop.queued,
        line_time(stop.queued).as_secs_f64() * 1e3,
        stop.to_pack,
        stop.acknowledged,
        wire.to_pack.most()
    );
    assert_eq!(link.stats.skipped, 0, "nothing is paced without a baud");
    // 1000 x 130 B/s in, 92160 out: the queue grows 37840 B/s, 11352 bytes
    // (123 ms of line) in 0.3 s; at least half of that on a loaded machine.
    let growth = 1000.0 * SETPOINT as f64 - BYTES_PER_SECOND;
    assert!(stop.queued as f64 >= 0.5 * growth * since.as_secs_f64(), "{} bytes queued", stop.queued);
    // The quick-stop leaves only after the queue ahead of it.
    assert!(stop.to_pack >= line_time(stop.queued), "{stop:?}");
    let paced = line_time(2 * SETPOINT + COMMAND) + SLICE + LOADED;
    assert!(stop.to_pack > 2 * paced, "{stop:?}");
}

#[test]
fn a_line_too_slow_for_telemetry_every_10_ms_is_refused_by_both_ends() {
    let _alone = ALONE.blocking_lock();
    // 460800 baud: 80 % is 36864 B/s, and 371 bytes every 10 ms need 37100.
    let console = std::process::Command::new(env!("CARGO_BIN_EXE_tendon"))
        .args(["console", "--link", "serial:/dev/ttyUSB0@460800", "--no-record"])
        .output()
        .expect("tendon runs");
    let said = String::from_utf8_lossy(&console.stderr);
    assert!(!console.status.success());
    assert!(said.contains("serial at 460800 baud is too slow") && said.contains("500000 baud or faster"), "{said}");
    let mock = std::process::Command::new(env!("CARGO_BIN_EXE_tendon"))
        .args(["mock", "--pty", "--baud", "460800"])
        .output()
        .expect("tendon runs");
    let said = String::from_utf8_lossy(&mock.stderr);
    assert!(!mock.status.success());
    assert!(said.contains("--baud 460800") && said.contains("463750 baud or more"), "{said}");
}

#[test]
fn the_mock_pack_on_a_pty_says_its_telemetry_period() {
    use std::io::BufRead;
    let _alone = ALONE.blocking_lock();
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_tendon"))
        .args(["mock", "--pty", "--baud", "921600"])
        .stdout(std::process::Stdio::piped())
        .spawn()
        .expect("tendon mock starts");
    let stdout = child.stdout.take().expect("stdout");
    let lines: Vec<String> = std::io::BufReader::new(stdout).lines().take(2).map_while(Result::ok).collect();
    let _ = child.kill();
    let _ = child.wait();
    assert!(lines[0].contains("--link serial:") && lines[0].ends_with("@921600"), "{lines:?}");
    // ceil(371 / (0.8 x 92.16 bytes a ms)) = 6 ms.
    assert!(lines[1].starts_with("telemetry every 6 ms"), "{lines:?}");
}
