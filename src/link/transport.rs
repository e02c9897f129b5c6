//! The console's end of a link: one `Link` over UDP, a serial line or an
//! in-process channel to the mock pack. Sends frames with the console's sequence
//! numbers; receives only valid, newer frames, counting everything it refuses.
//! Nothing here prints: the console owns the terminal.

use super::framing::{SerialDecoder, encode_serial};
use super::protocol::{Frame, MAX_FRAME, Message, decode, encode};
use super::sequence::SequenceFilter;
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
        ready: VecDeque<Result<Frame, super::protocol::FrameError>>,
    },
    Channel(Channel),
}

/// The console's end of the link.
#[derive(Debug)]
pub struct Link {
    wire: Wire,
    sequence: u32,
    from_pack: SequenceFilter,
    pub stats: LinkStats,
    last_received: Option<Instant>,
    buffer: Vec<u8>,
    /// Send times of the latest setpoints, by sequence, for the round trip.
    sent_times: Vec<(u32, Instant)>,
    /// The setpoint the pack last reported applied.
    last_applied: u32,
    /// No frame taken for longer than this, and the next valid frame is taken
    /// whatever its sequence (docs/protocol.md, "Sequence numbers").
    resync_after: Duration,
}

/// Setpoints remembered for the round-trip time: a second's worth at 1 kHz.
const SENT_TIMES: usize = 1024;
/// The resync gap unless set: the console's default link timeout (`--timeout-ms`).
pub const RESYNC_AFTER: Duration = Duration::from_millis(250);

impl Link {
    fn new(wire: Wire) -> Self {
        Link {
            wire,
            sequence: 0,
            from_pack: SequenceFilter::default(),
            stats: LinkStats::default(),
            last_received: None,
            buffer: Vec::with_capacity(2 * MAX_FRAME),
            sent_times: vec![(0, Instant::now()); SENT_TIMES],
            last_applied: 0,
            resync_after: RESYNC_AFTER,
        }
    }

    /// After a silence longer than `gap` the pack may have restarted (its
    /// sequence from 1 again): the next valid frame is taken as is. The console
    /// sets this to its link-loss timeout.
    pub fn set_resync_after(&mut self, gap: Duration) {
        self.resync_after = gap;
    }

    /// Open a UDP or serial link (`Address::Mock` needs a pack: see `Link::channel`).
    pub async fn open(address: &Address) -> Result<Link, LinkError> {
        let fail = |reason: String| LinkError::Open { address: address.to_string(), reason };
        match address {
            Address::Udp(host) => {
                let socket = UdpSocket::bind("0.0.0.0:0").await.map_err(|e| fail(e.to_string()))?;
                socket.connect(host).await.map_err(|e| fail(e.to_string()))?;
                Ok(Link::new(Wire::Udp(socket)))
            }
            Address::Serial { path, baud } => {
                let stream = tokio_serial::new(path, *baud).open_native_async().map_err(|e| fail(e.to_string()))?;
                Ok(Link::serial(stream))
            }
            Address::Mock => Err(fail("the mock pack is in-process; start it with mock::spawn".into())),
        }
    }

    /// `open`, but a UDP link is read only by `try_frame` (or by polling, once a
    /// millisecond, in `next_frame`).
    pub async fn open_polled(address: &Address) -> Result<Link, LinkError> {
        let Address::Udp(host) = address else { return Link::open(address).await };
        let fail = |reason: String| LinkError::Open { address: address.to_string(), reason };
        let socket = std::net::UdpSocket::bind("0.0.0.0:0").map_err(|e| fail(e.to_string()))?;
        let peer = tokio::net::lookup_host(host.as_str())
            .await
            .map_err(|e| fail(e.to_string()))?
            .next()
            .ok_or_else(|| fail("the host has no address".into()))?;
        socket.connect(peer).map_err(|e| fail(e.to_string()))?;
        socket.set_nonblocking(true).map_err(|e| fail(e.to_string()))?;
        Ok(Link::new(Wire::PolledUdp(socket)))
    }

    pub fn udp(socket: UdpSocket) -> Link {
        Link::new(Wire::Udp(socket))
    }

    pub fn serial(stream: SerialStream) -> Link {
        Link::new(Wire::Serial { stream, decoder: SerialDecoder::new(), ready: VecDeque::new() })
    }

    pub fn channel(channel: Channel) -> Link {
        Link::new(Wire::Channel(channel))
    }

    /// Send one message with the next sequence number; returns that number.
    pub async fn send(&mut self, message: Message) -> Result<u32, LinkError> {
        self.sequence = self.sequence.wrapping_add(1);
        let frame = Frame { sequence: self.sequence, message };
        self.buffer.clear();
        match &mut self.wire {
            Wire::Udp(socket) => {
                encode(&frame, &mut self.buffer);
                socket.send(&self.buffer).await?;
            }
            Wire::PolledUdp(socket) => {
                encode(&frame, &mut self.buffer);
                socket.send(&self.buffer)?;
            }
            Wire::Serial { stream, .. } => {
                encode_serial(&frame, &mut self.buffer);
                stream.write_all(&self.buffer).await?;
            }
            Wire::Channel(c) => {
                encode(&frame, &mut self.buffer);
                c.tx.send(self.buffer.clone()).map_err(|_| LinkError::Closed)?;
            }
        }
        self.stats.sent += 1;
        if matches!(frame.message, Message::Setpoint(_)) {
            let slot = self.sequence as usize % SENT_TIMES;
            self.sent_times[slot] = (self.sequence, Instant::now());
        }
        Ok(self.sequence)
    }

    /// When setpoint `seq` was sent, if it is recent enough to be remembered.
    fn sent_at(&self, seq: u32) -> Option<Instant> {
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
                        Ok(n) => decode(&datagram[..n]),
                        Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => return None,
                        Err(e) => return Some(Err(e.into())),
                    }
                }
                Wire::Udp(socket) => {
                    let mut datagram = [0u8; 2048];
                    match socket.try_recv(&mut datagram) {
                        Ok(n) => decode(&datagram[..n]),
                        Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => return None,
                        Err(e) => return Some(Err(e.into())),
                    }
                }
                Wire::Channel(c) => match c.rx.try_recv() {
                    Ok(bytes) => decode(&bytes),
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

    /// A decoded frame, if it is valid, newer and the pack's: counted either way.
    fn take(&mut self, decoded: Result<Frame, super::protocol::FrameError>) -> Option<Frame> {
        match decoded {
            Err(error) => self.stats.count_error(error),
            // The console's own kinds of message are not for it: dropped before
            // they can move the sequence on.
            Ok(Frame {
                message: Message::Setpoint(_) | Message::Command { .. } | Message::Heartbeat { .. }, ..
            }) => self.stats.count_error(super::protocol::FrameError::UnknownType),
            Ok(frame) => {
                let now = Instant::now();
                self.resync_if_silent(frame.sequence, now);
                if !self.from_pack.take(frame.sequence, &mut self.stats) {
                    return None;
                }
                self.last_received = Some(now);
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
                return Some(frame);
            }
        }
        None
    }

    /// A frame that the filter would refuse after a silence longer than the
    /// resync gap comes from a restarted pack: restart the filter from it. A
    /// newer one is taken as usual, so that a plain outage still counts its loss.
    fn resync_if_silent(&mut self, sequence: u32, now: Instant) {
        let silent = self.last_received.is_some_and(|t| now.duration_since(t) > self.resync_after);
        let refused = self.from_pack.last().is_some_and(|last| !super::sequence::newer(sequence, last));
        if silent && refused {
            self.from_pack.reset();
            self.stats.resyncs += 1;
        }
    }

    async fn next_decoded(&mut self) -> Result<Result<Frame, super::protocol::FrameError>, LinkError> {
        match &mut self.wire {
            Wire::Udp(socket) => {
                let mut datagram = [0u8; 2048];
                let n = socket.recv(&mut datagram).await?;
                Ok(decode(&datagram[..n]))
            }
            Wire::PolledUdp(socket) => loop {
                let mut datagram = [0u8; 2048];
                match socket.recv(&mut datagram) {
                    Ok(n) => return Ok(decode(&datagram[..n])),
                    Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {
                        tokio::time::sleep(Duration::from_millis(1)).await;
                    }
                    Err(e) => return Err(e.into()),
                }
            },
            Wire::Channel(c) => {
                let bytes = c.rx.recv().await.ok_or(LinkError::Closed)?;
                Ok(decode(&bytes))
            }
            Wire::Serial { stream, decoder, ready } => loop {
                if let Some(f) = ready.pop_front() {
                    return Ok(f);
                }
                let mut chunk = [0u8; 1024];
                let n = stream.read(&mut chunk).await?;
                if n == 0 {
                    return Err(LinkError::Closed);
                }
                decoder.push(&chunk[..n], |f| ready.push_back(f));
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

    /// Forget the pack's sequence (it restarted, or the link came back).
    pub fn reset_sequence(&mut self) {
        self.from_pack.reset();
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
