//! A paste into a terminal without bracketed paste: 1,000 characters that come
//! as keys, all at once, into an armed console while its arm moves, with the
//! message log full (200 messages, as after a long session). The figure is the
//! longest gap between setpoints meanwhile, on the stream's own clock (each
//! setpoint carries the time its tick read) and as they arrived at the pack:
//! the pack's watchdog stops the motors after 100 ms without one.
//!
//! The console's real controller over UDP loopback, and at the other end a
//! wire-level pack (the mock's simulation behind a plain UDP socket).

use crossterm::event::{KeyCode, KeyEvent, KeyModifiers};
use std::time::{Duration, Instant};
use tendon::console::keymap::Keymap;
use tendon::console::run::{Handle, Input, Settings, start};
use tendon::console::state::Console;
use tendon::link::auth::Key;
use tendon::link::protocol::{MOTORS, Message, decode, encode};
use tendon::link::transport::{Address, Link};
use tendon::pack::{Pack, PackConfig};
use tendon::profile::Profile;
use tokio::net::UdpSocket;
use tokio::sync::mpsc;

const TRIALS: usize = 5;
const PASTED: usize = 1000;
/// Keys that do little on their own (select an arm, change the step, the
/// frame, the mode; unbound letters): what costs is that each is a key.
const TEXT: &str = "1234567890[]fmcabdhijklntuwyz";

type Arrival = (Instant, [i32; MOTORS], u64);

/// The pack's end: every setpoint's arrival time, positions and time stamp go to `arrivals`.
async fn pack(socket: UdpSocket, mut pack: Pack, arrivals: mpsc::UnboundedSender<Arrival>) {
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

/// The CPU time the stream's thread has had so far, ns (Linux's schedstat):
/// what the paste costs the stream, whatever else the machine is doing.
fn stream_cpu_ns() -> u64 {
    let Ok(tasks) = std::fs::read_dir("/proc/self/task") else { return 0 };
    for task in tasks.flatten() {
        let comm = std::fs::read_to_string(task.path().join("comm")).unwrap_or_default();
        if comm.trim() == "tendon-stream" {
            let stat = std::fs::read_to_string(task.path().join("schedstat")).unwrap_or_default();
            return stat.split_whitespace().next().and_then(|n| n.parse().ok()).unwrap_or(0);
        }
    }
    0
}

fn key(handle: &Handle, code: KeyCode, modifiers: KeyModifiers, at: Instant) {
    handle.send(Input::Key(KeyEvent::new(code, modifiers), at));
}

/// A key pressed by hand: on its own, well apart from the one before.
async fn press(handle: &Handle, code: KeyCode, modifiers: KeyModifiers) {
    key(handle, code, modifiers, Instant::now());
    tokio::time::sleep(Duration::from_millis(60)).await;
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
        let mut console = Console::new(profile);
        for i in 0..200 {
            console.say(format!(
                "message {i}: refused: a step of the left arm would bend its tip section past its limit; jog back \
                 or choose another direction"
            ));
        }
        let handle = start(console, settings, None, None, move || async move {
            Ok((Link::open_polled(&address, &Key::unauthenticated()).await?, ()))
        })
        .expect("the controller starts");
        tokio::time::sleep(Duration::from_millis(300)).await;
        press(&handle, KeyCode::Char('A'), KeyModifiers::SHIFT).await;
        tokio::time::sleep(Duration::from_millis(300)).await;
        assert!(handle.latest().console.armed(), "not armed: {:?}", handle.latest().console.log.back());
        press(&handle, KeyCode::Char(']'), KeyModifiers::NONE).await;
        let text: Vec<char> = TEXT.chars().cycle().take(PASTED).collect();
        // [without a paste, with one]: the longest gaps on the stream's clock and at the pack.
        let mut worst = [[0.0f64; 2]; 2];
        // [without, with]: the stream thread's CPU in the second after, ms.
        let mut cpu = [Vec::new(), Vec::new()];
        let mut moving_at_paste = 0;
        for trial in 0..2 * TRIALS {
            // Every other trial the same motion without a paste: what the
            // machine's own load does to the stream, for comparison.
            let pasting = trial % 2 == 1;
            // Down and up again, 5 mm each, so that the arm stays near home.
            let code = if trial % 4 < 2 { KeyCode::PageDown } else { KeyCode::PageUp };
            key(&handle, code, KeyModifiers::NONE, Instant::now());
            let asked = Instant::now();
            while handle.latest().console.arms[0].moving.is_none() && asked.elapsed() < Duration::from_secs(1) {
                tokio::time::sleep(Duration::from_micros(200)).await;
            }
            tokio::time::sleep(Duration::from_millis(20)).await;
            moving_at_paste += usize::from(pasting && handle.latest().console.arms[0].moving.is_some());
            while arrivals.try_recv().is_ok() {}
            let cpu_before = stream_cpu_ns();
            let at = Instant::now();
            if pasting {
                for &c in &text {
                    key(&handle, KeyCode::Char(c), KeyModifiers::NONE, at);
                }
            }
            tokio::time::sleep(Duration::from_millis(1000)).await;
            cpu[usize::from(pasting)].push(stream_cpu_ns().saturating_sub(cpu_before) as f64 * 1e-6);
            let mut got = Vec::new();
            while let Ok(a) = arrivals.try_recv() {
                got.push(a);
            }
            let clock = got.windows(2).map(|w| w[1].2.saturating_sub(w[0].2) as f64 * 1e-3).fold(0.0, f64::max);
            let wire = got.windows(2).map(|w| (w[1].0 - w[0].0).as_secs_f64() * 1e3).fold(0.0, f64::max);
            println!(
                "trial {trial} ({}): {} setpoints in the second after; longest gap {clock:.3} ms (stream's clock), \
                 {wire:.3} ms (at the pack)",
                if pasting { "paste" } else { "no paste" },
                got.len()
            );
            let w = &mut worst[usize::from(pasting)];
            w[0] = w[0].max(clock);
            w[1] = w[1].max(wire);
            // The next trial from rest, with the paste's own moves (if any) done.
            tokio::time::sleep(Duration::from_millis(1500)).await;
            press(&handle, KeyCode::Char('1'), KeyModifiers::NONE).await;
        }
        println!(
            "a paste of {PASTED} characters as keys into an armed console mid-motion ({moving_at_paste} of {TRIALS} \
             trials with the arm moving when it came): longest gap between setpoints {:.3} ms (stream's clock), \
             {:.3} ms (at the pack); the same motion without a paste: {:.3} ms, {:.3} ms",
            worst[1][0], worst[1][1], worst[0][0], worst[0][1]
        );
        let median = |v: &mut Vec<f64>| {
            v.sort_by(f64::total_cmp);
            v[v.len() / 2]
        };
        let (with, without) = (median(&mut cpu[1]), median(&mut cpu[0]));
        println!(
            "the stream thread's CPU in the second after: {with:.2} ms with the paste, {without:.2} ms without \
             (medians of {TRIALS}): the paste's {PASTED} keys cost it {:.2} ms, {:.2} us a key",
            with - without,
            (with - without) * 1e3 / PASTED as f64
        );
    });
}
