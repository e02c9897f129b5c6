//! The viewer's thread: it takes the stream's samples, builds the scene's
//! messages from them, records them, and serves them live to Foxglove through
//! the SDK's WebSocket server. Nothing here can hold the stream: samples are
//! offered on a bounded queue (a full queue skips the sample and counts it),
//! and the SDK queues each viewer's messages on its own bounded, lossy queue
//! (a viewer that stalls loses its oldest messages, not the stream its ticks).
//!
//! Read-only: the server advertises no capability a viewer could publish,
//! call a service or set a parameter with, and the listener ignores anything
//! a viewer sends.

use super::sample::ViewSample;
use super::scene::Scene;
use super::{Kind, ViewMessage, topic};
use crate::profile::Profile;
use crate::record::{Record, Recorder};
use std::collections::BTreeMap;
use std::net::SocketAddr;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::time::Duration;

/// Samples per second the stream offers: what a viewer can take, whatever the
/// stream's rate.
pub const RATE_HZ: f64 = 30.0;
/// Samples waiting at most (a fraction of a second).
const QUEUE: usize = 8;
/// Messages the SDK keeps for each viewer that has not taken them (about a
/// second of the scene); beyond that it drops the oldest.
const BACKLOG: usize = 512;
/// The default address: this machine only. A remote viewer comes in over SSH.
pub const DEFAULT_ADDRESS: &str = "127.0.0.1:8765";

/// What the viewer's thread counts, for the screen.
#[derive(Default)]
struct Counters {
    viewers: AtomicUsize,
    /// Samples not taken because the viewer's thread was behind.
    skipped: AtomicU64,
    /// A viewer subscribed: every group goes out with the next sample.
    send_all: AtomicBool,
}

/// What the link panel shows of the live view.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ViewerView {
    /// Where the live server listens (`None`: the scene is only recorded).
    pub address: Option<String>,
    pub viewers: usize,
    pub skipped: u64,
}

/// Counts viewers and asks for the whole scene when one subscribes. A viewer's
/// messages, advertisements and requests are ignored: they reach nothing.
struct Listener(Arc<Counters>);

impl foxglove::websocket::ServerListener for Listener {
    fn on_client_connect(&self) {
        self.0.viewers.fetch_add(1, Ordering::Relaxed);
    }

    fn on_client_disconnect(&self) {
        let _ = self.0.viewers.fetch_update(Ordering::Relaxed, Ordering::Relaxed, |n| n.checked_sub(1));
    }

    fn on_subscribe(&self, _client: foxglove::websocket::Client, _channel: foxglove::websocket::ChannelView) {
        self.0.send_all.store(true, Ordering::Relaxed);
    }
}

/// The stream's end of the viewer.
#[derive(Debug)]
pub struct Viewer {
    tx: std::sync::Mutex<Option<tokio::sync::mpsc::Sender<ViewSample>>>,
    counters: Arc<Counters>,
    address: Option<SocketAddr>,
    thread: std::sync::Mutex<Option<std::thread::JoinHandle<()>>>,
}

impl std::fmt::Debug for Counters {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Counters").finish_non_exhaustive()
    }
}

/// Why the live view did not start.
#[derive(Debug, thiserror::Error)]
pub enum StartError {
    #[error(
        "cannot start the Foxglove live view on {address}: {reason}; give --foxglove a free port \
         (e.g. --foxglove 127.0.0.1:8766) or stop what uses it"
    )]
    Bind { address: String, reason: String },
    #[error("cannot start the viewer's thread: {0}")]
    Thread(String),
}

impl Viewer {
    /// Start the viewer's thread: it records the scene when `recorder` is
    /// given, and serves it live on `live`. Returns once the server listens
    /// (or could not).
    pub fn start(
        profile: Arc<Profile>,
        live: Option<SocketAddr>,
        recorder: Option<Arc<Recorder>>,
    ) -> Result<Viewer, StartError> {
        let (tx, rx) = tokio::sync::mpsc::channel(QUEUE);
        let counters = Arc::new(Counters::default());
        let (ready_tx, ready_rx) = std::sync::mpsc::channel();
        let thread_counters = counters.clone();
        let thread = std::thread::Builder::new()
            .name("tendon-viewer".into())
            .spawn(move || {
                let runtime = match tokio::runtime::Builder::new_current_thread().enable_all().build() {
                    Ok(r) => r,
                    Err(e) => {
                        let _ = ready_tx.send(Err(StartError::Thread(e.to_string())));
                        return;
                    }
                };
                runtime.block_on(serve(profile, live, recorder, rx, thread_counters, ready_tx));
            })
            .map_err(|e| StartError::Thread(e.to_string()))?;
        match ready_rx.recv() {
            Ok(Ok(address)) => Ok(Viewer {
                tx: std::sync::Mutex::new(Some(tx)),
                counters,
                address,
                thread: std::sync::Mutex::new(Some(thread)),
            }),
            Ok(Err(e)) => Err(e),
            Err(_) => Err(StartError::Thread("the viewer's thread ended before it started".into())),
        }
    }

    /// Where the live server listens, once started.
    pub fn address(&self) -> Option<SocketAddr> {
        self.address
    }

    /// Hand a sample over; never waits. False (and counted) when the viewer's
    /// thread is behind: the caller offers its messages again with the next.
    pub fn offer(&self, sample: ViewSample) -> bool {
        let tx = self.tx.lock().unwrap_or_else(|p| p.into_inner());
        match tx.as_ref().map(|tx| tx.try_send(sample).is_ok()) {
            Some(true) => true,
            _ => {
                self.counters.skipped.fetch_add(1, Ordering::Relaxed);
                false
            }
        }
    }

    pub fn view(&self) -> ViewerView {
        let c = &self.counters;
        ViewerView {
            address: self.address.map(|a| a.to_string()),
            viewers: c.viewers.load(Ordering::Relaxed),
            skipped: c.skipped.load(Ordering::Relaxed),
        }
    }

    /// Stop taking samples, build (and record) what has queued, stop the server.
    pub fn finish(&self) {
        // Closing the queue ends the thread's loop.
        self.tx.lock().unwrap_or_else(|p| p.into_inner()).take();
        if let Some(thread) = self.thread.lock().unwrap_or_else(|p| p.into_inner()).take() {
            let _ = thread.join();
        }
    }
}

impl Drop for Viewer {
    fn drop(&mut self) {
        self.finish();
    }
}

/// Every topic the scene may use, with its schema: advertised from the start,
/// so that a viewer sees the robot's channels as soon as it connects.
fn topics(profile: &Profile) -> Vec<(String, Kind)> {
    let mut out = vec![
        (topic::FRAMES.to_string(), Kind::FrameTransforms),
        (topic::PLAN.to_string(), Kind::SceneUpdate),
        (topic::TRAIL.to_string(), Kind::SceneUpdate),
        (topic::TARGET.to_string(), Kind::SceneUpdate),
        (topic::PLOT.to_string(), Kind::Plot),
        (topic::LOG.to_string(), Kind::Log),
    ];
    for arm in &profile.arms {
        for group in ["commanded", "measured", "clearance"] {
            out.push((topic::arm(&arm.name, group), Kind::SceneUpdate));
        }
    }
    out
}

async fn serve(
    profile: Arc<Profile>,
    live: Option<SocketAddr>,
    recorder: Option<Arc<Recorder>>,
    mut rx: tokio::sync::mpsc::Receiver<ViewSample>,
    counters: Arc<Counters>,
    ready: std::sync::mpsc::Sender<Result<Option<SocketAddr>, StartError>>,
) {
    let context = foxglove::Context::new();
    let mut channels: BTreeMap<String, Arc<foxglove::RawChannel>> = BTreeMap::new();
    let server = match live {
        None => None,
        Some(address) => {
            for (name, kind) in topics(&profile) {
                match context
                    .channel_builder(name.clone())
                    .message_encoding(kind.encoding())
                    .schema(kind.schema())
                    .build_raw()
                {
                    Ok(c) => {
                        channels.insert(name, c);
                    }
                    Err(e) => tracing::warn!(topic = name, error = %e, "cannot make the live view's channel"),
                }
            }
            let started = foxglove::WebSocketServer::new()
                .name(format!("tendon {} ({})", env!("CARGO_PKG_VERSION"), profile.name))
                .context(&context)
                .bind(address.ip().to_string(), address.port())
                .message_backlog_size(BACKLOG)
                .listener(Arc::new(Listener(counters.clone())))
                .start()
                .await;
            match started {
                // Port 0 asks for any free port: the one bound is the server's.
                Ok(handle) => Some((SocketAddr::new(address.ip(), handle.port()), handle)),
                Err(e) => {
                    let _ = ready.send(Err(StartError::Bind { address: address.to_string(), reason: e.to_string() }));
                    return;
                }
            }
        }
    };
    let _ = ready.send(Ok(server.as_ref().map(|(bound, _)| *bound)));
    let mut scene = Scene::new(profile);
    while let Some(sample) = rx.recv().await {
        if counters.send_all.swap(false, Ordering::Relaxed) {
            scene.send_all();
        }
        for message in scene.update(&sample) {
            publish(&channels, &message);
            if let Some(r) = &recorder {
                r.record_at(message.time_ns, Record::View(message));
            }
        }
    }
    if let Some((_, server)) = server {
        // A viewer that does not close in time is cut off.
        let _ = tokio::time::timeout(Duration::from_secs(1), server.stop().wait()).await;
    }
}

fn publish(channels: &BTreeMap<String, Arc<foxglove::RawChannel>>, message: &ViewMessage) {
    let Some(channel) = channels.get(&message.topic) else { return };
    if channel.has_sinks() {
        channel.log_with_meta(&message.data, foxglove::PartialMetadata { log_time: Some(message.time_ns) });
    }
}
