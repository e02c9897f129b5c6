//! Diagnostics (`tracing`) kept off the real-time path. An event is formatted
//! on the thread that makes it and handed to a writer thread through a bounded
//! queue (`tracing-appender`'s non-blocking writer): the stream never waits on
//! the disk, a full pipe or a slow terminal. When the writer falls so far
//! behind that the queue is full, new lines are dropped, counted, and the
//! count is said (by the console while it runs) and logged at exit.

use anyhow::Context;
use std::io::Write;
use std::path::Path;
use std::sync::OnceLock;
use std::time::Duration;
use tracing_appender::non_blocking::{ErrorCounter, NonBlockingBuilder, WorkerGuard};

/// Lines the queue holds for the writer before new ones are dropped.
pub const QUEUE_LINES: usize = 16_384;
/// How long the program waits at exit for the writer to empty the queue.
pub const FLUSH_WAIT: Duration = Duration::from_millis(1500);

static DROPPED: OnceLock<ErrorCounter> = OnceLock::new();

/// The writer thread's guard: keep it for the program's life. Dropping it
/// logs how many lines were dropped, if any, and waits (up to `FLUSH_WAIT`)
/// for the queue to reach the file.
#[must_use = "diagnostics stop when the guard is dropped"]
pub struct Guard {
    worker: Option<WorkerGuard>,
}

/// Log to `path` (appended to), at debug level and without colours.
pub fn to_file(path: &Path) -> anyhow::Result<Guard> {
    let file = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(path)
        .with_context(|| format!("cannot open log file {}", path.display()))?;
    to_writer(file)
}

/// Log to `writer` through the queue; fails if diagnostics were started already.
pub fn to_writer(writer: impl Write + Send + 'static) -> anyhow::Result<Guard> {
    let (queue, worker) = NonBlockingBuilder::default()
        .lossy(true)
        .buffered_lines_limit(QUEUE_LINES)
        .thread_name("tendon-log")
        .finish(writer);
    let counter = queue.error_counter();
    tracing_subscriber::fmt()
        .with_writer(queue)
        .with_ansi(false)
        .with_max_level(tracing::Level::DEBUG)
        .try_init()
        .map_err(|e| anyhow::anyhow!("cannot start logging: {e}"))?;
    // The first start wins (try_init refuses a second): its counter is the one.
    let _ = DROPPED.set(counter);
    Ok(Guard { worker: Some(worker) })
}

/// Lines dropped so far because the writer could not keep up (0 when
/// nothing is logged).
pub fn dropped() -> usize {
    DROPPED.get().map_or(0, ErrorCounter::dropped_lines)
}

/// What to tell the operator about `n` lines dropped.
pub fn dropped_words(n: usize) -> String {
    format!(
        "{n} lines of diagnostics dropped: the log file cannot keep up (a slow or full disk?); the robot is not \
         affected, but the log has gaps"
    )
}

impl Drop for Guard {
    fn drop(&mut self) {
        let n = dropped();
        if n > 0 {
            tracing::warn!(dropped = n, "{}", dropped_words(n));
        }
        let Some(worker) = self.worker.take() else { return };
        // The guard's own drop waits for the writer, and prints (to stdout,
        // which a hung-up terminal no longer has) when the writer is stuck:
        // on a thread of its own, so that the exit waits a bounded time and
        // never panics.
        let (done, wait) = std::sync::mpsc::channel();
        let flushed = std::thread::Builder::new().name("tendon-log-flush".into()).spawn(move || {
            drop(worker);
            let _ = done.send(());
        });
        if flushed.is_ok() {
            let _ = wait.recv_timeout(FLUSH_WAIT);
        }
    }
}
