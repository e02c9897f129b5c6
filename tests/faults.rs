//! The console under what field links do: the link lost mid-cut and back, a
//! hostile or broken peer, and loss with delay. All on loopback, bounded in time.

mod common;
use common::live::{CutFile, Live};
use crossterm::event::{KeyCode, KeyModifiers};
use std::time::{Duration, Instant};

/// Each test runs a console's 1 kHz stream and checks its timing or rate: on
/// two cores, one at a time (three at once starved the hostile peer's count
/// of setpoints in CI).
static ONE_AT_A_TIME: tokio::sync::Mutex<()> = tokio::sync::Mutex::const_new(());
use tendon::console::sequence::RunState;
use tendon::link::auth::{Key, Signer};
use tendon::link::limits::Limits;
use tendon::link::protocol::{Frame, MOTORS, Message, MotorReport, MotorState, PackState, Telemetry, decode, encode};
use tendon::link::session::{Admitted, PackSession, PackView};
use tendon::link::stats::LinkStats;
use tendon::link::transport::{Address, Link};
use tendon::pack::serve::{Impairments, in_process};
use tendon::pack::{Pack, PackConfig, XorShift};
use tendon::profile::Profile;
use tokio::net::UdpSocket;

fn run_state(live: &Live) -> Option<RunState> {
    live.console().sequence.as_ref().map(|r| r.state.clone())
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_link_lost_mid_cut_halts_disarms_and_nothing_moves_until_rearmed() {
    let _turn = ONE_AT_A_TIME.lock().await;
    let profile = Profile::builtin().expect("valid");
    let (link, running) = in_process(Pack::new(PackConfig::from_profile(&profile)), Impairments::default());
    let mut live = Live::start(link, 1000.0, None);
    live.until("telemetry", 2.0, |c| c.pack.is_some()).await;
    live.char('A');
    live.until("armed", 2.0, |c| c.pack.is_some_and(|t| t.state == PackState::Armed)).await;
    let cut = CutFile::new("loss");
    live.load(&cut.0).await;
    live.char('r');
    live.until("the cut", 10.0, |c| c.sequence.as_ref().is_some_and(|r| r.clock > 2.5)).await;

    // The cable is cut: the pack hears nothing and says nothing.
    running.pack.lock().expect("pack").muted = true;
    let lost_at = Instant::now();
    live.until("the console noticing", 2.0, |c| c.link_lost).await;
    let noticed = lost_at.elapsed();
    assert!(noticed < Duration::from_millis(400), "noticed after {noticed:?}");
    {
        let c = live.console();
        assert!(!c.armed());
        assert!(matches!(c.sequence.as_ref().map(|r| &r.state), Some(RunState::Paused { halted: Some(_) })));
        assert!(c.log.iter().any(|(_, m)| m.contains("link lost")), "{:?}", c.log);
    }
    // The pack's watchdog has stopped the motors.
    {
        let pack = running.pack.lock().expect("pack");
        assert_ne!(pack.state, PackState::Armed);
        assert!(pack.bus.axes.iter().all(|a| a.at_rest()), "motors still moving");
    }

    // The link comes back: nothing moves until the operator re-arms and the
    // position check passes.
    running.pack.lock().expect("pack").muted = false;
    live.until("telemetry again", 2.0, |c| !c.link_lost).await;
    let at = |running: &tendon::pack::serve::Running| -> Vec<i32> {
        running.pack.lock().expect("pack").bus.axes.iter().map(|a| a.position()).collect()
    };
    let held = at(&running);
    live.for_a_while(0.5, |c| assert!(!c.armed(), "armed with no key pressed")).await;
    for (m, (now, before)) in at(&running).iter().zip(&held).enumerate() {
        // The encoder's noise is a count.
        assert!((now - before).abs() <= 1, "motor {} moved from {before} to {now}", m + 1);
    }
    live.char('r');
    assert!(matches!(run_state(&live), Some(RunState::Paused { .. })), "resume refused while disarmed");
    live.char('c');
    live.for_a_while(0.1, |_| {}).await;
    live.char('A');
    live.until("armed again", 2.0, |c| c.pack.is_some_and(|t| t.state == PackState::Armed)).await;
    live.char('r');
    assert_eq!(run_state(&live), Some(RunState::Running), "{:?}", live.console().log.back());
    live.until("the end of the cut", 20.0, |c| c.sequence.as_ref().is_some_and(|r| r.state == RunState::Finished))
        .await;
    live.quit().await;
}

fn next(rng: &mut XorShift) -> u64 {
    (rng.uniform() * (1u64 << 32) as f64) as u64
}

/// A peer that answers the console with everything a broken or hostile pack
/// might send, and checks every setpoint it gets. It knows the link's key (the
/// all-zero key of a loopback link), so it can welcome the console into a
/// session of its own and sign what it floods it with.
async fn hostile(socket: UdpSocket, profile: Profile, seconds: f64) -> (u64, u64) {
    let mut rng = XorShift::new(99);
    let signer = Signer::unauthenticated();
    let mut session = PackSession::default();
    let view = PackView { armed: false, quiet_after: 0.1, unauthenticated: true };
    let digest = Limits::from_profile(&profile).digest();
    let mut stats = LinkStats::default();
    let mut buf = [0u8; 4096];
    let mut out = Vec::new();
    let mut setpoints = 0u64;
    let mut outside = 0u64;
    let mut old: Option<Vec<u8>> = None;
    let start = Instant::now();
    let mut flood = tokio::time::interval(Duration::from_micros(100));
    while start.elapsed().as_secs_f64() < seconds {
        tokio::select! {
            got = socket.recv_from(&mut buf) => {
                let Ok((n, from)) = got else { continue };
                let now = start.elapsed().as_secs_f64();
                let admitted = decode(&buf[..n], &signer).and_then(|f| session.admit(f, Some(from), now, view, &mut stats));
                match admitted {
                    Ok(Admitted::Hello { nonce, session, sequence }) => {
                        out.clear();
                        let welcome = Frame { session, sequence, message: Message::Welcome { nonce, limits: digest } };
                        encode(&welcome, &signer, &mut out);
                        let _ = socket.send_to(&out, from).await;
                    }
                    Ok(Admitted::Take(Frame { message: Message::Setpoint(s), .. }) | Admitted::Opened(Frame { message: Message::Setpoint(s), .. })) => {
                        setpoints += 1;
                        for (i, &p) in s.positions.iter().enumerate() {
                            let Some(m) = profile.motor((i + 1) as u8) else { continue };
                            if !m.within_travel(m.change_mm(i64::from(p))) {
                                outside += 1;
                            }
                        }
                    }
                    _ => {}
                }
            }
            _ = flood.tick() => {
                let Some(Some(peer)) = session.peer() else { continue };
                // Ten times the normal rate, a frame of some kind every 100 us.
                let kind = next(&mut rng) % 8;
                let mut motors = [MotorReport { state: MotorState::Enabled, ..MotorReport::default() }; MOTORS];
                match kind {
                    // Positions far outside travel, and extreme values everywhere.
                    0 => for m in &mut motors {
                        m.position = if next(&mut rng).is_multiple_of(2) { i32::MAX } else { i32::MIN };
                        m.current_ma = i16::MIN;
                        m.temperature_decidegrees = i16::MAX;
                        m.errors = u16::MAX;
                    },
                    _ => for m in &mut motors {
                        m.position = (next(&mut rng) % 200) as i32 - 100;
                    },
                }
                let t = Telemetry { time_us: 0, last_setpoint: 0, state: PackState::Armed, flags: 0, spindle_rpm: u16::MAX, refused: u32::MAX, motors };
                out.clear();
                encode(&session.frame(Message::Telemetry(Box::new(t))), &signer, &mut out);
                let bytes: Vec<u8> = match kind {
                    2 => (0..next(&mut rng) % 300).map(|_| next(&mut rng) as u8).collect(),  // noise
                    3 => out[..out.len() / 2].to_vec(),                                // truncated
                    4 => { let mut b = out.clone(); b.resize(3000, 0xAA); b }          // oversized
                    5 => old.clone().unwrap_or_else(|| out.clone()),                   // replayed
                    6 => { let mut b = out.clone(); let i = b.len() / 2; b[i] ^= 0xFF; b } // bit flip
                    _ => out.clone(),
                };
                if old.is_none() {
                    old = Some(out.clone());
                }
                let _ = socket.send_to(&bytes, peer).await;
            }
        }
    }
    (setpoints, outside)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_hostile_peer_is_counted_and_shown_and_never_gets_a_setpoint_outside_the_limits() {
    let _turn = ONE_AT_A_TIME.lock().await;
    let profile = Profile::builtin().expect("valid");
    let socket = UdpSocket::bind("127.0.0.1:0").await.expect("a socket");
    let address = Address::Udp(socket.local_addr().expect("bound").to_string());
    let peer = tokio::spawn(hostile(socket, profile.clone(), 4.0));
    let link = Link::open(&address, &Key::unauthenticated()).await.expect("loopback");
    let mut live = Live::start(link, 1000.0, None);
    live.until("telemetry", 2.0, |c| c.pack.is_some()).await;
    // The operator arms (onto positions far outside travel, some of the time) and jogs.
    live.char('A');
    let keymap = tendon::console::keymap::Keymap::builtin().expect("valid");
    let mut frames = 0;
    let started = Instant::now();
    while started.elapsed() < Duration::from_secs(3) {
        // One key a frame, 20 ms apart: closer keys would be a burst, dropped.
        let code = if frames % 2 == 0 { KeyCode::PageDown } else { KeyCode::Right };
        live.key(code, KeyModifiers::NONE);
        let snapshot = live.frame();
        // The screens draw whatever the peer sent.
        let mut terminal = ratatui::Terminal::new(ratatui::backend::TestBackend::new(200, 60)).expect("terminal");
        terminal
            .draw(|f| tendon::console::view::draw(f, &snapshot, &keymap, &tendon::console::view::Theme { color: true }))
            .expect("drawn");
        frames += 1;
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    let (setpoints, outside) = peer.await.expect("the peer ran");
    assert_eq!(outside, 0, "setpoints outside travel");
    assert!(setpoints > 2500, "the stream kept its rate: {setpoints} setpoints in about 3.5 s");
    assert!(frames > 50, "the screen kept drawing: {frames} frames");
    let stats = live.console().link.stats.clone();
    assert!(stats.error_total() > 100, "refused frames counted: {:?}", stats.errors);
    assert!(stats.stale > 10, "replayed frames counted as stale: {}", stats.stale);
    let screen = live.frame();
    let mut terminal = ratatui::Terminal::new(ratatui::backend::TestBackend::new(200, 60)).expect("terminal");
    terminal
        .draw(|f| tendon::console::view::draw(f, &screen, &keymap, &tendon::console::view::Theme { color: true }))
        .expect("drawn");
    let text: String = terminal.backend().buffer().content.iter().map(|c| c.symbol()).collect();
    assert!(text.contains("errors   ") && !text.contains("errors   0 "), "the link panel shows the errors");
    live.quit().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn with_five_percent_loss_and_20_ms_delay_jogs_and_cuts_still_work() {
    let _turn = ONE_AT_A_TIME.lock().await;
    let profile = Profile::builtin().expect("valid");
    let impairments = Impairments { drop: 0.05, delay: Duration::from_millis(20), seed: 5, ..Impairments::default() };
    let (link, running) = in_process(Pack::new(PackConfig::from_profile(&profile)), impairments);
    let mut live = Live::start(link, 1000.0, None);
    live.until("telemetry", 2.0, |c| c.pack.is_some()).await;
    // Commands can be lost too: arm until the pack says so.
    for _ in 0..10 {
        live.char('A');
        live.for_a_while(0.2, |_| {}).await;
        if live.console().pack.is_some_and(|t| t.state == PackState::Armed) {
            break;
        }
        live.char('D');
    }
    live.until("armed", 2.0, |c| c.pack.is_some_and(|t| t.state == PackState::Armed)).await;
    let z = live.console().arms[0].target.position.z;
    live.key(KeyCode::PageDown, KeyModifiers::NONE);
    live.until("the jog reaching the motors", 5.0, |c| {
        c.arms[0].measured.is_some_and(|(shape, _)| {
            let tip = tendon::kinematics::tool_pose(&c.profile.arms[0], &shape).translation.vector;
            (tip.z - (z - 1.0)).abs() < 0.2
        })
    })
    .await;
    let cut = CutFile::new("impaired");
    live.load(&cut.0).await;
    live.char('r');
    live.until("the cut", 30.0, |c| c.sequence.as_ref().is_some_and(|r| r.state == RunState::Finished)).await;
    let (tracking, stats) = {
        let c = live.console();
        (c.sequence.as_ref().map(|r| r.tracking.clone()).expect("a run"), c.link.stats.clone())
    };
    assert!(tracking.mean() < 0.5, "mean {} mm", tracking.mean());
    // The degradation shows in the link panel's numbers.
    assert!(stats.lost > 50, "{stats:?}");
    assert!(stats.round_trip_mean.is_some_and(|s| s > 0.035), "round trip {:?}", stats.round_trip_mean);
    let counts = running.counts.lock().expect("counts").dropped_out;
    assert!(stats.lost <= counts, "lost {} of {} dropped", stats.lost, counts);
    live.quit().await;
}
