//! The real binary in a real pseudo-terminal (tmux): it opens the console on the
//! built-in mock pack, arms, jogs, shows help, loads and runs the case study,
//! stops, quits cleanly; when the terminal goes away (an SSH session
//! dropping) it stops the robot and exits; killed outright mid-motion, the
//! pack (in a process of its own) stops on its watchdog and the recording reads.
//! `.ci/run` installs tmux where it is missing.

mod common;
use std::path::PathBuf;
use std::process::{Command, Output};
use std::time::{Duration, Instant};

/// Each test runs the real console (and some a pack) in tmux and waits on its
/// screen: on two cores, one at a time (six at once left a replay's seek
/// unshown for 20 s in CI).
static ONE_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn turn() -> std::sync::MutexGuard<'static, ()> {
    // A test that failed holding it poisons it; the next still runs.
    ONE_AT_A_TIME.lock().unwrap_or_else(|p| p.into_inner())
}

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

    /// Keys as a hand presses them, well apart: keys closer together than
    /// the console's burst gap (15 ms) are a paste, and dropped.
    fn keys(&self, keys: &[&str]) {
        for k in keys {
            std::thread::sleep(Duration::from_millis(60));
            self.run(&["send-keys", "-t", "console", k]);
        }
    }

    /// Text pasted as the terminal pastes it: bracketed when the console has
    /// asked for bracketed paste (tmux's `paste-buffer -p`).
    fn paste(&self, text: &str) {
        std::thread::sleep(Duration::from_millis(60));
        assert!(self.run(&["set-buffer", "-b", "pasted", "--", text]).status.success());
        assert!(self.run(&["paste-buffer", "-p", "-d", "-b", "pasted", "-t", "console"]).status.success());
    }

    /// Wait until the bottom line (wrapped onto up to three rows) says `text`;
    /// the screen and what it says.
    fn wait_said(&self, text: &str) -> (String, String) {
        let start = Instant::now();
        loop {
            let screen = self.screen();
            let said = said(&screen);
            if said.contains(text) {
                return (screen, said);
            }
            assert!(start.elapsed() < Duration::from_secs(20), "the screen never said {text:?}:\n{screen}");
            std::thread::sleep(Duration::from_millis(50));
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

/// The screen's last rows (the bottom line wraps onto up to three) as one line.
fn said(screen: &str) -> String {
    let rows: Vec<&str> = screen.trim_end().lines().collect();
    rows[rows.len().saturating_sub(3)..].iter().flat_map(|r| r.split_whitespace()).collect::<Vec<_>>().join(" ")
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
    start_sized(tmux, log, args, (100, 30))
}

fn start_sized(tmux: &Tmux, log: &std::path::Path, args: &str, (width, height): (u16, u16)) -> PathBuf {
    let status = temp("status");
    // Recordings go to a data directory of the test's own.
    let data = log.with_extension("data");
    let command = format!(
        "XDG_DATA_HOME={} {} --log {} {args}; echo exit=$? > {}; sleep 60",
        data.display(),
        env!("CARGO_BIN_EXE_tendon"),
        log.display(),
        status.display()
    );
    let (width, height) = (width.to_string(), height.to_string());
    let out = tmux.run(&["new-session", "-d", "-s", "console", "-x", &width, "-y", &height, &command]);
    assert!(out.status.success(), "tmux: {}", String::from_utf8_lossy(&out.stderr));
    status
}

/// Issue 13, item 1, at 80x24: the first jog from home, sideways, moves the
/// arm (the straight arm is at full reach: the step is made but for a
/// micrometre), and the bottom line says what happened.
#[test]
fn the_first_jog_from_home_moves_the_arm_and_says_what_was_held_back() {
    let _turn = turn();
    let tmux = Tmux::new("reach");
    let log = temp("reach.log");
    let status = start_sized(&tmux, &log, "--no-record", (80, 24));
    tmux.wait_for("DISARMED");
    tmux.keys(&["A"]);
    tmux.wait_for("[* ARMED]");
    tmux.keys(&["Left"]);
    let screen = tmux.wait_for("at full reach: z");
    let said = screen.lines().rev().find(|l| l.contains("at full reach")).unwrap_or_default();
    assert!(said.contains("um low"), "{screen}");
    assert!(screen.contains("-81.00"), "the target moved 1 mm in -x:\n{screen}");
    // The measured tip follows through the mock pack.
    let start = Instant::now();
    while !tmux.screen().lines().any(|l| l.starts_with("measured") && l.contains("-81.0")) {
        assert!(start.elapsed() < Duration::from_secs(10), "the measured tip never followed:\n{}", tmux.screen());
        std::thread::sleep(Duration::from_millis(50));
    }
    // Armed, quitting asks first.
    tmux.keys(&["q", "q"]);
    wait_for_file(&status, "exit=0");
    let _ = std::fs::remove_dir_all(log.with_extension("data"));
}

#[test]
fn the_console_arms_jogs_stops_and_quits_cleanly() {
    let _turn = turn();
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
    tmux.wait_for("[! E-STOP]");
    tmux.wait_for("sequence HALTED");
    // Quitting with a run halted asks first.
    tmux.keys(&["q"]);
    tmux.wait_for("CONFIRM: press q again");
    tmux.keys(&["q"]);
    wait_for_file(&status, "exit=0");
    // The plain terminal says where the session went.
    let screen = tmux.wait_for("recorded to");
    assert!(screen.contains("tendon replay"), "{screen}");
    let diagnostics = wait_for_file(&log, "console stopped");
    assert!(diagnostics.contains("jog_z_minus"), "{diagnostics}");
    // By default the session was recorded, in the data directory.
    let recordings = log.with_extension("data").join("tendon").join("recordings");
    let file = std::fs::read_dir(&recordings).expect("a recordings directory").flatten().next().expect("a recording");
    let recording = tendon::record::read::read(&file.path()).expect("readable");
    assert!(!recording.truncated, "closed properly on quit");
    assert!(recording.records.iter().any(|(_, r)| matches!(r, tendon::record::Record::Plan(p) if p.passed)));
    // Replayed on the same screens, nothing sent; paused, then quit.
    let replay = format!("{} replay {}", env!("CARGO_BIN_EXE_tendon"), file.path().display());
    let out = tmux.run(&["new-session", "-d", "-s", "replay", "-x", "100", "-y", "30", &replay]);
    assert!(out.status.success());
    let screen_of =
        |session: &str| String::from_utf8_lossy(&tmux.run(&["capture-pane", "-p", "-t", session]).stdout).into_owned();
    let started = Instant::now();
    while !screen_of("replay").contains("REPLAY") {
        assert!(started.elapsed() < Duration::from_secs(10), "{}", screen_of("replay"));
        std::thread::sleep(Duration::from_millis(50));
    }
    tmux.run(&["send-keys", "-t", "replay", "Tab", "Tab", "Tab", "Tab", "Space"]);
    while !screen_of("replay").contains("PAUSED") {
        assert!(started.elapsed() < Duration::from_secs(10), "{}", screen_of("replay"));
        std::thread::sleep(Duration::from_millis(50));
    }
    tmux.run(&["send-keys", "-t", "replay", "q"]);
    let _ = std::fs::remove_dir_all(log.with_extension("data"));
}

/// A large recording (ten minutes at 1 kHz each way) shows its first screen
/// while it is still being read, and seeks as the operator asks.
#[test]
fn replay_opens_a_large_recording_at_once_and_seeks() {
    let _turn = turn();
    use common::synthetic;
    let file = temp("large.mcap");
    synthetic::write(&file, 600.0, 1000.0);
    let size = std::fs::metadata(&file).map_or(0, |m| m.len());
    assert!(size > 30_000_000, "{size} bytes");
    let tmux = Tmux::new("replay");
    let log = temp("replay.log");
    let status = start(&tmux, &log, &format!("replay {}", file.display()));
    tmux.wait_for("[REPLAY ");
    tmux.keys(&["Right"]);
    tmux.wait_for("replay: at 1.0 s, event: armed: nothing moves");
    tmux.keys(&["PageDown"]);
    let screen = tmux.wait_for("replay: at 20.0 s, fault or stop: the pack reports a fault");
    assert!(screen.lines().next().is_some_and(|l| l.starts_with("[REPLAY 20.0/") && l.contains("FAULT")), "{screen}");
    tmux.keys(&["Left"]);
    tmux.wait_for("replay: at 5.0 s, event: stage 2 of 2: cut (left arm)");
    tmux.keys(&["Tab"]);
    let screen = tmux.wait_for("plan     short cut (short-cut.toml)");
    assert!(screen.contains(">  2 cut (left arm)"), "{screen}");
    tmux.keys(&["?"]);
    tmux.wait_for("on to the next message, fault or stage start");
    tmux.keys(&["?", "q"]);
    wait_for_file(&status, "exit=0");
    let _ = std::fs::remove_file(&file);
}

#[test]
fn keys_act_only_on_what_the_screen_shows_a_stop_latches_and_set_zero_asks() {
    let _turn = turn();
    let tmux = Tmux::new("operator");
    let log = temp("operator.log");
    let status = start(&tmux, &log, "console --no-record");
    tmux.wait_for("[- DISARMED]");
    // Too small to show anything: arming is refused, and the screen says what works.
    tmux.run(&["resize-window", "-t", "console", "-x", "50", "-y", "12"]);
    tmux.wait_for("terminal too small: 50x12");
    tmux.keys(&["A"]);
    let screen = tmux.wait_for("refused: the terminal is too small");
    assert!(screen.contains("only stop (space) and quit (q)"), "{screen}");
    tmux.run(&["resize-window", "-t", "console", "-x", "100", "-y", "30"]);
    let screen = tmux.wait_for("[- DISARMED]");
    assert!(!screen.contains("[* ARMED]"), "{screen}");
    // A stop latches: arming is refused until the reset, which arms nothing.
    tmux.keys(&["A"]);
    tmux.wait_for("[* ARMED]");
    tmux.keys(&["Space"]);
    tmux.wait_for("[! E-STOP]");
    tmux.keys(&["A"]);
    tmux.wait_for("cannot arm: the E-STOP is latched");
    // shift-r asks first: with Caps Lock on it would be r (run or pause).
    tmux.keys(&["R"]);
    tmux.wait_for("CONFIRM: press shift-r again");
    tmux.keys(&["R"]);
    tmux.wait_for("E-STOP reset");
    tmux.wait_for("[- DISARMED]");
    // Set zero asks first, then does it and says so.
    tmux.keys(&["Z"]);
    tmux.wait_for("CONFIRM: press shift-z again");
    tmux.keys(&["Z"]);
    tmux.wait_for("zero set");
    // The message log, full screen: the E-STOP's whole message.
    tmux.keys(&["e"]);
    let screen = tmux.wait_for("all messages (");
    assert!(screen.contains("nothing moves until you arm again"), "{screen}");
    tmux.keys(&["e", "q"]);
    wait_for_file(&status, "exit=0");
    tmux.wait_for("not recorded (--no-record)");
}

#[test]
fn a_terminal_that_goes_away_stops_the_robot() {
    let _turn = turn();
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

/// The telemetry of a pack, to a new console: its hello (every 50 ms until
/// welcomed: a pack still armed refuses it), a heartbeat that opens the
/// offered session, then the session's first telemetry.
fn probe_pack(port: u16) -> tendon::link::protocol::Telemetry {
    use tendon::link::auth::Signer;
    use tendon::link::protocol::{Message, decode, encode};
    use tendon::link::session::ConsoleSession;
    use tendon::link::stats::LinkStats;
    let socket = std::net::UdpSocket::bind("127.0.0.1:0").expect("a socket");
    socket.connect(("127.0.0.1", port)).expect("connect");
    socket.set_read_timeout(Some(Duration::from_millis(50))).expect("timeout");
    let (signer, mut session, mut stats) = (Signer::unauthenticated(), ConsoleSession::default(), LinkStats::default());
    let mut buf = [0u8; 2048];
    let start = Instant::now();
    let mut opened = false;
    while start.elapsed() < Duration::from_secs(2) {
        if session.id().is_none() {
            let mut out = Vec::new();
            encode(&session.hello(), &signer, &mut out);
            socket.send(&out).expect("sent");
        } else if !opened {
            // The first frame of the offered session opens it at the pack.
            let mut out = Vec::new();
            let heartbeat = session.frame(Message::Heartbeat { time_us: 0 }).expect("in the session");
            encode(&heartbeat, &signer, &mut out);
            socket.send(&out).expect("sent");
            opened = true;
        }
        while let Ok(n) = socket.recv(&mut buf) {
            let taken = decode(&buf[..n], &signer).and_then(|f| session.admit(f, &mut stats));
            if let Ok(tendon::link::protocol::Frame { message: Message::Telemetry(t), .. }) = taken {
                return *t;
            }
        }
    }
    panic!("no telemetry for a new console within 2 s (a hello is refused while the pack is armed): {stats:?}");
}

#[test]
fn killed_mid_motion_the_pack_stops_on_its_watchdog_and_the_recording_reads() {
    let _turn = turn();
    use tendon::link::protocol::PackState;
    let tmux = Tmux::new("kill");
    // The pack in a process of its own, as hardware would be.
    let port = 41_000 + (std::process::id() % 20_000) as u16;
    struct Kill(std::process::Child);
    impl Drop for Kill {
        fn drop(&mut self) {
            let _ = self.0.kill();
            let _ = self.0.wait();
        }
    }
    let _pack = Kill(
        Command::new(env!("CARGO_BIN_EXE_tendon"))
            .args(["mock", "--udp", &format!("127.0.0.1:{port}")])
            .stdout(std::process::Stdio::null())
            .spawn()
            .expect("the mock pack starts"),
    );
    let log = temp("kill.log");
    let recording = temp("kill.mcap");
    std::thread::sleep(Duration::from_millis(300));
    let _status =
        start(&tmux, &log, &format!("console --link udp://127.0.0.1:{port} --record {}", recording.display()));
    tmux.wait_for("DISARMED");
    tmux.keys(&["A"]);
    tmux.wait_for("[* ARMED]");
    tmux.keys(&["]", "PageDown", "PageDown", "PageDown"]);
    std::thread::sleep(Duration::from_millis(1500));
    // Mid-motion, the console dies without a word.
    let shell = String::from_utf8_lossy(&tmux.run(&["display-message", "-p", "-t", "console", "#{pane_pid}"]).stdout)
        .trim()
        .to_string();
    let children = Command::new("pgrep").args(["-P", &shell]).output().expect("pgrep");
    let console = String::from_utf8_lossy(&children.stdout).lines().next().expect("the console's pid").to_string();
    assert!(Command::new("kill").args(["-9", &console]).status().expect("kill").success());
    let killed = Instant::now();
    std::thread::sleep(Duration::from_millis(300));
    let t = probe_pack(port);
    assert_ne!(t.state, PackState::Armed, "the pack still armed {:?} after the console died", killed.elapsed());
    assert!(t.motors.iter().all(|m| m.velocity == 0), "motors still moving: {:?}", t.motors);
    // The recording reads up to its last complete chunk, setpoints and all.
    let read = tendon::record::read::read(&recording).expect("readable after kill -9");
    assert!(read.truncated, "the file was not closed");
    let setpoints = read.records.iter().filter(|(_, r)| matches!(r, tendon::record::Record::Setpoint(_))).count();
    assert!(setpoints > 500, "{setpoints} setpoints");
    let _ = std::fs::remove_file(recording);
}

/// Issue 22, finding 3: text typed faster than anyone types (pasted into a
/// terminal without bracketed paste: tmux's `send-keys -l`) does nothing but
/// stop; `ZZA` into a disarmed console neither sets zero nor arms, and the
/// screen says why. Text pasted as a paste is never keys.
#[test]
fn keys_faster_than_a_hand_and_pasted_text_neither_set_zero_nor_arm() {
    let _turn = turn();
    let tmux = Tmux::new("burst");
    let log = temp("burst.log");
    let status = start_sized(&tmux, &log, "--no-record", (80, 24));
    tmux.wait_for("[- DISARMED]");
    std::thread::sleep(Duration::from_millis(300));
    tmux.run(&["send-keys", "-t", "console", "-l", "ZZA"]);
    let (screen, said) = tmux.wait_said("came faster than anyone types");
    assert!(said.contains("ignored 3 keys that came"), "{screen}");
    assert!(said.contains("paste only into the file prompt (p)"), "{screen}");
    // Nothing asked, nothing sent: still disarmed, no zero set, a while later too.
    std::thread::sleep(Duration::from_millis(800));
    let screen = tmux.screen();
    assert!(screen.starts_with("[- DISARMED]"), "{screen}");
    assert!(!screen.contains("CONFIRM") && !screen.contains("zero set") && !screen.contains("[* ARMED]"), "{screen}");
    // The same text pasted (bracketed): ignored whole, with a word.
    tmux.paste("ZZA");
    tmux.wait_said("ignored pasted text (3 characters)");
    std::thread::sleep(Duration::from_millis(500));
    let screen = tmux.screen();
    assert!(screen.starts_with("[- DISARMED]") && !screen.contains("CONFIRM"), "{screen}");
    // Typed by hand, the same keys do what they always did.
    tmux.keys(&["A"]);
    tmux.wait_for("[* ARMED]");
    tmux.keys(&["q"]);
    tmux.wait_for("CONFIRM: press q again");
    tmux.keys(&["q"]);
    wait_for_file(&status, "exit=0");
}

/// Issue 22, finding 3: with Caps Lock on, `g` (close the gripper) comes as
/// `G` (shift-g: home). It asks instead of moving; the question goes when
/// its time is up (finding 11); and once an unbound capital has shown Caps
/// Lock on, the ambiguous capitals are refused until a lowercase letter comes.
#[test]
fn caps_lock_never_turns_a_harmless_key_into_a_motion() {
    let _turn = turn();
    let tmux = Tmux::new("caps");
    let log = temp("caps.log");
    let status = start_sized(&tmux, &log, "--no-record", (80, 24));
    tmux.wait_for("[- DISARMED]");
    tmux.keys(&["A"]);
    tmux.wait_for("[* ARMED]");
    tmux.keys(&["PageDown", "PageDown", "PageDown"]);
    tmux.wait_for("577.00");
    let start = Instant::now();
    while !tmux.screen().lines().any(|l| l.starts_with("measured") && l.contains("577.0")) {
        assert!(start.elapsed() < Duration::from_secs(10), "the measured tip never followed:\n{}", tmux.screen());
        std::thread::sleep(Duration::from_millis(50));
    }
    tmux.keys(&["G"]);
    let (screen, said) = tmux.wait_said("CONFIRM: press shift-g again");
    assert!(said.contains("to home the left arm at half speed"), "{screen}");
    assert!(said.contains("if you meant g, close the gripper: Caps Lock is on"), "{screen}");
    // Nothing moves: the target stays, a while later too, and the question
    // leaves the screen when its time is up, saying it was not done.
    let (screen, _) = tmux.wait_said("not done: shift-g was not pressed again within 3 s");
    assert!(!screen.contains("CONFIRM"), "{screen}");
    let target = screen.lines().find(|l| l.starts_with("target")).unwrap_or_default();
    assert!(target.contains("577.00") && !target.contains("580.00"), "{screen}");
    // An unbound capital (o opens the gripper, O does nothing) shows Caps Lock on...
    tmux.keys(&["O"]);
    tmux.wait_said("Caps Lock seems to be on (O came for o): turn it off");
    // ... and then shift-g is refused outright, until a lowercase letter comes.
    tmux.keys(&["G"]);
    let (screen, said) = tmux.wait_said("refused: Caps Lock seems to be on");
    assert!(said.contains("shift-g may have been meant as g (close the gripper)"), "{screen}");
    assert!(!screen.contains("CONFIRM"), "{screen}");
    let target = screen.lines().find(|l| l.starts_with("target")).unwrap_or_default();
    assert!(target.contains("577.00"), "{screen}");
    tmux.keys(&["q"]);
    tmux.wait_for("CONFIRM: press q again");
    tmux.keys(&["q"]);
    wait_for_file(&status, "exit=0");
}

/// Issue 22, finding 3: a path pasted into the file prompt goes in whole, as
/// text, and its newline does not load it: enter does.
#[test]
fn a_path_pasted_into_the_file_prompt_goes_in_whole_and_waits_for_enter() {
    let _turn = turn();
    let tmux = Tmux::new("paste");
    let log = temp("paste.log");
    let status = start(&tmux, &log, "--no-record");
    tmux.wait_for("[- DISARMED]");
    tmux.keys(&["p"]);
    tmux.wait_for("load a sequence");
    // Control characters (the tab, the newline) are dropped.
    tmux.paste("profiles/paths/sample-\tremoval.toml\n");
    tmux.wait_for("profiles/paths/sample-removal.toml");
    std::thread::sleep(Duration::from_millis(800));
    let screen = tmux.screen();
    assert!(!screen.contains("preflight"), "the newline loaded it:\n{screen}");
    assert!(screen.contains("load a sequence"), "the prompt closed:\n{screen}");
    tmux.keys(&["Enter"]);
    tmux.wait_for("preflight passed");
    tmux.keys(&["q"]);
    wait_for_file(&status, "exit=0");
}
