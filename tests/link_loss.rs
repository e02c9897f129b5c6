//! A link that fails one way: the pack still hears the console, but its
//! telemetry no longer arrives. The console must not keep the pack armed by
//! feeding its watchdog (docs/protocol.md, "What the console does").

mod common;

use common::live::{CutFile, Live};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use tendon::link::auth::{Key, Signer};
use tendon::link::protocol::{Frame, MOTION_ENABLED, Message, PackState, Setpoint, decode, encode, errors};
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
    /// Every setpoint that reached the pack, in order.
    setpoints: Arc<Mutex<Vec<Setpoint>>>,
}

impl OneWay {
    fn start(mut channel: Channel) -> OneWay {
        let pack = Arc::new(Mutex::new(Pack::new(PackConfig::from_profile(&Profile::builtin().expect("valid")))));
        let back = Arc::new(AtomicBool::new(true));
        let commands = Arc::new(AtomicBool::new(true));
        let stop = Arc::new(AtomicBool::new(false));
        let setpoints = Arc::new(Mutex::new(Vec::new()));
        let (p, b, c, s, heard) = (pack.clone(), back.clone(), commands.clone(), stop.clone(), setpoints.clone());
        std::thread::spawn(move || {
            let signer = Signer::unauthenticated();
            let start = Instant::now();
            while !s.load(Ordering::Relaxed) {
                std::thread::sleep(Duration::from_millis(1));
                let now = start.elapsed().as_secs_f64();
                let mut out = Vec::new();
                let Ok(mut pack) = p.lock() else { return };
                while let Ok(bytes) = channel.rx.try_recv() {
                    let decoded = decode(&bytes, &signer).ok();
                    if let Some(Frame { message: Message::Setpoint(s), .. }) = &decoded
                        && let Ok(mut heard) = heard.lock()
                    {
                        heard.push(*s);
                    }
                    let is_command = matches!(decoded, Some(f) if matches!(f.message, Message::Command { .. }));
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
        OneWay { pack, back, commands, stop, setpoints }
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

/// Issue 22, finding 9: with only the way back lost, the pack's watchdog is
/// fed by the setpoints, and on main the run went on until the link counted
/// as lost (the whole link timeout, up to 10 s then). Motion now holds once
/// the telemetry is older than the pack's watchdog time (100 ms, stream time
/// on the setpoints), and the stream says hold until the link counts as lost.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn with_only_the_way_back_lost_the_arm_stops_advancing_within_the_watchdog_time() {
    let (mut live, pack) = armed().await;
    let cut = CutFile::new("one-way");
    live.load(&cut.0).await;
    live.char('r');
    live.until("the run under way", 10.0, |c| c.sequence.as_ref().is_some_and(|r| r.clock > 1.0)).await;
    pack.back.store(false, Ordering::Relaxed);
    // Every telemetry frame the console took answered a setpoint up to this one.
    let cut_at = pack.setpoints.lock().expect("setpoints").last().map(|s| s.time_us).expect("setpoints came");
    live.until("the link lost", 5.0, |c| c.link_lost).await;
    let wire = pack.setpoints.lock().expect("setpoints").clone();
    let advanced = |w: &[Setpoint]| w[1].flags & MOTION_ENABLED != 0 && w[1].positions != w[0].positions;
    let before: Vec<&[Setpoint]> =
        wire.windows(2).filter(|w| w[1].time_us + 100_000 >= cut_at && w[1].time_us <= cut_at).collect();
    assert!(before.iter().any(|w| advanced(w)), "the arm was not moving when the way back was lost");
    let last = wire.windows(2).filter(|w| w[1].time_us > cut_at && advanced(w)).map(|w| w[1].time_us).next_back();
    let went_on_ms = last.map_or(0.0, |t| (t - cut_at) as f64 / 1e3);
    // 100 ms, and a tick or two for the last frame that came.
    assert!(
        went_on_ms <= 105.0,
        "the arm went on advancing for {went_on_ms:.1} ms of stream time after the way back was lost"
    );
    let held = wire.iter().filter(|s| s.time_us > cut_at && s.flags & MOTION_ENABLED == 0).count();
    assert!(held > 50, "{held} holds sent before the link counted as lost");
    let log = live.console().log.clone();
    let holding = log.iter().position(|(_, m)| m.starts_with("HOLDING: no telemetry for"));
    let lost = log.iter().position(|(_, m)| m.starts_with("link lost"));
    assert!(holding.is_some() && holding < lost, "the console says why it holds, before the link is lost: {log:?}");
    live.quit().await;
}

/// Issue 22, idle CPU: disarmed and still, with nothing to answer, the
/// stream holds at 50 a second (docs/protocol.md, "What the console does");
/// from the enable on, at its full rate (1 kHz here), before the pack arms.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_stream_holds_at_50_a_second_while_idle_and_runs_at_full_rate_from_the_enable() {
    let (console_end, pack_end) = Channel::pair();
    let pack = OneWay::start(pack_end);
    let mut live = Live::start(Link::channel(console_end, &Key::unauthenticated()), 1000.0, None);
    live.until("telemetry", 5.0, |c| c.pack.is_some()).await;
    tokio::time::sleep(Duration::from_millis(300)).await;
    let count = |pack: &OneWay| pack.setpoints.lock().map(|s| s.len()).unwrap_or(0);
    let (before, at) = (count(&pack), Instant::now());
    tokio::time::sleep(Duration::from_secs(1)).await;
    let idle = (count(&pack) - before) as f64 / at.elapsed().as_secs_f64();
    assert!((30.0..=70.0).contains(&idle), "{idle:.0} setpoints a second while idle");
    live.char('A');
    live.until("armed", 5.0, |c| c.armed()).await;
    let (before, at) = (count(&pack), Instant::now());
    tokio::time::sleep(Duration::from_millis(500)).await;
    let armed = (count(&pack) - before) as f64 / at.elapsed().as_secs_f64();
    assert!(armed > 600.0, "{armed:.0} setpoints a second while armed");
    // The stream was at full rate before the pack armed (from the enable),
    // and stayed there: the last idle gap between setpoints comes before the
    // first enabled one.
    let wire = pack.setpoints.lock().expect("setpoints").clone();
    let armed_at = wire.iter().position(|s| s.flags & MOTION_ENABLED != 0).expect("an enabled setpoint");
    let gaps: Vec<u64> = wire.windows(2).map(|w| w[1].time_us - w[0].time_us).collect();
    let last_idle = gaps.iter().rposition(|&g| g >= 15_000).expect("idle gaps");
    assert!(
        last_idle + 1 < armed_at,
        "the stream was still idle when the pack armed: {:?}",
        &gaps[last_idle.saturating_sub(3)..]
    );
    live.quit().await;
}

/// A disarm whose disable is lost, resent and lost again until the console
/// gives up on it, leaves a pack armed that the console no longer is: the
/// console goes on stopping it (at most once a second) until it is down.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_pack_armed_without_the_console_is_quick_stopped() {
    let (mut live, pack) = armed().await;
    pack.commands.store(false, Ordering::Relaxed);
    live.char('D');
    live.until("the disarm unacknowledged", 3.0, |c| c.log.iter().any(|(_, m)| m.contains("did not acknowledge")))
        .await;
    assert_eq!(pack.state(), PackState::Armed, "every disable was lost");
    pack.commands.store(true, Ordering::Relaxed);
    until_pack(&pack, Duration::from_secs(3), |s| s != PackState::Armed).await;
    assert!(live.console().log.iter().any(|(_, m)| m.contains("quick-stopping the pack")), "the console says why");
    live.quit().await;
}

/// A stop whose every command frame is lost still reaches the pack: the
/// setpoints after it carry the console's E-STOP latch, and the pack
/// quick-stops on the first it takes (docs/protocol.md, "E-STOP").
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_stop_reaches_the_pack_with_every_command_lost() {
    let (live, pack) = armed().await;
    pack.commands.store(false, Ordering::Relaxed);
    live.char(' ');
    until_pack(&pack, Duration::from_millis(500), |s| s != PackState::Armed).await;
    assert_ne!(pack.state(), PackState::Armed, "the pack is still armed with the console stopped");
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
