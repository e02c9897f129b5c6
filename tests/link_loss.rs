//! A link that fails one way: the pack still hears the console, but its
//! telemetry no longer arrives. The console must not keep the pack armed by
//! feeding its watchdog (docs/protocol.md, "What the console does").

mod common;

use common::live::Live;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use tendon::link::auth::{Key, Signer};
use tendon::link::protocol::{Message, PackState, decode, encode, errors};
use tendon::link::transport::{Channel, Link};
use tendon::pack::{Pack, PackConfig};
use tendon::profile::Profile;

/// A pack on the far end of `channel`, stepped at 1 kHz by a thread of its own.
/// `back` false loses every frame the pack sends; `commands` false loses the
/// console's commands (setpoints and hellos still arrive).
struct OneWay {
    pack: Arc<Mutex<Pack>>,
    back: Arc<AtomicBool>,
    commands: Arc<AtomicBool>,
    stop: Arc<AtomicBool>,
}

impl OneWay {
    fn start(mut channel: Channel) -> OneWay {
        let pack = Arc::new(Mutex::new(Pack::new(PackConfig::from_profile(&Profile::builtin().expect("valid")))));
        let back = Arc::new(AtomicBool::new(true));
        let commands = Arc::new(AtomicBool::new(true));
        let stop = Arc::new(AtomicBool::new(false));
        let (p, b, c, s) = (pack.clone(), back.clone(), commands.clone(), stop.clone());
        std::thread::spawn(move || {
            let signer = Signer::unauthenticated();
            let start = Instant::now();
            while !s.load(Ordering::Relaxed) {
                std::thread::sleep(Duration::from_millis(1));
                let now = start.elapsed().as_secs_f64();
                let mut out = Vec::new();
                let Ok(mut pack) = p.lock() else { return };
                while let Ok(bytes) = channel.rx.try_recv() {
                    let is_command =
                        matches!(decode(&bytes, &signer), Ok(f) if matches!(f.message, Message::Command { .. }));
                    if is_command && !c.load(Ordering::Relaxed) {
                        continue;
                    }
                    out.extend(pack.receive(&bytes, None, now));
                }
                pack.step(now);
                if pack.peer().is_some() {
                    out.push(pack.telemetry());
                }
                drop(pack);
                if b.load(Ordering::Relaxed) {
                    for frame in out {
                        let mut bytes = Vec::new();
                        encode(&frame, &signer, &mut bytes);
                        let _ = channel.tx.send(bytes);
                    }
                }
            }
        });
        OneWay { pack, back, commands, stop }
    }

    fn state(&self) -> PackState {
        self.pack.lock().map(|p| p.state).unwrap_or(PackState::Fault)
    }
}

impl Drop for OneWay {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
    }
}

async fn armed() -> (Live, OneWay) {
    let (console_end, pack_end) = Channel::pair();
    let pack = OneWay::start(pack_end);
    let mut live = Live::start(Link::channel(console_end, &Key::unauthenticated()), 1000.0, None);
    live.until("telemetry", 5.0, |c| c.pack.is_some()).await;
    live.char('A');
    live.until("armed", 5.0, |c| c.armed()).await;
    (live, pack)
}

/// Waits for the pack to reach `wanted`; the time it took.
async fn until_pack(pack: &OneWay, within: Duration, wanted: impl Fn(PackState) -> bool) -> Duration {
    let start = Instant::now();
    while !wanted(pack.state()) {
        assert!(start.elapsed() < within, "the pack stayed {:?} for {within:?}", pack.state());
        tokio::time::sleep(Duration::from_millis(5)).await;
    }
    start.elapsed()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_link_lost_on_the_way_back_stops_the_pack_by_its_quick_stop() {
    let (mut live, pack) = armed().await;
    pack.back.store(false, Ordering::Relaxed);
    live.until("the link lost", 5.0, |c| c.link_lost && !c.armed()).await;
    // The console's quick-stop reaches the pack: it stops, and is not armed.
    until_pack(&pack, Duration::from_secs(2), |s| s != PackState::Armed).await;
    live.quit().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_link_lost_on_the_way_back_stops_feeding_the_watchdog() {
    let (mut live, pack) = armed().await;
    // Commands lost too: only the watchdog can stop the pack now, and only if
    // the console stops its setpoints once it counts the link lost.
    pack.commands.store(false, Ordering::Relaxed);
    pack.back.store(false, Ordering::Relaxed);
    live.until("the link lost", 5.0, |c| c.link_lost).await;
    // The link counts as lost after 250 ms; the watchdog fires 100 ms after
    // the last setpoint: well within a second on a loaded machine.
    until_pack(&pack, Duration::from_secs(2), |s| s == PackState::Fault).await;
    let watchdog =
        pack.pack.lock().map(|p| p.bus.axes.iter().all(|a| a.errors & errors::WATCHDOG != 0)).unwrap_or(false);
    assert!(watchdog, "every motor carries its watchdog bit");
    live.quit().await;
}

/// A stop whose quick-stop is lost, resent and lost again until the console
/// gives up on it, leaves a pack armed that the console no longer is: the
/// console goes on stopping it (at most once a second) until it is down.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_pack_armed_without_the_console_is_quick_stopped() {
    let (mut live, pack) = armed().await;
    pack.commands.store(false, Ordering::Relaxed);
    live.char(' ');
    live.until("the stop unacknowledged", 3.0, |c| c.log.iter().any(|(_, m)| m.contains("did not acknowledge"))).await;
    assert_eq!(pack.state(), PackState::Armed, "every quick-stop was lost");
    pack.commands.store(true, Ordering::Relaxed);
    until_pack(&pack, Duration::from_secs(3), |s| s != PackState::Armed).await;
    assert!(live.console().log.iter().any(|(_, m)| m.contains("quick-stopping the pack")), "the console says why");
    live.quit().await;
}

/// A pack signing with another key, or speaking version 1, never comes up:
/// the console says why, once, in words an operator can act on.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_pack_with_another_key_or_version_is_explained() {
    for (wrong, expected) in [(true, "signed with another key"), (false, "protocol version 1")] {
        let (console_end, pack_end) = Channel::pair();
        let stop = Arc::new(AtomicBool::new(false));
        let s = stop.clone();
        std::thread::spawn(move || {
            let other = Signer::new(&Key::from_bytes([7; 32]));
            let mut pack = Pack::new(PackConfig::from_profile(&Profile::builtin().expect("valid")));
            while !s.load(Ordering::Relaxed) {
                std::thread::sleep(Duration::from_millis(1));
                let mut bytes = Vec::new();
                encode(&pack.telemetry(), &other, &mut bytes);
                if !wrong {
                    // The same frame as version 1 would begin it.
                    bytes[1] = 1;
                }
                if pack_end.tx.send(bytes).is_err() {
                    return;
                }
            }
        });
        let mut live = Live::start(Link::channel(console_end, &Key::unauthenticated()), 1000.0, None);
        live.until(expected, 3.0, |c| c.log.iter().any(|(_, m)| m.contains(expected))).await;
        let said = live.console().log.iter().filter(|(_, m)| m.contains(expected)).count();
        assert_eq!(said, 1, "said once");
        stop.store(true, Ordering::Relaxed);
        live.quit().await;
    }
}
