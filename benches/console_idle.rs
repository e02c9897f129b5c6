//! The console's CPU use while idle: the real binary (built-in mock pack, so
//! the 1 kHz stream, the simulated pack and the 20 Hz redraw all count) in a
//! 200x60 tmux terminal, its user and system time over ten seconds from
//! /proc. Needs tmux and Linux.

use std::process::Command;
use std::time::{Duration, Instant};

fn cpu_seconds(pid: &str) -> Option<f64> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    // Fields after the command name, which is in parentheses and may hold spaces.
    let rest = stat.rsplit_once(')')?.1;
    let fields: Vec<&str> = rest.split_whitespace().collect();
    let ticks: f64 = fields.get(11)?.parse::<f64>().ok()? + fields.get(12)?.parse::<f64>().ok()?;
    Some(ticks / 100.0)
}

/// The console's CPU use over ten seconds in a 200x60 tmux terminal, started
/// with `args`; `None` when tmux or /proc is not there.
fn measure(args: &str) -> Option<f64> {
    let socket = format!("tendon-idle-{}", std::process::id());
    let tmux = |args: &[&str]| Command::new("tmux").arg("-L").arg(&socket).args(args).output();
    let log = std::env::temp_dir().join("tendon-idle.log");
    let command = format!("{} --log {} {args}", env!("CARGO_BIN_EXE_tendon"), log.display());
    let started = tmux(&["new-session", "-d", "-s", "idle", "-x", "200", "-y", "60", &command]);
    if !started.is_ok_and(|o| o.status.success()) {
        return None;
    }
    std::thread::sleep(Duration::from_secs(2));
    let pid = tmux(&["display-message", "-p", "-t", "idle", "#{pane_pid}"])
        .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string())
        .unwrap_or_default();
    let before = cpu_seconds(&pid);
    let started = Instant::now();
    std::thread::sleep(Duration::from_secs(10));
    let after = cpu_seconds(&pid);
    let wall = started.elapsed().as_secs_f64();
    let _ = tmux(&["send-keys", "-t", "idle", "q"]);
    std::thread::sleep(Duration::from_millis(300));
    let _ = tmux(&["kill-server"]);
    Some(100.0 * (after? - before?) / wall)
}

fn main() {
    let show = |what: &str, percent: Option<f64>| match percent {
        Some(p) => println!("console idle, {what}: {p:.1}% of one core"),
        None => println!("console idle, {what}: skipped (needs tmux and /proc)"),
    };
    // The console alone, against a pack in another process (as against hardware).
    let port = 47_000 + std::process::id() % 1000;
    let pack = Command::new(env!("CARGO_BIN_EXE_tendon")).args(["mock", "--udp", &format!("127.0.0.1:{port}")]).spawn();
    if let Ok(mut pack) = pack {
        std::thread::sleep(Duration::from_millis(300));
        let link = format!("console --link udp://127.0.0.1:{port}");
        show("UDP to a mock pack in another process, not recording", measure(&format!("{link} --no-record")));
        let file = std::env::temp_dir().join("tendon-idle.mcap");
        // The console refuses to overwrite a recording: clear an interrupted run's.
        let _ = std::fs::remove_file(&file);
        show("the same, recording", measure(&format!("{link} --record {}", file.display())));
        let _ = std::fs::remove_file(file);
        let _ = pack.kill();
        let _ = pack.wait();
    }
    // What `cargo run --release` opens: the simulated pack runs inside the console.
    show("with the built-in mock pack simulated in-process, not recording", measure("console --no-record"));
}
