//! The console's real controller (its own thread and runtime) against a pack,
//! with keys sent as the terminal sends them and snapshots read as it reads
//! them: the rig the loop, fault, recording and soak tests share.

use crossterm::event::{KeyCode, KeyEvent, KeyModifiers};
use std::sync::Arc;
use std::time::{Duration, Instant};
use tendon::console::keymap::Keymap;
use tendon::console::run::{Handle, Input, Settings, Snapshot, start};
use tendon::console::state::Console;
use tendon::link::transport::Link;
use tendon::profile::{BUILTIN_TEXT, Profile};
use tendon::record::{QUEUE, Recorder, SessionRecord};
use tendon::viewer::live::Viewer;

/// The least time between two keys a hand presses (a burst is closer than
/// `tendon::console::input::BURST_GAP`).
pub const HAND: Duration = Duration::from_millis(20);

/// A short cut beside the left arm's home, a few seconds long.
pub const SHORT_CUT: &str = r#"
name = "short cut"
tool_axis = [0.0, 0.0, 1.0]
[[stages]]
kind = "approach"
arm = "left"
feed_mm_s = 5.0
waypoints = [[-80.0, 0.0, 574.0]]
[[stages]]
kind = "cut"
arm = "left"
feed_mm_s = 2.0
waypoints = [[-76.0, 0.0, 574.0], [-76.0, 6.0, 574.0], [-80.0, 6.0, 574.0]]
"#;

/// `SHORT_CUT` in a file of its own (removed when the guard goes).
pub struct CutFile(pub std::path::PathBuf);

impl CutFile {
    pub fn new(name: &str) -> CutFile {
        // One file per call: tests of one binary run at once, and one's drop
        // must not remove (or its write tear) the file another is reading.
        static MADE: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
        let n = MADE.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        let path = std::env::temp_dir().join(format!("tendon-cut-{}-{n}-{name}.toml", std::process::id()));
        std::fs::write(&path, SHORT_CUT).expect("written");
        CutFile(path)
    }
}

impl Drop for CutFile {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.0);
    }
}

pub struct Live {
    pub handle: Handle,
    /// When the last key was sent: keys go as a hand presses them, apart.
    last_key: std::sync::Mutex<Option<Instant>>,
    pub recorder: Option<Arc<Recorder>>,
    pub viewer: Option<Arc<Viewer>>,
}

impl Live {
    /// Start the controller on `link` at `rate_hz`, recording to `record` if given.
    pub fn start(link: Link, rate_hz: f64, record: Option<&std::path::Path>) -> Live {
        Live::start_with(Profile::builtin().expect("valid"), BUILTIN_TEXT, link, rate_hz, record)
    }

    /// The same with `profile` (written as `text`, for the recording).
    pub fn start_with(
        profile: Profile,
        text: &str,
        link: Link,
        rate_hz: f64,
        record: Option<&std::path::Path>,
    ) -> Live {
        Live::start_viewed(profile, text, link, rate_hz, record, None)
    }

    /// The same, serving the live view on `foxglove` if given. As in the
    /// console, the scene is built whenever it is recorded or served.
    pub fn start_viewed(
        profile: Profile,
        text: &str,
        link: Link,
        rate_hz: f64,
        record: Option<&std::path::Path>,
        foxglove: Option<std::net::SocketAddr>,
    ) -> Live {
        let mut console = Console::new(profile.clone());
        let recorder = record.map(|path| {
            let about = SessionRecord {
                version: "test".into(),
                link: "test".into(),
                profile_source: "built-in".into(),
                profile_toml: text.into(),
            };
            Arc::new(Recorder::start(path, about, QUEUE).expect("a recording"))
        });
        console.recorder = recorder.clone();
        let viewer = (recorder.is_some() || foxglove.is_some()).then(|| {
            Arc::new(Viewer::start(Arc::new(profile), foxglove, recorder.clone()).expect("the viewer starts"))
        });
        let settings = Settings {
            period: Duration::from_secs_f64(1.0 / rate_hz),
            timeout: Duration::from_millis(250),
            keymap: Keymap::builtin().expect("valid"),
        };
        let handle = start(console, settings, recorder.clone(), viewer.clone(), move || async move { Ok((link, ())) })
            .expect("the controller starts");
        Live { handle, recorder, viewer, last_key: std::sync::Mutex::new(None) }
    }

    /// The latest snapshot of the console.
    pub fn console(&self) -> Arc<Snapshot> {
        self.handle.latest()
    }

    /// A key as the terminal would deliver it, pressed by hand (well apart
    /// from the one before: closer keys are a burst, `input::BURST_GAP`),
    /// once the controller has taken it; true when it quits.
    pub fn key(&self, code: KeyCode, modifiers: KeyModifiers) -> bool {
        let mut last = self.last_key.lock().unwrap_or_else(|p| p.into_inner());
        if let Some(wait) = last.and_then(|l| (l + HAND).checked_duration_since(Instant::now())) {
            std::thread::sleep(wait);
        }
        *last = Some(Instant::now());
        drop(last);
        self.handle.send(Input::key(KeyEvent::new(code, modifiers)));
        self.handle.settled(Duration::from_secs(2)).quit
    }

    /// `text` as a terminal without bracketed paste delivers a paste: every
    /// character a key, all read at one moment (after a hand's pause);
    /// true when it quits.
    pub fn burst(&self, text: &str) -> bool {
        let mut last = self.last_key.lock().unwrap_or_else(|p| p.into_inner());
        if let Some(wait) = last.and_then(|l| (l + HAND).checked_duration_since(Instant::now())) {
            std::thread::sleep(wait);
        }
        let at = Instant::now();
        *last = Some(at);
        drop(last);
        for c in text.chars() {
            let modifiers = if c.is_ascii_uppercase() { KeyModifiers::SHIFT } else { KeyModifiers::NONE };
            self.handle.send(Input::Key(KeyEvent::new(KeyCode::Char(c), modifiers), at));
        }
        self.handle.settled(Duration::from_secs(2)).quit
    }

    pub fn char(&self, c: char) -> bool {
        let modifiers = if c.is_ascii_uppercase() { KeyModifiers::SHIFT } else { KeyModifiers::NONE };
        self.key(KeyCode::Char(c), modifiers)
    }

    /// Load a sequence, and wait until it is planned.
    pub async fn load(&mut self, path: &std::path::Path) {
        let before = self.console().said;
        self.handle.send(Input::Load(path.to_path_buf()));
        self.until("the sequence loading", 10.0, |c| c.said > before && c.sequence.is_some()).await;
    }

    /// The latest snapshot, as a frame of the terminal would draw it.
    pub fn frame(&mut self) -> Arc<Snapshot> {
        self.handle.latest()
    }

    /// Snapshots every 20 ms until `done`; fails after `seconds` with the log.
    pub async fn until(&mut self, what: &str, seconds: f64, done: impl Fn(&Console) -> bool) {
        let start = Instant::now();
        loop {
            let snapshot = self.frame();
            if done(&snapshot.console) {
                return;
            }
            assert!(
                start.elapsed().as_secs_f64() < seconds,
                "{what} did not happen in {seconds} s: {:?}",
                snapshot.console.log
            );
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
    }

    /// Snapshots for `seconds`, calling `each` on every one.
    pub async fn for_a_while(&mut self, seconds: f64, mut each: impl FnMut(&Console)) {
        let start = Instant::now();
        while start.elapsed().as_secs_f64() < seconds {
            let snapshot = self.frame();
            each(&snapshot.console);
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
    }

    /// Quit (a quick-stop goes out), end the controller, close the recording.
    pub async fn quit(self) {
        self.char('q');
        let Handle { inputs, thread, .. } = self.handle;
        drop(inputs);
        tokio::task::spawn_blocking(move || thread.join()).await.expect("joined").expect("no panic");
        if let Some(v) = self.viewer {
            tokio::task::spawn_blocking(move || v.finish()).await.expect("joined");
        }
        if let Some(r) = &self.recorder {
            r.finish();
        }
    }
}
