//! CPU cost of the UDP link at its working rate. Target (issue 4): 1 kHz
//! setpoints with telemetry back at 1 kHz under 10% of one core on each side.
//! The pack is `tendon mock --key` in its own process; the console side is this
//! one, on a single-threaded runtime; both sign and check every frame with the
//! same key. CPU time is read from /proc (Linux).

use std::io::BufRead;
use std::time::{Duration, Instant};
use tendon::link::auth::Key;
use tendon::link::protocol::{Command, MOTION_ENABLED, MOTORS, Message, Setpoint};
use tendon::link::transport::Link;

/// utime + stime of a process, s.
fn cpu_seconds(pid: &str) -> Option<f64> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    // The command name may hold spaces; the fields after its closing parenthesis are fixed.
    let after = stat.rsplit_once(')')?.1;
    let fields: Vec<&str> = after.split_whitespace().collect();
    let ticks: f64 = fields.get(11)?.parse::<f64>().ok()? + fields.get(12)?.parse::<f64>().ok()?;
    Some(ticks / 100.0)
}

fn main() {
    if std::env::args().any(|a| a == "--list") {
        return;
    }
    let dir = std::env::temp_dir().join(format!("tendon-link-cpu-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("a temporary directory");
    let key_file = dir.join("link.key");
    let _ = std::fs::remove_file(&key_file);
    let key = Key::generate(&key_file).expect("a key");
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_tendon"))
        .args(["mock", "--udp", "127.0.0.1:0", "--key"])
        .arg(&key_file)
        .stdout(std::process::Stdio::piped())
        .spawn()
        .expect("tendon mock starts");
    let mut lines = std::io::BufReader::new(child.stdout.take().expect("stdout"));
    let mut first = String::new();
    lines.read_line(&mut first).expect("it says where it listens");
    let address = first.trim().rsplit(' ').next().expect("address").to_string();
    let pid = child.id().to_string();
    let runtime = tokio::runtime::Builder::new_current_thread().enable_all().build().expect("runtime");
    let seconds = 10.0;
    let (console_cpu, pack_cpu, received) = runtime.block_on(async {
        let mut link = Link::open(&address.parse().expect("address"), &key).await.expect("open");
        link.connect(Duration::from_secs(2)).await.expect("a session with the pack");
        link.send(Message::command(Command::Enable, 0)).await.expect("sent");
        let mut tick = tokio::time::interval(Duration::from_millis(1));
        let start = Instant::now();
        let (c0, p0) = (cpu_seconds("self").expect("cpu"), cpu_seconds(&pid).expect("cpu"));
        let mut k = 0i32;
        while start.elapsed().as_secs_f64() < seconds {
            tick.tick().await;
            k += 1;
            let mut positions = [0; MOTORS];
            positions[0] = k % 1000;
            let s = Setpoint { time_us: 0, positions, spindle_rpm: 0, flags: MOTION_ENABLED };
            link.send(Message::Setpoint(s)).await.expect("sent");
            while let Ok(Some(_)) = link.recv(Duration::ZERO).await {}
        }
        let wall = start.elapsed().as_secs_f64();
        let c = (cpu_seconds("self").expect("cpu") - c0) / wall;
        let p = (cpu_seconds(&pid).expect("cpu") - p0) / wall;
        (c, p, (link.stats.received, link.stats.error_total()))
    });
    let _ = child.kill();
    let _ = child.wait();
    let _ = std::fs::remove_dir_all(&dir);
    let (received, refused) = received;
    println!(
        "signed udp link at 1 kHz for {seconds} s: console {:.1}% of one core, pack {:.1}% of one core; {} telemetry frames back ({:.0}/s), {refused} refused",
        console_cpu * 100.0,
        pack_cpu * 100.0,
        received,
        received as f64 / seconds
    );
}
