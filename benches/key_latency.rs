//! From a key event to the first setpoint frame that carries its effect, on
//! the wire: the console's real link loop (`drive`) over UDP loopback, keys
//! through `press` as the terminal loop hands them over, and at the other end
//! a wire-level pack (the mock's simulation behind a plain UDP socket) that
//! timestamps every setpoint as it arrives.
//!
//! Each sample waits for the arm to settle, waits a pseudo-random part of a
//! setpoint period (so that keys land at every phase of the 1 kHz tick),
//! presses a 1 mm jog and times the first datagram whose positions differ.
//! Prints percentiles; criterion has no p99.

use crossterm::event::{KeyCode, KeyEvent, KeyModifiers};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use tendon::console::keymap::Keymap;
use tendon::console::run::{Session, Shared, drive, lock};
use tendon::console::state::Console;
use tendon::link::protocol::{MOTORS, Message, decode, encode};
use tendon::link::transport::{Address, Link};
use tendon::mock::{Pack, PackConfig};
use tendon::profile::Profile;
use tokio::net::UdpSocket;
use tokio::sync::mpsc;

const SAMPLES: usize = 400;

/// The pack's end: every setpoint's arrival time and positions go to `arrivals`.
async fn pack(socket: UdpSocket, mut pack: Pack, arrivals: mpsc::UnboundedSender<(Instant, [i32; MOTORS])>) {
    let start = Instant::now();
    let mut datagram = [0u8; 2048];
    let mut out = Vec::new();
    loop {
        let Ok((n, peer)) = socket.recv_from(&mut datagram).await else { continue };
        let arrived = Instant::now();
        let Ok(frame) = decode(&datagram[..n]) else { continue };
        let now = start.elapsed().as_secs_f64();
        if let Message::Setpoint(s) = &frame.message {
            let _ = arrivals.send((arrived, s.positions));
        }
        let is_setpoint = matches!(frame.message, Message::Setpoint(_));
        let reply = pack.handle(frame, now);
        let mut replies: Vec<_> = reply.into_iter().collect();
        if is_setpoint {
            pack.step(now);
            replies.push(pack.telemetry());
        }
        for r in replies {
            out.clear();
            encode(&r, &mut out);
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
        let link = Link::open(&address).await.expect("loopback");
        let shared: Shared = Arc::new(Mutex::new(Console::new(profile)));
        let (commands, outgoing) = mpsc::unbounded_channel();
        tokio::spawn(drive(link, shared.clone(), outgoing, None, Duration::from_millis(1), Duration::from_millis(250)));
        let session = Session { shared: shared.clone(), commands, recorder: None };
        let key = |code| KeyEvent::new(code, KeyModifiers::NONE);

        tokio::time::sleep(Duration::from_millis(200)).await;
        session.press(&keymap, &KeyEvent::new(KeyCode::Char('A'), KeyModifiers::SHIFT));
        tokio::time::sleep(Duration::from_millis(100)).await;
        // Bend a little first: a straight arm at full reach can only come in.
        for _ in 0..5 {
            session.press(&keymap, &key(KeyCode::PageDown));
        }
        let mut latencies = Vec::with_capacity(SAMPLES);
        let mut refused = 0;
        let mut phase: u64 = 0x9E37_79B9_7F4A_7C15;
        for i in 0..SAMPLES {
            // Settled: twenty setpoints in a row alike.
            let mut last = [i32::MIN; MOTORS];
            let mut same = 0;
            while same < 20 {
                let (_, positions) = arrivals.recv().await.expect("the pack runs");
                same = if positions == last { same + 1 } else { 0 };
                last = positions;
            }
            phase ^= phase << 13;
            phase ^= phase >> 7;
            phase ^= phase << 17;
            // Spun, not slept: tokio's timer has millisecond steps, which would
            // line every key up with the stream's own tick. This future runs on
            // the calling thread, not on a worker the stream needs.
            let until = Instant::now() + Duration::from_micros(phase % 1000);
            while Instant::now() < until {
                std::hint::spin_loop();
            }
            while arrivals.try_recv().is_ok() {}
            let before = lock(&shared).arms[0].target;
            let code = if i % 2 == 0 { KeyCode::Right } else { KeyCode::Left };
            let pressed = Instant::now();
            session.press(&keymap, &key(code));
            if lock(&shared).arms[0].target == before {
                refused += 1;
                continue;
            }
            loop {
                let (at, positions) = arrivals.recv().await.expect("the pack runs");
                if at > pressed && positions != last {
                    latencies.push((at - pressed).as_secs_f64() * 1e3);
                    break;
                }
            }
        }
        latencies.sort_by(f64::total_cmp);
        println!(
            "key to setpoint on the wire (UDP loopback, 1 kHz stream), {} jogs ({refused} refused): \
             p50 {:.3} ms, p90 {:.3} ms, p99 {:.3} ms, max {:.3} ms",
            latencies.len(),
            percentile(&latencies, 0.5),
            percentile(&latencies, 0.9),
            percentile(&latencies, 0.99),
            latencies.last().copied().unwrap_or(f64::NAN)
        );
    });
}
