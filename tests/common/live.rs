//! The console's real loops on tokio (`drive` and the keys of `Session`) against
//! a pack, with the frame-by-frame work of the terminal loop done by hand: the
//! rig the fault, recording and soak tests share.

use crossterm::event::{KeyCode, KeyEvent, KeyModifiers};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use tendon::console::keymap::Keymap;
use tendon::console::run::{Session, Shared, drive, lock, record_frame};
use tendon::console::state::Console;
use tendon::link::transport::Link;
use tendon::profile::{BUILTIN_TEXT, Profile};
use tendon::record::{QUEUE, Recorder, SessionRecord};
use tokio::sync::mpsc;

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
        let path = std::env::temp_dir().join(format!("tendon-cut-{}-{name}.toml", std::process::id()));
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
    pub shared: Shared,
    pub session: Option<Session>,
    pub recorder: Option<Arc<Recorder>>,
    pub keymap: Keymap,
    stream: tokio::task::JoinHandle<()>,
    logged: u64,
}

impl Live {
    /// Start the link loop on `link` at `rate_hz`, recording to `record` if given.
    pub fn start(link: Link, rate_hz: f64, record: Option<&std::path::Path>) -> Live {
        let profile = Profile::builtin().expect("valid");
        let shared: Shared = Arc::new(Mutex::new(Console::new(profile)));
        let recorder = record.map(|path| {
            let about = SessionRecord {
                version: "test".into(),
                link: "test".into(),
                profile_source: "built-in".into(),
                profile_toml: BUILTIN_TEXT.into(),
            };
            Arc::new(Recorder::start(path, about, QUEUE).expect("a recording"))
        });
        let (commands, outgoing) = mpsc::unbounded_channel();
        let period = Duration::from_secs_f64(1.0 / rate_hz);
        let stream =
            tokio::spawn(drive(link, shared.clone(), outgoing, recorder.clone(), period, Duration::from_millis(250)));
        let session = Session { shared: shared.clone(), commands, recorder: recorder.clone() };
        Live { shared, session: Some(session), recorder, keymap: Keymap::builtin().expect("valid"), stream, logged: 0 }
    }

    pub fn console(&self) -> std::sync::MutexGuard<'_, Console> {
        lock(&self.shared)
    }

    /// A key as the terminal would deliver it; true when it quits.
    pub fn key(&self, code: KeyCode, modifiers: KeyModifiers) -> bool {
        self.session.as_ref().expect("running").press(&self.keymap, &KeyEvent::new(code, modifiers))
    }

    pub fn char(&self, c: char) -> bool {
        let modifiers = if c.is_ascii_uppercase() { KeyModifiers::SHIFT } else { KeyModifiers::NONE };
        self.key(KeyCode::Char(c), modifiers)
    }

    /// What the terminal loop does each frame: fit the measured shapes, record.
    pub fn frame(&mut self) -> Console {
        let snapshot = {
            let mut c = lock(&self.shared);
            c.refresh_measured();
            c.clone()
        };
        if let Some(r) = &self.recorder {
            record_frame(r, &snapshot, &mut self.logged);
        }
        snapshot
    }

    /// Frames every 50 ms until `done`; fails after `seconds` with the log.
    pub async fn until(&mut self, what: &str, seconds: f64, done: impl Fn(&Console) -> bool) {
        let start = Instant::now();
        loop {
            let snapshot = self.frame();
            if done(&snapshot) {
                return;
            }
            assert!(
                start.elapsed().as_secs_f64() < seconds,
                "{what} did not happen in {seconds} s: {:?}",
                snapshot.log
            );
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
    }

    /// Frames for `seconds`, calling `each` on every one.
    pub async fn for_a_while(&mut self, seconds: f64, mut each: impl FnMut(&Console)) {
        let start = Instant::now();
        while start.elapsed().as_secs_f64() < seconds {
            let snapshot = self.frame();
            each(&snapshot);
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
    }

    /// Quit (a quick-stop goes out), end the loop, close the recording.
    pub async fn quit(mut self) {
        self.char('q');
        self.session.take();
        tokio::time::timeout(Duration::from_secs(2), self.stream).await.expect("the loop ends").expect("no panic");
        if let Some(r) = &self.recorder {
            r.finish();
        }
    }
}
