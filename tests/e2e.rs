//! The real binary in a real pseudo-terminal (tmux): it opens the console on the
//! built-in mock pack, arms, jogs, shows help, loads and runs the case study,
//! stops, quits cleanly; and when the
//! terminal goes away (an SSH session dropping) it stops the robot and exits.
//! `.ci/run` installs tmux where it is missing.

use std::path::PathBuf;
use std::process::{Command, Output};
use std::time::{Duration, Instant};

/// A tmux server of our own, killed when the test ends however it ends.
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

    fn keys(&self, keys: &[&str]) {
        for k in keys {
            self.run(&["send-keys", "-t", "console", k]);
        }
    }

    /// Wait until the screen shows `text`; fail with the screen if it does not in time.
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
        // tmux leaves its socket file behind: tmux-UID/NAME in TMUX_TMPDIR or /tmp.
        use std::os::unix::fs::MetadataExt;
        if let Ok(me) = std::fs::metadata("/proc/self") {
            let dir = std::env::var_os("TMUX_TMPDIR").map_or_else(|| PathBuf::from("/tmp"), PathBuf::from);
            let _ = std::fs::remove_file(dir.join(format!("tmux-{}", me.uid())).join(&self.socket));
        }
    }
}

fn temp(name: &str) -> PathBuf {
    let path = std::env::temp_dir().join(format!("tendon-e2e-{}-{name}", std::process::id()));
    let _ = std::fs::remove_file(&path);
    path
}

fn wait_for_file(path: &PathBuf, text: &str) -> String {
    let start = Instant::now();
    loop {
        let content = std::fs::read_to_string(path).unwrap_or_default();
        if content.contains(text) {
            return content;
        }
        assert!(start.elapsed() < Duration::from_secs(20), "{} never held {text:?}:\n{content}", path.display());
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// Start `tendon ARGS` in a 100x30 terminal; its exit code goes to the returned file.
fn start(tmux: &Tmux, log: &std::path::Path, args: &str) -> PathBuf {
    let status = temp("status");
    // Recordings go to a data directory of the test's own.
    let data = log.with_extension("data");
    let command = format!(
        "XDG_DATA_HOME={} {} --log {} {args}; echo exit=$? > {}",
        data.display(),
        env!("CARGO_BIN_EXE_tendon"),
        log.display(),
        status.display()
    );
    let out = tmux.run(&["new-session", "-d", "-s", "console", "-x", "100", "-y", "30", &command]);
    assert!(out.status.success(), "tmux: {}", String::from_utf8_lossy(&out.stderr));
    status
}

#[test]
fn the_console_arms_jogs_stops_and_quits_cleanly() {
    let tmux = Tmux::new("jog");
    let log = temp("jog.log");
    let status = start(&tmux, &log, "");
    let screen = tmux.wait_for("DISARMED");
    assert!(screen.contains("left arm (grinder)") && screen.contains("580.00"), "{screen}");
    // Nothing moves while disarmed, and the screen says so.
    tmux.keys(&["PageDown"]);
    tmux.wait_for("refused: disarmed");
    tmux.keys(&["A"]);
    tmux.wait_for("[* ARMED]");
    tmux.keys(&["PageDown", "PageDown", "PageDown"]);
    let screen = tmux.wait_for("577.00");
    assert!(screen.contains("reached"), "{screen}");
    // The measured tip follows through the mock pack.
    let start = Instant::now();
    while !tmux.screen().lines().any(|l| l.starts_with("measured") && l.contains("577.0")) {
        assert!(start.elapsed() < Duration::from_secs(10), "the measured tip never followed:\n{}", tmux.screen());
        std::thread::sleep(Duration::from_millis(50));
    }
    tmux.keys(&["?"]);
    tmux.wait_for("keys: default");
    tmux.keys(&["?", "Tab", "Tab", "Tab"]);
    tmux.wait_for("motors (counts)");
    // Load the case study through the file prompt, run it, and stop it.
    tmux.keys(&["p"]);
    tmux.wait_for("load a sequence");
    tmux.run(&["send-keys", "-t", "console", "-l", "profiles/paths/sample-removal.toml"]);
    tmux.keys(&["Enter"]);
    tmux.wait_for("preflight passed");
    tmux.keys(&["r"]);
    tmux.wait_for("sequence RUNNING");
    tmux.keys(&["Space"]);
    tmux.wait_for("STOP: every motor quick-stopped");
    tmux.wait_for("sequence HALTED");
    tmux.keys(&["q"]);
    wait_for_file(&status, "exit=0");
    let diagnostics = wait_for_file(&log, "console stopped");
    assert!(diagnostics.contains("jog_z_minus"), "{diagnostics}");
    // By default the session was recorded, in the data directory.
    let recordings = log.with_extension("data").join("tendon").join("recordings");
    let file = std::fs::read_dir(&recordings).expect("a recordings directory").flatten().next().expect("a recording");
    let recording = tendon::record::read::read(&file.path()).expect("readable");
    assert!(!recording.truncated, "closed properly on quit");
    assert!(recording.records.iter().any(|(_, r)| matches!(r, tendon::record::Record::Plan(p) if p.passed)));
    let _ = std::fs::remove_dir_all(log.with_extension("data"));
}

#[test]
fn a_terminal_that_goes_away_stops_the_robot() {
    let tmux = Tmux::new("hangup");
    let log = temp("hangup.log");
    let _status = start(&tmux, &log, "console --link mock");
    tmux.wait_for("DISARMED");
    tmux.keys(&["A"]);
    tmux.wait_for("[* ARMED]");
    // What an SSH session dropping does: the terminal hangs up.
    tmux.run(&["kill-session", "-t", "console"]);
    let diagnostics = wait_for_file(&log, "console stopped");
    assert!(diagnostics.contains("stopping the robot"), "{diagnostics}");
}
