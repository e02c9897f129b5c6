//! From a key event to the first setpoint frame that carries its effect, on
//! the wire, and the stream's steadiness while jogs are solved: the console's
//! real controller (its own thread and runtime) over UDP loopback, keys sent
//! as the terminal sends them, and at the other end a wire-level pack (the
//! mock's simulation behind a plain UDP socket) that timestamps every setpoint
//! as it arrives.
//!
//! Latency: each sample waits for the arm to settle, waits a pseudo-random part
//! of a setpoint period (so that keys land at every phase of the 1 kHz tick),
//! presses a 1 mm jog and times the first datagram whose positions differ.
//! Jitter: 3000 random 5 mm jogs of the left arm near the right one (the solver
//! at its slowest, with the clearance rows active), and the spread of the
//! intervals between setpoints meanwhile. Prints percentiles; criterion has no p99.

use crossterm::event::{KeyCode, KeyEvent, KeyModifiers};
use std::time::{Duration, Instant};
use tendon::console::keymap::Keymap;
use tendon::console::run::{Input, Settings, start};
use tendon::console::state::Console;
use tendon::link::auth::Key;
use tendon::link::protocol::{MOTORS, Message, decode, encode};
use tendon::link::transport::{Address, Link};
use tendon::pack::{Pack, PackConfig};
use tendon::profile::Profile;
use tokio::net::UdpSocket;
use tokio::sync::mpsc;

const SAMPLES: usize = 400;
const JOGS: usize = 3000;

/// The pack's end: every setpoint's arrival time and positions go to `arrivals`.
async fn pack(socket: UdpSocket, mut pack: Pack, arrivals: mpsc::UnboundedSender<(Instant, [i32; MOTORS], u64)>) {
    let start = Instant::now();
    let mut datagram = [0u8; 2048];
    let mut out = Vec::new();
    loop {
        let Ok((n, peer)) = socket.recv_from(&mut datagram).await else { continue };
        let arrived = Instant::now();
        let Ok(frame) = decode(&datagram[..n], pack.signer()) else { continue };
        let now = start.elapsed().as_secs_f64();
        if let Message::Setpoint(s) = &frame.message {
            let _ = arrivals.send((arrived, s.positions, s.time_us));
        }
        let is_setpoint = matches!(frame.message, Message::Setpoint(_));
        let reply = pack.handle(frame, Some(peer), now);
        let mut replies: Vec<_> = reply.into_iter().collect();
        if is_setpoint {
            pack.step(now);
            replies.push(pack.telemetry());
        }
        for r in replies {
            out.clear();
            encode(&r, pack.signer(), &mut out);
            let _ = socket.send_to(&out, peer).await;
        }
    }
}

fn percentile(sorted: &[f64], p: f64) -> f64 {
    sorted[((sorted.len() - 1) as f64 * p).round() as usize]
}

fn main() {
    let runtime =
        tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build().expect("a runtime");
    runtime.block_on(async {
        let profile = Profile::builtin().expect("valid");
        let keymap = Keymap::builtin().expect("valid");
        let socket = UdpSocket::bind("127.0.0.1:0").await.expect("a socket");
        let address = Address::Udp(socket.local_addr().expect("bound").to_string());
        let (arrivals_tx, mut arrivals) = mpsc::unbounded_channel();
        tokio::spawn(pack(socket, Pack::new(PackConfig::from_profile(&profile)), arrivals_tx));
        let settings = Settings { period: Duration::from_millis(1), timeout: Duration::from_millis(250), keymap };
        let handle =
            start(Console::new(profile), settings, None, None, move || async move {
                Ok((Link::open_polled(&address, &Key::unauthenticated()).await?, ()))
            })
                .expect("the controller starts");
        let press = |code, modifiers| {
            handle.send(Input::key(KeyEvent::new(code, modifiers)));
        };
        // Keys closer together than the burst gap are a paste and dropped:
        // setting up, they go as a hand presses them.
        let hand = || tokio::time::sleep(Duration::from_millis(60));

        tokio::time::sleep(Duration::from_millis(200)).await;
        press(KeyCode::Char('A'), KeyModifiers::SHIFT);
        tokio::time::sleep(Duration::from_millis(100)).await;
        // Bend a little first: a straight arm at full reach can only come in.
        for _ in 0..5 {
            press(KeyCode::PageDown, KeyModifiers::NONE);
            hand().await;
        }
        let mut latencies = Vec::with_capacity(SAMPLES);
        let mut accepted = Vec::with_capacity(SAMPLES);
        let mut refused = 0;
        let mut phase: u64 = 0x9E37_79B9_7F4A_7C15;
        for i in 0..SAMPLES {
            // Settled: twenty setpoints in a row alike.
            let mut last = [i32::MIN; MOTORS];
            let mut same = 0;
            while same < 20 || handle.latest().console.arms[0].moving.is_some() {
                let (_, positions, _) = arrivals.recv().await.expect("the pack runs");
                same = if positions == last { same + 1 } else { 0 };
                last = positions;
            }
            phase ^= phase << 13;
            phase ^= phase >> 7;
            phase ^= phase << 17;
            // Spun, not slept: tokio's timer has millisecond steps, which would
            // line every key up with the stream's own tick.
            let until = Instant::now() + Duration::from_micros(phase % 1000);
            while Instant::now() < until {
                std::hint::spin_loop();
            }
            while arrivals.try_recv().is_ok() {}
            let code = if i % 2 == 0 { KeyCode::Right } else { KeyCode::Left };
            let pressed = Instant::now();
            press(code, KeyModifiers::NONE);
            // Solved, planned, checked and under way (the controller publishes
            // the first input after a tick at once, and the rest with the
            // next tick: the job's outcome is seen within a period).
            while Instant::now() - pressed < Duration::from_millis(50) {
                if handle.latest().console.arms[0].moving.is_some() {
                    accepted.push((Instant::now() - pressed).as_secs_f64() * 1e3);
                    break;
                }
                std::hint::spin_loop();
            }
            // A refused jog changes nothing: give it 100 ms.
            let moved = loop {
                let Ok(Some((at, positions, _))) = tokio::time::timeout(Duration::from_millis(100), arrivals.recv()).await
                else {
                    break None;
                };
                if at > pressed && positions != last {
                    break Some(at);
                }
            };
            match moved {
                Some(at) => latencies.push((at - pressed).as_secs_f64() * 1e3),
                None => refused += 1,
            }
        }
        latencies.sort_by(f64::total_cmp);
        accepted.sort_by(f64::total_cmp);
        println!(
            "key to move under way (solved, planned, checked, taken by the stream), {} jogs: p50 {:.3} ms, \
             p99 {:.3} ms, max {:.3} ms",
            accepted.len(),
            percentile(&accepted, 0.5),
            percentile(&accepted, 0.99),
            accepted.last().copied().unwrap_or(f64::NAN)
        );
        println!(
            "key to setpoint on the wire (UDP loopback, 1 kHz stream), {} jogs ({refused} refused): \
             p50 {:.3} ms, p90 {:.3} ms, p99 {:.3} ms, max {:.3} ms",
            latencies.len(),
            percentile(&latencies, 0.5),
            percentile(&latencies, 0.9),
            percentile(&latencies, 0.99),
            latencies.last().copied().unwrap_or(f64::NAN)
        );

        // Jitter: the left arm towards the right one, then random 5 mm jogs.
        press(KeyCode::Char(']'), KeyModifiers::NONE);
        hand().await;
        for _ in 0..12 {
            press(KeyCode::Right, KeyModifiers::NONE);
            hand().await;
        }
        tokio::time::sleep(Duration::from_secs(3)).await;
        // The same clock with nothing to solve, for comparison.
        while arrivals.try_recv().is_ok() {}
        tokio::time::sleep(Duration::from_secs(3)).await;
        let mut quiet = Vec::new();
        let mut previous: Option<u64> = None;
        while let Ok((_, _, time_us)) = arrivals.try_recv() {
            if let Some(p) = previous {
                quiet.push((time_us.saturating_sub(p)) as f64 * 1e-3);
            }
            previous = Some(time_us);
        }
        quiet.sort_by(f64::total_cmp);
        println!(
            "stream tick (the controller's own clock) with nothing to solve, 3 s: interval p50 {:.3} ms, p99 {:.3} ms, \
             max {:.3} ms",
            percentile(&quiet, 0.5),
            percentile(&quiet, 0.99),
            quiet.last().copied().unwrap_or(f64::NAN)
        );
        let keys = [KeyCode::Right, KeyCode::Left, KeyCode::Up, KeyCode::Down, KeyCode::PageUp, KeyCode::PageDown];
        let mut intervals = Vec::with_capacity(JOGS * 4);
        let mut last_at: Option<u64> = None;
        let mut rng: u64 = 0x2545_F491_4F6C_DD1D;
        let started = Instant::now();
        let mut stamp = started;
        for _ in 0..JOGS {
            rng ^= rng << 13;
            rng ^= rng >> 7;
            rng ^= rng << 17;
            // Each stamped as though it came BURST_GAP after the one before,
            // as if from a keyboard faster than any: the burst rule (which
            // drops keys closer together) lets it through.
            let event = KeyEvent::new(keys[(rng % keys.len() as u64) as usize], KeyModifiers::NONE);
            stamp += tendon::console::input::BURST_GAP;
            handle.send(Input::Key(event, stamp));
            // About one jog a millisecond, more than any operator: the solver
            // is kept busy all the while. Slept, not spun: this bench's own
            // thread must not take a core from the stream.
            tokio::time::sleep(Duration::from_millis(1)).await;
            // The stream's own clock: each setpoint carries the time the
            // controller's tick read, so the pack's scheduling is not counted.
            while let Ok((_, _, time_us)) = arrivals.try_recv() {
                if let Some(l) = last_at {
                    intervals.push((time_us.saturating_sub(l)) as f64 * 1e-3);
                }
                last_at = Some(time_us);
            }
        }
        let elapsed = started.elapsed().as_secs_f64();
        let snapshot = handle.settled(Duration::from_secs(5));
        let solves = snapshot.console.solve.map_or(0, |s| s.iterations);
        let mut deviation: Vec<f64> = intervals.iter().map(|i| (i - 1.0).abs()).collect();
        deviation.sort_by(f64::total_cmp);
        intervals.sort_by(f64::total_cmp);
        println!(
            "stream tick (the controller's own clock) while {JOGS} 5 mm jogs were solved near the other arm ({:.1} s, {} setpoints, last solve \
             {solves} iterations): interval p50 {:.3} ms, p99 {:.3} ms, max {:.3} ms; jitter |interval - 1 ms| \
             p99 {:.3} ms",
            elapsed,
            intervals.len() + 1,
            percentile(&intervals, 0.5),
            percentile(&intervals, 0.99),
            intervals.last().copied().unwrap_or(f64::NAN),
            percentile(&deviation, 0.99),
        );
    });
}
