//! `tendon pack` on 20 simulated DYNAMIXEL servos (issue 14): the pack's CPU
//! at its full bus cycle rate, and key to servo goal write.
//!
//! The simulated bus (a pty and its thread) runs in this process; the pack is
//! the built binary in its own process (`CARGO_BIN_EXE_tendon`, which Cargo
//! sets for benches as for integration tests), on
//! `profiles/ma2023-dynamixel.toml`, over UDP loopback without a key.
//!
//! CPU: this process is the console (the project's `Link`), arms the pack once
//! it has checked its servos, and streams 1 kHz setpoints (the console's
//! default rate) that move every cable motor in a slow sine, well within its
//! travel, speed and acceleration; for 10 s it reads the pack's utime + stime
//! from /proc and the bus's instruction count (two a cycle once armed: the
//! sync read of the servos' state, the sync write of their goals).
//!
//! Key to goal: the console's real controller (its own thread and runtime),
//! keys sent as the terminal sends them, 1 mm x jogs of the left arm. A UDP
//! relay in this process stands between console and pack and stamps each
//! setpoint as it passes (one extra loopback hop); the simulated servos stamp
//! the first instruction that changes their Goal Position(116). Each sample
//! waits for the arm to settle and a pseudo-random part of a setpoint period.

use crossterm::event::{KeyCode, KeyEvent, KeyModifiers};
use std::io::BufRead;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use tendon::console::keymap::Keymap;
use tendon::console::run::{Input, Settings, start};
use tendon::console::state::Console;
use tendon::dynamixel::sim::SimServo;
use tendon::dynamixel::simbus::{self, SimBus};
use tendon::link::auth::{Key, Signer};
use tendon::link::protocol::{self, MOTION_ENABLED, MOTORS, Message, PackState, Reply, Setpoint};
use tendon::link::transport::{Address, Link};
use tendon::profile::Profile;
use tokio::net::UdpSocket;
use tokio::sync::mpsc;

const BAUDS: [u32; 2] = [1_000_000, 4_000_000];
const CPU_SECONDS: f64 = 10.0;
const SAMPLES: usize = 200;
/// The cable motors (the gripper's included); motor 20 is the spindle.
const CABLES: usize = 19;
/// The sine: 150 counts (2.3 mm of cable on a 10 mm drum) at 0.5 Hz, 470
/// counts/s at most; the slowest motor may go 1086 counts/s.
const AMPLITUDE: f64 = 150.0;
const FREQUENCY_HZ: f64 = 0.5;

fn profile_path() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("profiles/ma2023-dynamixel.toml")
}

/// The servos the profile names: 19 XM430-W350 winches and the XM430-W210 spindle.
fn bus(baud: u32) -> SimBus {
    let mut servos: Vec<SimServo> = (1..=19).map(|id| SimServo::new(1020, id)).collect();
    servos.push(SimServo::new(1030, 20));
    simbus::spawn(servos, baud).expect("a pty")
}

/// `tendon pack` on `bus`; terminated (SIGTERM, so it takes the torque off) on drop.
struct PackProcess {
    child: Child,
    address: String,
}

impl PackProcess {
    fn start(bus: &SimBus, baud: u32) -> PackProcess {
        let mut child = Command::new(env!("CARGO_BIN_EXE_tendon"))
            .args(["pack", "--udp", "127.0.0.1:0", "--profile"])
            .arg(profile_path())
            .arg("--bus")
            .arg(format!("dynamixel:{}@{baud}", bus.path().display()))
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .expect("tendon pack starts");
        let mut lines = std::io::BufReader::new(child.stdout.take().expect("stdout")).lines();
        let address = loop {
            let line = lines.next().expect("the pack says where it listens").expect("a line");
            if let Some((_, at)) = line.split_once("listening on udp://") {
                break at.trim().to_string();
            }
        };
        // Whatever else it says, read, so that it never blocks on a full pipe.
        std::thread::spawn(move || for _ in lines {});
        PackProcess { child, address }
    }

    fn pid(&self) -> String {
        self.child.id().to_string()
    }
}

impl Drop for PackProcess {
    fn drop(&mut self) {
        let _ = Command::new("kill").args(["-TERM", &self.pid()]).status();
        let _ = self.child.wait();
    }
}

/// utime + stime of a process, s. /proc counts in USER_HZ, 100 on Linux.
fn cpu_seconds(pid: &str) -> Option<f64> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    let after = stat.rsplit_once(')')?.1;
    let fields: Vec<&str> = after.split_whitespace().collect();
    let ticks: f64 = fields.get(11)?.parse::<f64>().ok()? + fields.get(12)?.parse::<f64>().ok()?;
    Some(ticks / 100.0)
}

fn percentile(sorted: &[f64], p: f64) -> f64 {
    sorted.get(((sorted.len().max(1) - 1) as f64 * p).round() as usize).copied().unwrap_or(f64::NAN)
}

fn main() {
    if std::env::args().any(|a| a == "--list") {
        return;
    }
    let runtime =
        tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build().expect("a runtime");
    println!("tendon pack on 20 simulated DYNAMIXEL servos, profiles/ma2023-dynamixel.toml, UDP loopback");
    for baud in BAUDS {
        runtime.block_on(cpu(baud));
    }
    for baud in BAUDS {
        runtime.block_on(key_to_goal(baud));
    }
}

/// Enable until the pack accepts it (it refuses until its servos are
/// checked); the latest telemetry (arming moves nothing).
async fn arm(link: &mut Link) -> Box<protocol::Telemetry> {
    let start = Instant::now();
    let mut latest = None;
    let mut last_reply = None;
    loop {
        assert!(
            start.elapsed() < Duration::from_secs(20),
            "the pack never accepted Enable: {last_reply:?}, telemetry {}",
            latest.is_some()
        );
        // The first enable after the pack starts needs a zero (its servos
        // lose their turns over a restart); once checked, set zero is taken.
        link.send(Message::command(protocol::Command::SetZero, 0)).await.expect("sent");
        link.send(Message::command(protocol::Command::Enable, 0)).await.expect("sent");
        let asked = Instant::now();
        while asked.elapsed() < Duration::from_millis(200) {
            match link.recv(Duration::from_millis(20)).await {
                Ok(Some(frame)) => match frame.message {
                    Message::Telemetry(t) => latest = Some(t),
                    // The enable's answer, not the set zero's.
                    Message::Ack { reply, command, .. } if command == protocol::Command::Enable as u8 => {
                        last_reply = Some(reply)
                    }
                    _ => {}
                },
                Ok(None) => {}
                Err(e) => panic!("the link: {e}"),
            }
            // Armed: the watchdog's clock runs, and setpoints must follow at once.
            if last_reply == Some(Reply::Accepted)
                && let Some(t) = latest.take()
            {
                return t;
            }
        }
    }
}

/// The pack's CPU while this process streams setpoints at 1 kHz.
async fn cpu(baud: u32) {
    let bus = bus(baud);
    let pack = PackProcess::start(&bus, baud);
    let pid = pack.pid();
    let mut link = Link::open(&Address::Udp(pack.address.clone()), &Key::unauthenticated()).await.expect("open");
    link.connect(Duration::from_secs(5)).await.expect("a session with the pack");
    let armed_at = Instant::now();
    let first = arm(&mut link).await;
    let ready_s = armed_at.elapsed().as_secs_f64();
    let base: [i32; MOTORS] = std::array::from_fn(|i| first.motors[i].position);
    let mut tick = tokio::time::interval(Duration::from_millis(1));
    let (mut low, mut high) = (i32::MAX, i32::MIN);
    let mut last_state = first.state;
    let mut faults = 0u16;
    let mut telemetry = 0u64;
    let mut left_armed = None;
    let start = Instant::now();
    let (p0, s0, seen0) = (cpu_seconds(&pid).expect("cpu"), cpu_seconds("self").expect("cpu"), bus.seen());
    while start.elapsed().as_secs_f64() < CPU_SECONDS {
        tick.tick().await;
        let t = start.elapsed().as_secs_f64();
        let offset = (AMPLITUDE * (std::f64::consts::TAU * FREQUENCY_HZ * t).sin()).round() as i32;
        let mut positions = base;
        for p in positions.iter_mut().take(CABLES) {
            *p += offset;
        }
        let s = Setpoint { time_us: (t * 1e6) as u64, positions, spindle_rpm: 0, flags: MOTION_ENABLED };
        link.send(Message::Setpoint(s)).await.expect("sent");
        while let Ok(Some(frame)) = link.recv(Duration::ZERO).await {
            if let Message::Telemetry(t) = frame.message {
                telemetry += 1;
                if t.state != PackState::Armed && left_armed.is_none() {
                    left_armed = Some(start.elapsed().as_secs_f64());
                }
                last_state = t.state;
                low = low.min(t.motors[0].position - base[0]);
                high = high.max(t.motors[0].position - base[0]);
                faults |= t.motors.iter().take(CABLES).fold(0, |e, m| e | (m.errors & protocol::errors::FAULTS));
            }
        }
    }
    let wall = start.elapsed().as_secs_f64();
    let pack_cpu = (cpu_seconds(&pid).expect("cpu") - p0) / wall;
    let self_cpu = (cpu_seconds("self").expect("cpu") - s0) / wall;
    let instructions = (bus.seen().instructions - seen0.instructions) as f64 / wall;
    let _ = link.send(Message::command(protocol::Command::Disable, 0)).await;
    drop(pack);
    println!(
        "pack CPU at {} Mbps, 1 kHz setpoints for {wall:.1} s (Enable accepted {ready_s:.1} s after the session opened): \
         {:.1}% of one core (target < 10%); bus {:.0} cycles/s ({instructions:.0} instructions/s); \
         this process (simulated bus + console) {:.1}%; motor 1 swept {low}..{high} counts, \
         {telemetry} telemetry frames, pack {last_state:?} at the end (left Armed at {left_armed:?} s), fault bits {faults:#x}",
        baud / 1_000_000,
        pack_cpu * 100.0,
        instructions / 2.0,
        self_cpu * 100.0,
    );
}

type Arrival = (Instant, [i32; MOTORS]);

/// Console <-> pack, datagram for datagram; each setpoint's arrival goes to `arrivals`.
async fn relay(console_side: UdpSocket, pack: String, arrivals: mpsc::UnboundedSender<Arrival>) {
    let pack_side = Arc::new(UdpSocket::bind("127.0.0.1:0").await.expect("a socket"));
    pack_side.connect(&pack).await.expect("the pack's address");
    let console_side = Arc::new(console_side);
    let peer: Arc<Mutex<Option<SocketAddr>>> = Arc::default();
    {
        let (pack_side, console_side, peer) = (pack_side.clone(), console_side.clone(), peer.clone());
        tokio::spawn(async move {
            let mut datagram = [0u8; 2048];
            while let Ok(n) = pack_side.recv(&mut datagram).await {
                let to = *peer.lock().expect("peer");
                if let Some(to) = to {
                    let _ = console_side.send_to(&datagram[..n], to).await;
                }
            }
        });
    }
    let signer = Signer::unauthenticated();
    let mut datagram = [0u8; 2048];
    while let Ok((n, from)) = console_side.recv_from(&mut datagram).await {
        let at = Instant::now();
        *peer.lock().expect("peer") = Some(from);
        let _ = pack_side.send(&datagram[..n]).await;
        if let Ok(frame) = protocol::decode(&datagram[..n], &signer)
            && let Message::Setpoint(s) = frame.message
        {
            let _ = arrivals.send((at, s.positions));
        }
    }
}

/// Key to the first Goal Position write that carries its effect.
async fn key_to_goal(baud: u32) {
    let bus = bus(baud);
    let pack = PackProcess::start(&bus, baud);
    let console_side = UdpSocket::bind("127.0.0.1:0").await.expect("a socket");
    let address = Address::Udp(console_side.local_addr().expect("bound").to_string());
    let (arrivals_tx, mut arrivals) = mpsc::unbounded_channel();
    tokio::spawn(relay(console_side, pack.address.clone(), arrivals_tx));
    let profile = Profile::load(&profile_path()).expect("the shipped profile is valid");
    let settings = Settings {
        period: Duration::from_millis(1),
        timeout: Duration::from_millis(250),
        keymap: Keymap::builtin().expect("valid"),
    };
    let handle = start(Console::new(profile), settings, None, None, move || async move {
        Ok((Link::open_polled(&address, &Key::unauthenticated()).await?, ()))
    })
    .expect("the controller starts");
    let press = |code, modifiers| {
        handle.send(Input::key(KeyEvent::new(code, modifiers)));
    };
    // Arm as an operator would: again until the pack has checked its servos.
    let start_at = Instant::now();
    while !handle.latest().console.armed() {
        assert!(start_at.elapsed() < Duration::from_secs(20), "the console never armed the pack");
        // Set zero (shift-z twice), as the pack asks before its first arm.
        // Apart, as a hand presses them: closer keys are a burst, dropped.
        press(KeyCode::Char('Z'), KeyModifiers::SHIFT);
        tokio::time::sleep(Duration::from_millis(60)).await;
        press(KeyCode::Char('Z'), KeyModifiers::SHIFT);
        tokio::time::sleep(Duration::from_millis(100)).await;
        press(KeyCode::Char('A'), KeyModifiers::SHIFT);
        tokio::time::sleep(Duration::from_millis(300)).await;
    }
    // Bend a little first: a straight arm at full reach can only come in.
    for _ in 0..5 {
        press(KeyCode::PageDown, KeyModifiers::NONE);
        tokio::time::sleep(Duration::from_millis(60)).await;
    }
    let take_goals = || bus.with(|st| st.servos.iter_mut().filter_map(|s| s.take_goal_changed()).min());
    let (mut to_goal, mut to_wire, mut wire_to_goal) = (Vec::new(), Vec::new(), Vec::new());
    let (mut refused, mut no_goal) = (0, 0);
    let mut phase: u64 = 0x9E37_79B9_7F4A_7C15;
    for i in 0..SAMPLES {
        // Settled: twenty setpoints in a row alike, and the goals written.
        let mut last = [i32::MIN; MOTORS];
        let mut same = 0;
        while same < 20 || handle.latest().console.arms[0].moving.is_some() {
            let (_, positions) = arrivals.recv().await.expect("the relay runs");
            same = if positions == last { same + 1 } else { 0 };
            last = positions;
        }
        phase ^= phase << 13;
        phase ^= phase >> 7;
        phase ^= phase << 17;
        let until = Instant::now() + Duration::from_micros(phase % 1000);
        while Instant::now() < until {
            std::hint::spin_loop();
        }
        while arrivals.try_recv().is_ok() {}
        take_goals();
        let code = if i % 2 == 0 { KeyCode::Right } else { KeyCode::Left };
        let pressed = Instant::now();
        press(code, KeyModifiers::NONE);
        let on_wire = loop {
            let Ok(Some((at, positions))) = tokio::time::timeout(Duration::from_millis(100), arrivals.recv()).await
            else {
                break None;
            };
            if positions != last {
                break Some(at);
            }
        };
        let Some(on_wire) = on_wire else {
            refused += 1;
            continue;
        };
        // The servos stamp the moment; this loop only has to look after it.
        let goal = loop {
            if let Some(at) = take_goals().filter(|at| *at > pressed) {
                break Some(at);
            }
            if pressed.elapsed() > Duration::from_millis(200) {
                break None;
            }
            tokio::time::sleep(Duration::from_micros(200)).await;
        };
        let Some(goal) = goal else {
            no_goal += 1;
            continue;
        };
        let ms = |d: Duration| d.as_secs_f64() * 1e3;
        to_goal.push(ms(goal - pressed));
        to_wire.push(ms(on_wire - pressed));
        wire_to_goal.push(ms(goal.saturating_duration_since(on_wire)));
    }
    drop(handle);
    drop(pack);
    for v in [&mut to_goal, &mut to_wire, &mut wire_to_goal] {
        v.sort_by(f64::total_cmp);
    }
    let line = |name: &str, v: &[f64]| {
        println!(
            "  {name:<34} p50 {:6.3} ms  p90 {:6.3} ms  p99 {:6.3} ms  max {:6.3} ms",
            percentile(v, 0.5),
            percentile(v, 0.9),
            percentile(v, 0.99),
            v.last().copied().unwrap_or(f64::NAN)
        );
    };
    println!(
        "key to servo goal write at {} Mbps, {} jogs of 1 mm ({refused} refused, {no_goal} without a goal write):",
        baud / 1_000_000,
        to_goal.len()
    );
    line("key -> Goal Position written", &to_goal);
    line("key -> setpoint on the wire (relay)", &to_wire);
    line("setpoint -> Goal Position written", &wire_to_goal);
}
