//! The mock pack on a wire: a 1 kHz control loop that steps the simulation,
//! takes the console's frames, answers commands and streams telemetry, through
//! optional impairments (loss, delay, corruption) for tests and rehearsals.
//! On a serial line with a baud rate, telemetry is decimated to what the line
//! carries (`line::telemetry_period_ms`) and skipped while the line is busy;
//! acknowledgements and welcomes are never held back.

use super::{Bus, Pack, SimBus};
use crate::link::framing::{SerialDecoder, encode_serial};
use crate::link::line::{Line, telemetry_period_ms};
use crate::link::protocol::{Frame, FrameError, MAX_FRAME, encode};
use crate::link::transport::Channel;
use std::collections::VecDeque;
use std::net::SocketAddr;
use std::sync::{Arc, Mutex};
use std::time::Duration;
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::UdpSocket;
use tokio::time::{Instant, MissedTickBehavior, interval};
use tokio_serial::SerialStream;

/// What the link does to frames, each way.
#[derive(Debug, Clone, Copy, Default)]
pub struct Impairments {
    /// Probability that a frame is lost.
    pub drop: f64,
    /// Added latency.
    pub delay: Duration,
    /// Probability that one byte of a frame is flipped.
    pub corrupt: f64,
    pub seed: u64,
}

/// Frames held back by the impairments, and what they did.
#[derive(Debug, Default)]
struct Lane {
    queue: VecDeque<(Instant, Option<SocketAddr>, Vec<u8>)>,
    dropped: u64,
    corrupted: u64,
}

/// What the impairments did, for tests and the log.
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq)]
pub struct ImpairmentCounts {
    pub dropped_in: u64,
    pub corrupted_in: u64,
    pub dropped_out: u64,
    pub corrupted_out: u64,
}

struct Impairer {
    settings: Impairments,
    rng: super::XorShift,
    inbound: Lane,
    outbound: Lane,
}

impl Impairer {
    fn chance(&mut self) -> f64 {
        self.rng.uniform()
    }

    fn admit(&mut self, inbound: bool, from: Option<SocketAddr>, mut bytes: Vec<u8>, now: Instant) {
        let (drop, corrupt) = (self.chance() < self.settings.drop, self.chance() < self.settings.corrupt);
        let at = (self.chance() * bytes.len() as f64) as usize;
        let due = now + self.settings.delay;
        let lane = if inbound { &mut self.inbound } else { &mut self.outbound };
        if drop {
            lane.dropped += 1;
            return;
        }
        if corrupt && !bytes.is_empty() {
            lane.corrupted += 1;
            let i = at.min(bytes.len() - 1);
            bytes[i] ^= 0x5A;
        }
        lane.queue.push_back((due, from, bytes));
    }

    fn due(lane: &mut Lane, now: Instant) -> Vec<(Option<SocketAddr>, Vec<u8>)> {
        let mut out = Vec::new();
        while lane.queue.front().is_some_and(|(due, _, _)| *due <= now) {
            if let Some((_, from, bytes)) = lane.queue.pop_front() {
                out.push((from, bytes));
            }
        }
        out
    }
}

/// The pack's end of a wire.
#[derive(Debug)]
pub enum PackWire {
    Udp(UdpSocket),
    /// A serial line with no rate (a pseudo-terminal): telemetry every 1 ms, unpaced.
    Serial(SerialStream),
    /// A serial line at `baud`: telemetry as often as the line's budget allows.
    SerialAt {
        stream: SerialStream,
        baud: u32,
    },
    Channel(Channel),
}

/// How the pack's telemetry is paced on its wire.
#[derive(Debug)]
struct Pacing {
    /// Telemetry at most this often.
    period: Duration,
    /// The serial line's transmit queue, if it has a rate.
    line: Option<Line>,
}

impl Pacing {
    fn of(wire: &PackWire) -> Pacing {
        match wire {
            PackWire::SerialAt { baud, .. } => {
                Pacing { period: Duration::from_millis(telemetry_period_ms(*baud)), line: Some(Line::new(*baud)) }
            }
            PackWire::Udp(_) | PackWire::Serial(_) | PackWire::Channel(_) => {
                Pacing { period: Duration::from_millis(1), line: None }
            }
        }
    }

    /// Whether the line is still sending: telemetry then waits for a later
    /// tick, so that an acknowledgement waits behind at most one telemetry
    /// frame. (No slack: the period leaves the line idle before each frame.)
    fn busy(&self, now: Instant) -> bool {
        self.line.is_some_and(|l| l.busy(now.into_std(), Duration::ZERO))
    }
}

/// The shared view of a running mock pack.
pub type Shared<B = SimBus> = Arc<Mutex<Pack<B>>>;

/// Run the pack on `wire` until the wire fails or the task is dropped. The
/// impairment counts are written to `counts` as they change.
pub async fn serve<B: Bus + 'static>(
    pack: Shared<B>,
    mut wire: PackWire,
    impairments: Impairments,
    counts: Arc<Mutex<ImpairmentCounts>>,
) -> std::io::Result<()> {
    let mut pacing = Pacing::of(&wire);
    let start = Instant::now();
    let mut telemetry_due = start;
    let mut tick = interval(Duration::from_millis(1));
    // A late tick is made up at once: telemetry is 1 kHz on average
    // (docs/protocol.md), however late this machine wakes the loop.
    tick.set_missed_tick_behavior(MissedTickBehavior::Burst);
    let mut impairer = Impairer {
        settings: impairments,
        rng: super::XorShift::new(impairments.seed),
        inbound: Lane::default(),
        outbound: Lane::default(),
    };
    let mut serial = SerialDecoder::new();
    let mut datagram = vec![0u8; 2048];
    // The pack's key is fixed once it serves: its signer, taken once.
    let signer = pack.lock().map_err(|_| std::io::Error::other("mock pack state poisoned"))?.signer().clone();
    loop {
        tokio::select! {
            _ = tick.tick() => {
                let now = Instant::now();
                let seconds = (now - start).as_secs_f64();
                // Each frame with where it goes: a reply back to the frame it
                // answers (a welcome to its hello's address), telemetry to the session's.
                let mut replies: Vec<(Frame, Option<SocketAddr>)> = Vec::new();
                {
                    let mut p = pack.lock().map_err(|_| std::io::Error::other("mock pack state poisoned"))?;
                    let inbound = Impairer::due(&mut impairer.inbound, now);
                    let muted = p.muted;
                    for (from, bytes) in inbound.into_iter().filter(|_| !muted) {
                        replies.extend(p.receive(&bytes, from, seconds).map(|f| (f, from)));
                    }
                    p.step(seconds);
                    // Telemetry only once a session has named the console, and
                    // only to it (docs/protocol.md, "Sessions"); after the
                    // acknowledgements and welcomes of the tick, never before.
                    if p.peer().is_some() && !p.muted && now >= telemetry_due {
                        if pacing.busy(now) {
                            // Tried again next tick, before a sequence number is taken.
                            p.stats.skipped += 1;
                        } else {
                            let to = p.peer().flatten();
                            replies.push((p.telemetry(), to));
                            // On schedule: a late frame is made up by the
                            // next ticks (the line's budget still holds on
                            // serial), but not a long stall's worth.
                            telemetry_due += pacing.period;
                            if telemetry_due + 10 * pacing.period <= now {
                                telemetry_due = now + pacing.period;
                            }
                        }
                    }
                }
                // Encoded for the wire before the impairments, so that corruption
                // hits the bytes that travel (on serial, COBS and its delimiter too).
                for (frame, to) in replies {
                    let mut bytes = Vec::with_capacity(MAX_FRAME + 8);
                    match &wire {
                        PackWire::Serial(_) | PackWire::SerialAt { .. } => encode_serial(&frame, &signer, &mut bytes),
                        PackWire::Udp(_) | PackWire::Channel(_) => encode(&frame, &signer, &mut bytes),
                    }
                    impairer.admit(false, to, bytes, now);
                }
                for (to, bytes) in Impairer::due(&mut impairer.outbound, now) {
                    match &mut wire {
                        PackWire::Udp(socket) => {
                            if let Some(peer) = to {
                                // A full socket buffer drops the frame, as a network would.
                                let _ = socket.try_send_to(&bytes, peer);
                            }
                        }
                        PackWire::Serial(stream) | PackWire::SerialAt { stream, .. } => {
                            let at = Instant::now();
                            stream.write_all(&bytes).await?;
                            if let Some(line) = &mut pacing.line {
                                line.wrote(bytes.len(), at.into_std());
                            }
                        }
                        PackWire::Channel(c) => {
                            if c.tx.send(bytes).is_err() {
                                return Ok(());
                            }
                        }
                    }
                }
                if let Ok(mut c) = counts.lock() {
                    *c = ImpairmentCounts {
                        dropped_in: impairer.inbound.dropped,
                        corrupted_in: impairer.inbound.corrupted,
                        dropped_out: impairer.outbound.dropped,
                        corrupted_out: impairer.outbound.corrupted,
                    };
                }
            }
            received = receive(&mut wire, &mut datagram, &mut serial) => {
                let now = Instant::now();
                for (from, bytes) in received? {
                    match bytes {
                        Ok(bytes) => impairer.admit(true, from, bytes, now),
                        Err(error) => {
                            if let Ok(mut p) = pack.lock() {
                                p.stats.count_error(error);
                            }
                        }
                    }
                }
            }
        }
    }
}

/// A frame's bytes, or why the serial framing refused it.
type Received = Vec<(Option<SocketAddr>, Result<Vec<u8>, FrameError>)>;

/// Whatever arrives next: datagrams with their sender, or frames off the serial line.
async fn receive(wire: &mut PackWire, datagram: &mut [u8], serial: &mut SerialDecoder) -> std::io::Result<Received> {
    match wire {
        PackWire::Udp(socket) => {
            let (n, from) = socket.recv_from(datagram).await?;
            Ok(vec![(Some(from), Ok(datagram[..n].to_vec()))])
        }
        PackWire::Channel(c) => match c.rx.recv().await {
            Some(bytes) => Ok(vec![(None, Ok(bytes))]),
            None => std::future::pending().await,
        },
        PackWire::Serial(stream) | PackWire::SerialAt { stream, .. } => {
            let n = stream.read(datagram).await?;
            if n == 0 {
                return Err(std::io::Error::from(std::io::ErrorKind::UnexpectedEof));
            }
            let mut frames = Vec::new();
            // Frames go on as their bytes, through the same impairments as UDP.
            serial.push_raw(&datagram[..n], |raw| frames.push((None, raw)));
            Ok(frames)
        }
    }
}

/// A mock pack running on its own task; stopped when dropped.
#[derive(Debug)]
pub struct Running<B: Bus + 'static = SimBus> {
    pub pack: Shared<B>,
    pub counts: Arc<Mutex<ImpairmentCounts>>,
    task: tokio::task::JoinHandle<std::io::Result<()>>,
}

impl<B: Bus + 'static> Drop for Running<B> {
    fn drop(&mut self) {
        self.task.abort();
    }
}

/// Start `pack` serving `wire` on the current tokio runtime.
pub fn spawn<B: Bus + 'static>(pack: Pack<B>, wire: PackWire, impairments: Impairments) -> Running<B> {
    let pack = Arc::new(Mutex::new(pack));
    let counts = Arc::new(Mutex::new(ImpairmentCounts::default()));
    let task = tokio::spawn(serve(pack.clone(), wire, impairments, counts.clone()));
    Running { pack, counts, task }
}

/// An in-process mock pack and the console's link to it.
pub fn in_process<B: Bus + 'static>(
    pack: Pack<B>,
    impairments: Impairments,
) -> (crate::link::transport::Link, Running<B>) {
    let (console, pack_end) = Channel::pair();
    let key = crate::link::auth::Key::unauthenticated();
    let running = spawn(pack, PackWire::Channel(pack_end), impairments);
    (crate::link::transport::Link::channel(console, &key), running)
}

/// Open the console's link at `address`; for `mock`, start an in-process pack
/// simulating `profile` (kept running as long as the returned handle lives).
pub async fn connect(
    address: &crate::link::transport::Address,
    profile: &crate::profile::Profile,
    key: &crate::link::auth::Key,
) -> Result<(crate::link::transport::Link, Option<Running>), crate::link::transport::LinkError> {
    match address {
        crate::link::transport::Address::Mock => {
            let (link, running) =
                in_process(Pack::new(super::PackConfig::from_profile(profile)), Impairments::default());
            Ok((link, Some(running)))
        }
        other => Ok((crate::link::transport::Link::open_polled(other, key).await?, None)),
    }
}
