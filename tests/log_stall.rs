//! Issue 22, finding 8: a log file that blocks does not delay the E-stop.
//! The real binary in tmux logs into a named pipe whose reader stops reading
//! once the console is armed; the pipe is then filled, so that every write to
//! it blocks. The stop key's quick-stop must still reach the pack at once
//! (not its watchdog, which a stalled stream would leave to stop it), and the
//! console must still quit.

use std::io::{Read, Write};
use std::os::unix::fs::OpenOptionsExt;
use std::path::PathBuf;
use std::process::{Command, Output};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};
use tendon::link::protocol::{PackState, errors};
use tendon::pack::serve::{Impairments, PackWire, spawn};
use tendon::pack::{Pack, PackConfig};
use tendon::profile::Profile;

struct Tmux {
    socket: String,
}

impl Tmux {
    fn new(name: &str) -> Tmux {
        let tmux = Tmux { socket: format!("tendon-{name}-{}", std::process::id()) };
        let version = Command::new("tmux").arg("-V").output();
        assert!(version.is_ok_and(|o| o.status.success()), "tmux is needed for this test: apt-get install tmux");
        tmux
    }

    fn run(&self, args: &[&str]) -> Output {
        Command::new("tmux").arg("-L").arg(&self.socket).args(args).output().expect("tmux runs")
    }

    fn screen(&self) -> String {
        String::from_utf8_lossy(&self.run(&["capture-pane", "-p", "-t", "console"]).stdout).into_owned()
    }

    fn key(&self, key: &str) {
        self.run(&["send-keys", "-t", "console", key]);
    }

    fn wait_for(&self, text: &str) -> String {
        let start = Instant::now();
        loop {
            let screen = self.screen();
            if screen.contains(text) {
                return screen;
            }
            assert!(start.elapsed() < Duration::from_secs(20), "the screen never showed {text:?}:\n{screen}");
            std::thread::sleep(Duration::from_millis(50));
        }
    }
}

impl Drop for Tmux {
    fn drop(&mut self) {
        let _ = self.run(&["kill-server"]);
    }
}

/// Fill the pipe behind `path` (which has a reader) until a write would block.
fn fill(path: &PathBuf) -> usize {
    let mut pipe = std::fs::OpenOptions::new()
        .write(true)
        .custom_flags(libc::O_NONBLOCK)
        .open(path)
        .expect("the pipe opens for writing");
    let chunk = [b'#'; 4096];
    let mut filled = 0;
    loop {
        match pipe.write(&chunk) {
            Ok(n) => filled += n,
            Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => return filled,
            Err(e) => panic!("cannot fill the pipe: {e}"),
        }
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_log_that_blocks_does_not_delay_the_quick_stop() {
    let dir = std::env::temp_dir();
    let fifo = dir.join(format!("tendon-log-stall-{}.fifo", std::process::id()));
    let status = dir.join(format!("tendon-log-stall-{}.status", std::process::id()));
    let _ = std::fs::remove_file(&fifo);
    let _ = std::fs::remove_file(&status);
    assert!(Command::new("mkfifo").arg(&fifo).status().is_ok_and(|s| s.success()), "mkfifo");
    // The reader: drains the pipe until told to stop, and keeps it open.
    let mut reader =
        std::fs::OpenOptions::new().read(true).custom_flags(libc::O_NONBLOCK).open(&fifo).expect("the pipe opens");
    let draining = Arc::new(AtomicBool::new(true));
    let drain = {
        let draining = draining.clone();
        std::thread::spawn(move || {
            let mut buf = [0u8; 65536];
            while draining.load(Ordering::Relaxed) {
                match reader.read(&mut buf) {
                    Ok(n) if n > 0 => {}
                    _ => std::thread::sleep(Duration::from_millis(2)),
                }
            }
            reader
        })
    };

    let profile = Profile::builtin().expect("valid");
    let socket = tokio::net::UdpSocket::bind("127.0.0.1:0").await.expect("a socket");
    let port = socket.local_addr().expect("bound").port();
    let running = spawn(Pack::new(PackConfig::from_profile(&profile)), PackWire::Udp(socket), Impairments::default());
    let state = || running.pack.lock().map(|p| p.state).expect("the pack");

    let tmux = Tmux::new("log-stall");
    let command = format!(
        "{} --log {} console --link udp://127.0.0.1:{port} --no-record; echo exit=$? > {}; sleep 60",
        env!("CARGO_BIN_EXE_tendon"),
        fifo.display(),
        status.display()
    );
    let out = tmux.run(&["new-session", "-d", "-s", "console", "-x", "200", "-y", "60", &command]);
    assert!(out.status.success(), "tmux: {}", String::from_utf8_lossy(&out.stderr));
    tmux.wait_for("DISARMED");
    tmux.key("A");
    tmux.wait_for("[* ARMED]");
    assert_eq!(state(), PackState::Armed);

    // Nobody reads the log any more, and the pipe is full: every write blocks.
    draining.store(false, Ordering::Relaxed);
    let reader = drain.join().expect("the reader stopped");
    assert!(fill(&fifo) > 0, "the pipe took nothing");
    tokio::time::sleep(Duration::from_millis(300)).await;
    assert_eq!(state(), PackState::Armed, "the pack stopped before the stop key (the stream stalled on the log?)");

    let pressed = Instant::now();
    tmux.key("Space");
    while state() == PackState::Armed {
        assert!(pressed.elapsed() < Duration::from_secs(3), "the pack is still armed 3 s after the stop key");
        tokio::time::sleep(Duration::from_millis(1)).await;
    }
    let stopped = pressed.elapsed();
    let watchdog = running.pack.lock().expect("the pack").bus.axes.iter().any(|a| a.errors & errors::WATCHDOG != 0);
    // A stream stalled on the log stops feeding the watchdog, which stops
    // the pack 100 ms later with its watchdog bit on every motor.
    assert!(!watchdog, "the pack was stopped by its watchdog after {stopped:?}, not by the quick-stop");
    assert!(stopped < Duration::from_millis(100), "the quick-stop took {stopped:?}");
    let at = Instant::now();
    while state() != PackState::Idle {
        assert!(at.elapsed() < Duration::from_secs(2), "the pack went {:?}, not idle", state());
        tokio::time::sleep(Duration::from_millis(5)).await;
    }
    tmux.wait_for("E-STOP");

    // The console still quits, its log stuck: it waits for the log a bounded time.
    tmux.key("q");
    let at = Instant::now();
    let mut again = false;
    loop {
        if std::fs::read_to_string(&status).is_ok_and(|s| s.contains("exit=0")) {
            break;
        }
        // A terminal loop that was late to read the two keys takes them
        // together, as a burst, drops the q and says so (seen once in CI on
        // a loaded machine): the operator presses it again, and so does this.
        if !again && at.elapsed() > Duration::from_secs(1) && tmux.screen().contains("ignored 1 key") {
            again = true;
            tmux.key("q");
        }
        assert!(at.elapsed() < Duration::from_secs(10), "the console did not exit:\n{}", tmux.screen());
        std::thread::sleep(Duration::from_millis(50));
    }
    drop(reader);
    let _ = std::fs::remove_file(&fifo);
    let _ = std::fs::remove_file(&status);
}
