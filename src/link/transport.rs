//! The console's end of a link: one `Link` over UDP, a serial line or an
//! in-process channel to the mock pack. Signs every frame, asks for a session
//! and sends in it; takes only signed, newer frames of its session, counting
//! everything it refuses. Nothing here prints: the console owns the terminal.

use super::auth::{Key, Signer};
use super::framing::{SerialDecoder, encode_serial};
use super::line::{Line, SETPOINT_BYTES};
use super::protocol::{Frame, FrameError, MAX_FRAME, Message, decode, encode};
use super::session::ConsoleSession;
use super::stats::LinkStats;
use std::collections::VecDeque;
use std::fmt;
use std::str::FromStr;
use std::time::{Duration, Instant};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::UdpSocket;
use tokio::sync::mpsc;
use tokio_serial::{SerialPortBuilderExt, SerialStream};

/// Where the pack is: `udp://HOST:PORT`, `serial:PATH@BAUD` or `mock`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Address {
    Udp(String),
    Serial { path: String, baud: u32 },
    Mock,
}

impl FromStr for Address {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        if s == "mock" {
            return Ok(Address::Mock);
        }
        if let Some(host) = s.strip_prefix("udp://") {
            if !host.contains(':') {
                return Err(format!("\"{s}\" has no port; write udp://HOST:PORT, e.g. udp://192.168.1.50:9000"));
            }
            return Ok(Address::Udp(host.to_string()));
        }
        if let Some(rest) = s.strip_prefix("serial:") {
            let (path, baud) = rest.rsplit_once('@').ok_or_else(|| {
                format!("\"{s}\" has no baud rate; write serial:PATH@BAUD, e.g. serial:/dev/ttyUSB0@921600")
            })?;
            let baud = baud.parse::<u32>().map_err(|_| format!("baud rate \"{baud}\" is not a whole number"))?;
            if path.is_empty() || baud == 0 {
                return Err(format!("\"{s}\" needs a device path and a baud rate above 0"));
            }
            return Ok(Address::Serial { path: path.to_string(), baud });
        }
        Err(format!("unknown link \"{s}\"; use udp://HOST:PORT, serial:PATH@BAUD or mock"))
    }
}

impl fmt::Display for Address {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Address::Udp(host) => write!(f, "udp://{host}"),
            Address::Serial { path, baud } => write!(f, "serial:{path}@{baud}"),
            Address::Mock => write!(f, "mock"),
        }
    }
}

#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum LinkError {
    #[error("cannot open {address}: {reason}")]
    Open { address: String, reason: String },
    #[error("link I/O failed: {0}")]
    Io(#[from] std::io::Error),
    #[error("the mock pack has stopped")]
    Closed,
    #[error(
        "no welcome from the pack within {after:?}: check the address, that the pack runs, and that both \
         ends have the same key (--key)"
    )]
    NoWelcome { after: Duration },
}

/// Bytes to and from an in-process pack.
#[derive(Debug)]
pub struct Channel {
    pub tx: mpsc::UnboundedSender<Vec<u8>>,
    pub rx: mpsc::UnboundedReceiver<Vec<u8>>,
}

impl Channel {
    /// Two connected ends.
    pub fn pair() -> (Channel, Channel) {
        let (a_tx, b_rx) = mpsc::unbounded_channel();
        let (b_tx, a_rx) = mpsc::unbounded_channel();
        (Channel { tx: a_tx, rx: a_rx }, Channel { tx: b_tx, rx: b_rx })
    }
}

#[derive(Debug)]
enum Wire {
    Udp(UdpSocket),
    /// A UDP socket outside the runtime's reactor, read only when asked
    /// (`try_frame`): the console's stream takes its telemetry at its tick,
    /// and a socket the reactor watched would wake it for every datagram.
    PolledUdp(std::net::UdpSocket),
    Serial {
        stream: SerialStream,
        decoder: SerialDecoder,
        ready: VecDeque<Result<Frame, FrameError>>,
        /// The line's transmit queue at its baud; `None` for a line with no
        /// rate (a pseudo-terminal), where nothing is paced.
        line: Option<Line>,
    },
    Channel(Channel),
}

/// The console's end of the link.
#[derive(Debug)]
pub struct Link {
    wire: Wire,
    signer: Signer,
    session: ConsoleSession,
    /// When the last hello went out.
    hello_at: Option<Instant>,
    pub stats: LinkStats,
    last_received: Option<Instant>,
    buffer: Vec<u8>,
    /// Send times of the latest setpoints, by sequence, for the round trip.
    sent_times: Vec<(u64, Instant)>,
    /// The setpoint the pack last reported applied.
    last_applied: u64,
    /// No frame taken for longer than this, and the console asks for a new
    /// session (the pack may have restarted), keeping the old one meanwhile.
    resync_after: Duration,
}

/// Hellos are sent at most this often while the console waits for a welcome.
pub const HELLO_EVERY: Duration = Duration::from_millis(50);

/// Setpoints remembered for the round-trip time: a second's worth at 1 kHz.
const SENT_TIMES: usize = 1024;
/// The gap before a new hello unless set: the console's default link timeout (`--timeout-ms`).
pub const RESYNC_AFTER: Duration = Duration::from_millis(250);

impl Link {
    fn new(wire: Wire, key: &Key) -> Self {
        Link {
            wire,
            signer: Signer::new(key),
            session: ConsoleSession::default(),
            hello_at: None,
            stats: LinkStats::default(),
            last_received: None,
            buffer: Vec::with_capacity(2 * MAX_FRAME),
            sent_times: vec![(0, Instant::now()); SENT_TIMES],
            last_applied: 0,
            resync_after: RESYNC_AFTER,
        }
    }

    /// After a silence longer than `gap` the pack may have restarted (and
    /// forgotten the session): the console says hello again. It sets this to
    /// its link-loss timeout.
    pub fn set_resync_after(&mut self, gap: Duration) {
        self.resync_after = gap;
    }

    /// Open a UDP or serial link (`Address::Mock` needs a pack: see `Link::channel`).
    pub async fn open(address: &Address, key: &Key) -> Result<Link, LinkError> {
        let fail = |reason: String| LinkError::Open { address: address.to_string(), reason };
        match address {
            Address::Udp(host) => {
                let socket = UdpSocket::bind("0.0.0.0:0").await.map_err(|e| fail(e.to_string()))?;
                socket.connect(host).await.map_err(|e| fail(e.to_string()))?;
                Ok(Link::new(Wire::Udp(socket), key))
            }
            Address::Serial { path, baud } => {
                let stream = tokio_serial::new(path, *baud).open_native_async().map_err(|e| fail(e.to_string()))?;
                Ok(Link::serial_at(stream, key, *baud))
            }
            Address::Mock => Err(fail("the mock pack is in-process; start it with pack::serve::spawn".into())),
        }
    }

    /// `open`, but a UDP link is read only by `try_frame` (or by polling, once a
    /// millisecond, in `next_frame`).
    pub async fn open_polled(address: &Address, key: &Key) -> Result<Link, LinkError> {
        let Address::Udp(host) = address else { return Link::open(address, key).await };
        let fail = |reason: String| LinkError::Open { address: address.to_string(), reason };
        let socket = std::net::UdpSocket::bind("0.0.0.0:0").map_err(|e| fail(e.to_string()))?;
        let peer = tokio::net::lookup_host(host.as_str())
            .await
            .map_err(|e| fail(e.to_string()))?
            .next()
            .ok_or_else(|| fail("the host has no address".into()))?;
        socket.connect(peer).map_err(|e| fail(e.to_string()))?;
        socket.set_nonblocking(true).map_err(|e| fail(e.to_string()))?;
        Ok(Link::new(Wire::PolledUdp(socket), key))
    }

    pub fn udp(socket: UdpSocket, key: &Key) -> Link {
        Link::new(Wire::Udp(socket), key)
    }

    /// A serial link with no rate limit: for a pseudo-terminal, which
    /// enforces none. Nothing is paced.
    pub fn serial(stream: SerialStream, key: &Key) -> Link {
        Link::serial_line(stream, key, None)
    }

    /// A serial link at `baud`: setpoints are paced to the line (see `send`).
    pub fn serial_at(stream: SerialStream, key: &Key, baud: u32) -> Link {
        Link::serial_line(stream, key, Some(Line::new(baud)))
    }

    fn serial_line(stream: SerialStream, key: &Key, line: Option<Line>) -> Link {
        Link::new(Wire::Serial { stream, decoder: SerialDecoder::new(), ready: VecDeque::new(), line }, key)
    }

    pub fn channel(channel: Channel, key: &Key) -> Link {
        Link::new(Wire::Channel(channel), key)
    }

    /// Whether frames are signed with the all-zero key (no `--key`).
    pub fn unauthenticated(&self) -> bool {
        self.signer.is_unauthenticated()
    }

    /// The session the pack named in its welcome, if any yet.
    pub fn session(&self) -> Option<u64> {
        self.session.id()
    }

    /// The limits digest of the pack's welcome, if any yet.
    pub fn pack_limits(&self) -> Option<[u8; 8]> {
        self.session.limits
    }

    /// Send one message in the session, with the next sequence number, which
    /// it returns. Before the first welcome nothing but hellos goes out (at
    /// most every `HELLO_EVERY`), and the message is not sent: `None`. After a
    /// silence longer than the resync gap, hellos go out beside the session's
    /// frames until a welcome or a frame of the session comes.
    ///
    /// On a serial line with a baud rate, a setpoint is skipped (`None`,
    /// counted in `stats.skipped`) while the line is still busy with earlier
    /// bytes for longer than one setpoint takes: the next tick's supersedes
    /// it. Commands, hellos and heartbeats always go at once, so a quick-stop
    /// waits behind at most that slack and one setpoint.
    pub async fn send(&mut self, message: Message) -> Result<Option<u64>, LinkError> {
        self.hello_if_due().await?;
        if matches!(message, Message::Setpoint(_)) && self.session.id().is_some() && self.line_busy(Instant::now()) {
            // Before a sequence number is taken: a skipped setpoint is no gap.
            self.stats.skipped += 1;
            return Ok(None);
        }
        let Some(frame) = self.session.frame(message) else { return Ok(None) };
        self.write(&frame).await?;
        if matches!(frame.message, Message::Setpoint(_)) {
            let slot = frame.sequence as usize % SENT_TIMES;
            self.sent_times[slot] = (frame.sequence, Instant::now());
        }
        Ok(Some(frame.sequence))
    }

    /// Say hello if the console has no session, or has heard nothing for the
    /// resync gap, and the last hello is `HELLO_EVERY` old (`send` does this
    /// too; a console that sends nothing else while its link is lost calls it
    /// to find the pack again).
    pub async fn hello_if_due(&mut self) -> Result<(), LinkError> {
        let now = Instant::now();
        let silent = self.last_received.is_none_or(|t| now.duration_since(t) > self.resync_after);
        let hello_due = self.hello_at.is_none_or(|t| now.duration_since(t) >= HELLO_EVERY);
        if (self.session.id().is_none() || silent) && hello_due {
            self.hello(now).await?;
        }
        Ok(())
    }

    /// A hello with a fresh nonce, now.
    async fn hello(&mut self, now: Instant) -> Result<(), LinkError> {
        self.hello_at = Some(now);
        let hello = self.session.hello();
        self.write(&hello).await
    }

    /// Say hello until the pack's welcome starts a session, for at most
    /// `within` (the console's stream needs none of this: its first ticks
    /// say hello). Frames before the welcome are refused and counted.
    pub async fn connect(&mut self, within: Duration) -> Result<(), LinkError> {
        let deadline = Instant::now() + within;
        while self.session.id().is_none() {
            let now = Instant::now();
            if now >= deadline {
                return Err(LinkError::NoWelcome { after: within });
            }
            self.hello(now).await?;
            let wait = HELLO_EVERY.min(deadline - now);
            let until = now + wait;
            while self.session.id().is_none() && Instant::now() < until {
                self.recv(until - Instant::now()).await?;
            }
        }
        // The pack opens the session on the console's first frame of it, and
        // sends telemetry from then on.
        self.send(Message::Heartbeat { time_us: 0 }).await?;
        Ok(())
    }

    /// Sign and write one frame.
    async fn write(&mut self, frame: &Frame) -> Result<(), LinkError> {
        self.buffer.clear();
        match &mut self.wire {
            Wire::Udp(socket) => {
                encode(frame, &self.signer, &mut self.buffer);
                socket.send(&self.buffer).await?;
            }
            Wire::PolledUdp(socket) => {
                encode(frame, &self.signer, &mut self.buffer);
                socket.send(&self.buffer)?;
            }
            Wire::Serial { stream, line, .. } => {
                encode_serial(frame, &self.signer, &mut self.buffer);
                // Queued from when it was handed over, even if the write waits.
                let at = Instant::now();
                stream.write_all(&self.buffer).await?;
                if let Some(line) = line {
                    line.wrote(self.buffer.len(), at);
                }
            }
            Wire::Channel(c) => {
                encode(frame, &self.signer, &mut self.buffer);
                c.tx.send(self.buffer.clone()).map_err(|_| LinkError::Closed)?;
            }
        }
        self.stats.sent += 1;
        Ok(())
    }

    /// Whether the serial line is busy for longer than a setpoint takes on it
    /// (the slack that absorbs a tick's jitter at a rate within the line).
    fn line_busy(&self, now: Instant) -> bool {
        match &self.wire {
            Wire::Serial { line: Some(line), .. } => line.busy(now, line.time(SETPOINT_BYTES)),
            _ => false,
        }
    }

    /// When setpoint `seq` was sent, if it is recent enough to be remembered.
    fn sent_at(&self, seq: u64) -> Option<Instant> {
        let (s, at) = self.sent_times[seq as usize % SENT_TIMES];
        (s == seq && seq != 0).then_some(at)
    }

    /// The next valid, newer frame from the pack, or `None` after `timeout`.
    /// Refused frames are counted in `stats` and skipped.
    pub async fn recv(&mut self, timeout: Duration) -> Result<Option<Frame>, LinkError> {
        match tokio::time::timeout(timeout, self.next_frame()).await {
            Err(_elapsed) => Ok(None),
            Ok(result) => result.map(Some),
        }
    }

    /// The next valid, newer frame from the pack, however long it takes (no
    /// timer: the console's loop, which has its own tick, waits on this 2000
    /// times a second). Cancel-safe: a frame is taken only once it is returned.
    pub async fn next_frame(&mut self) -> Result<Frame, LinkError> {
        loop {
            let decoded = self.next_decoded().await?;
            if let Some(frame) = self.take(decoded) {
                return Ok(frame);
            }
        }
    }

    /// The next valid, newer frame that has already arrived, if any; never
    /// waits and registers nothing with the runtime.
    pub fn try_frame(&mut self) -> Option<Result<Frame, LinkError>> {
        loop {
            let decoded = match &mut self.wire {
                Wire::PolledUdp(socket) => {
                    let mut datagram = [0u8; 2048];
                    match socket.recv(&mut datagram) {
                        Ok(n) => decode(&datagram[..n], &self.signer),
                        Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => return None,
                        Err(e) => return Some(Err(e.into())),
                    }
                }
                Wire::Udp(socket) => {
                    let mut datagram = [0u8; 2048];
                    match socket.try_recv(&mut datagram) {
                        Ok(n) => decode(&datagram[..n], &self.signer),
                        Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => return None,
                        Err(e) => return Some(Err(e.into())),
                    }
                }
                Wire::Channel(c) => match c.rx.try_recv() {
                    Ok(bytes) => decode(&bytes, &self.signer),
                    Err(mpsc::error::TryRecvError::Empty) => return None,
                    Err(mpsc::error::TryRecvError::Disconnected) => return Some(Err(LinkError::Closed)),
                },
                Wire::Serial { .. } => {
                    use futures_util::FutureExt;
                    match self.next_decoded().now_or_never()? {
                        Ok(decoded) => decoded,
                        Err(e) => return Some(Err(e)),
                    }
                }
            };
            if let Some(frame) = self.take(decoded) {
                return Some(Ok(frame));
            }
        }
    }

    /// A decoded frame, if it is signed, of the session (or the welcome that
    /// starts one), newer, and the pack's: counted either way.
    fn take(&mut self, decoded: Result<Frame, FrameError>) -> Option<Frame> {
        let frame = match decoded.and_then(|f| self.session.admit(f, &mut self.stats)) {
            Ok(frame) => frame,
            Err(error) => {
                self.stats.count_error(error);
                return None;
            }
        };
        let now = Instant::now();
        self.last_received = Some(now);
        if matches!(frame.message, Message::Welcome { .. }) {
            // A new session numbers from 1 again: the old send times are not its.
            self.sent_times.fill((0, now));
            self.last_applied = 0;
        }
        // Timed only when the pack reports a newer setpoint applied: a
        // disarmed pack keeps reporting the last one, whose age is not a
        // round trip.
        if let Message::Telemetry(t) = &frame.message
            && t.last_setpoint != self.last_applied
        {
            self.last_applied = t.last_setpoint;
            if let Some(sent) = self.sent_at(t.last_setpoint) {
                self.stats.record_round_trip((now - sent).as_secs_f64());
            }
        }
        Some(frame)
    }

    async fn next_decoded(&mut self) -> Result<Result<Frame, FrameError>, LinkError> {
        match &mut self.wire {
            Wire::Udp(socket) => {
                let mut datagram = [0u8; 2048];
                let n = socket.recv(&mut datagram).await?;
                Ok(decode(&datagram[..n], &self.signer))
            }
            Wire::PolledUdp(socket) => loop {
                let mut datagram = [0u8; 2048];
                match socket.recv(&mut datagram) {
                    Ok(n) => return Ok(decode(&datagram[..n], &self.signer)),
                    Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {
                        tokio::time::sleep(Duration::from_millis(1)).await;
                    }
                    Err(e) => return Err(e.into()),
                }
            },
            Wire::Channel(c) => {
                let bytes = c.rx.recv().await.ok_or(LinkError::Closed)?;
                Ok(decode(&bytes, &self.signer))
            }
            Wire::Serial { stream, decoder, ready, .. } => loop {
                if let Some(f) = ready.pop_front() {
                    return Ok(f);
                }
                let mut chunk = [0u8; 1024];
                let n = stream.read(&mut chunk).await?;
                if n == 0 {
                    return Err(LinkError::Closed);
                }
                decoder.push(&chunk[..n], &self.signer, |f| ready.push_back(f));
            },
        }
    }

    /// Time since the last valid frame from the pack.
    pub fn since_last(&self) -> Option<Duration> {
        self.last_received.map(|t| t.elapsed())
    }

    /// Whether the link counts as lost: no valid frame from the pack for
    /// `timeout` (or none ever, once `timeout` has passed since `opened`).
    pub fn lost(&self, timeout: Duration, opened: Instant) -> bool {
        self.last_received.map_or(opened.elapsed() > timeout, |t| t.elapsed() > timeout)
    }
}

#[cfg(test)]
mod tests {
    use super::Address;

    #[test]
    fn addresses_parse_and_bad_ones_say_what_to_write() {
        assert_eq!("mock".parse(), Ok(Address::Mock));
        assert_eq!("udp://127.0.0.1:9000".parse(), Ok(Address::Udp("127.0.0.1:9000".into())));
        assert_eq!(
            "serial:/dev/ttyUSB0@921600".parse(),
            Ok(Address::Serial { path: "/dev/ttyUSB0".into(), baud: 921_600 })
        );
        assert!("udp://host".parse::<Address>().unwrap_err().contains("udp://HOST:PORT"));
        assert!("serial:/dev/ttyUSB0".parse::<Address>().unwrap_err().contains("serial:PATH@BAUD"));
        assert!("serial:/dev/x@fast".parse::<Address>().unwrap_err().contains("not a whole number"));
        assert!("tcp://x:1".parse::<Address>().unwrap_err().contains("unknown link"));
    }
}
