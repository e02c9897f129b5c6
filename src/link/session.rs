//! Sessions (docs/protocol.md, "Sessions"): which signed frames each end
//! takes. The console asks with a hello carrying a fresh nonce; the pack
//! answers with a welcome naming a new random session and echoing the nonce.
//! From then on every frame carries the session, and each end takes a frame
//! only if its sequence is newer than the newest it has taken in that session.
//! A frame captured in one session means nothing in the next, and within a
//! session a replayed or reordered frame is stale.
//!
//! Pure logic, with time passed in, so that both ends are testable alone.

use super::protocol::{Frame, FrameError, Message, SEQUENCE_MAX};
use super::stats::LinkStats;
use std::collections::VecDeque;
use std::net::SocketAddr;

/// A welcome may answer any of this many latest hellos: 400 ms of round trip
/// at one hello every 50 ms.
pub const HELLOS_REMEMBERED: usize = 8;

/// Where a frame came from: a UDP address, or `None` on a serial line or an
/// in-process channel (a wire with one peer).
pub type Peer = Option<SocketAddr>;

/// A random non-zero 64-bit number from the system (sessions, nonces).
pub fn random_nonzero() -> u64 {
    loop {
        // Without system randomness no session can be fresh; the time's
        // nanoseconds are the fallback of last resort, never zero.
        let n = getrandom::u64().unwrap_or_else(|_| {
            std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(1, |d| d.as_nanos() as u64)
        });
        if n != 0 {
            return n;
        }
    }
}

/// Count a taken frame, and any gap before it as frames lost.
fn count_taken(stats: &mut LinkStats, sequence: u64, newest: u64) {
    stats.received += 1;
    if newest != 0 {
        stats.count_gap(sequence, newest);
    }
}

/// The pack's side: at most one session, bound to one console's address,
/// and the sessions it has offered in welcomes but not yet seen used.
#[derive(Debug, Clone, Default)]
pub struct PackSession {
    current: Option<Conversation>,
    /// The pack's own sequence in the present session.
    sent: u64,
    /// Welcomed, not yet proven: one per address, the newest `OFFERS`.
    offers: Vec<Offer>,
}

/// Sessions offered at once, one per address: a flood of replayed hellos
/// from many addresses can push out an offer, never the present session.
pub const OFFERS: usize = 8;

#[derive(Debug, Clone, Copy)]
struct Conversation {
    id: u64,
    peer: Peer,
    /// The newest sequence taken from the console (0: none yet).
    newest: u64,
    /// When a frame was last taken in it, s.
    heard: f64,
}

/// A session named in a welcome. It becomes the present session only when a
/// signed frame of it comes from the same address: proof that the sender
/// holds the key and saw the welcome, which a replayed hello is not.
#[derive(Debug, Clone, Copy)]
struct Offer {
    id: u64,
    peer: Peer,
    /// The pack's sequence in it (its welcomes).
    sent: u64,
}

/// What the pack does with a frame it took.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Admitted {
    /// A frame of the present session: act on it.
    Take(Frame),
    /// The first frame of a session the pack offered: from now on the present
    /// session (nothing of the last one is "applied" in it). Act on it too.
    Opened(Frame),
    /// A hello: answer with a welcome echoing `nonce`, in `session`, as the
    /// pack's frame `sequence` of it.
    Hello { nonce: u64, session: u64, sequence: u64 },
}

/// How the pack's state bears on a new session.
#[derive(Debug, Clone, Copy)]
pub struct PackView {
    pub armed: bool,
    /// A session silent for longer than this, s, gives way to another
    /// console's (the pack's watchdog timeout).
    pub quiet_after: f64,
    /// No key: frames from beyond this machine are refused.
    pub unauthenticated: bool,
}

impl PackSession {
    /// Check a verified frame from `from` at `now` (s), in the document's order:
    /// direction, authentication, hello rules, session, address, sequence.
    pub fn admit(
        &mut self,
        frame: Frame,
        from: Peer,
        now: f64,
        view: PackView,
        stats: &mut LinkStats,
    ) -> Result<Admitted, FrameError> {
        if !frame.message.from_console() {
            return Err(FrameError::WrongDirection);
        }
        if view.unauthenticated && from.is_some_and(|a| !a.ip().to_canonical().is_loopback()) {
            return Err(FrameError::Unauthenticated);
        }
        if let Message::Hello { nonce } = frame.message {
            if frame.session != 0 {
                return Err(FrameError::OtherSession);
            }
            // Another console's session in use, or an armed pack: no offer
            // (one could not be opened anyway, and a replayed hello gets nothing).
            if view.armed || self.live_elsewhere(from, now, view) {
                return Err(FrameError::HelloRefused);
            }
            stats.received += 1;
            // Hellos from one address share its offer (on a slow link later
            // hellos cross the first welcome; each must name the same session).
            let offer = match self.offers.iter_mut().find(|o| o.peer == from) {
                Some(offer) => offer,
                None => {
                    if self.offers.len() == OFFERS {
                        self.offers.remove(0);
                    }
                    self.offers.push(Offer { id: random_nonzero(), peer: from, sent: 0 });
                    let last = self.offers.len() - 1;
                    &mut self.offers[last]
                }
            };
            offer.sent = (offer.sent + 1).min(SEQUENCE_MAX);
            return Ok(Admitted::Hello { nonce, session: offer.id, sequence: offer.sent });
        }
        if let Some(c) = self.current.as_mut().filter(|c| c.id == frame.session) {
            if c.peer != from {
                return Err(FrameError::OtherAddress);
            }
            if frame.sequence <= c.newest {
                return Err(FrameError::Stale);
            }
            count_taken(stats, frame.sequence, c.newest);
            c.newest = frame.sequence;
            c.heard = now;
            return Ok(Admitted::Take(frame));
        }
        let Some(at) = self.offers.iter().position(|o| o.id == frame.session) else {
            return Err(FrameError::OtherSession);
        };
        let offer = self.offers[at];
        if offer.peer != from {
            return Err(FrameError::OtherAddress);
        }
        // Nothing is taken yet, the greatest sequence is 0: sequence 0 is stale.
        if frame.sequence == 0 {
            return Err(FrameError::Stale);
        }
        // A new session may not take over an armed pack, nor a session another
        // console is still using.
        if view.armed || self.live_elsewhere(from, now, view) {
            return Err(FrameError::HelloRefused);
        }
        self.offers.clear();
        self.current = Some(Conversation { id: offer.id, peer: from, newest: frame.sequence, heard: now });
        self.sent = offer.sent;
        stats.sessions += 1;
        count_taken(stats, frame.sequence, 0);
        Ok(Admitted::Opened(frame))
    }

    /// Whether the present session is another address's, heard within the
    /// watchdog time.
    fn live_elsewhere(&self, from: Peer, now: f64, view: PackView) -> bool {
        self.current.is_some_and(|c| c.peer != from && now - c.heard <= view.quiet_after)
    }

    /// A frame of the pack's to send in the present session (before any, in
    /// session 0).
    pub fn frame(&mut self, message: Message) -> Frame {
        self.sent = (self.sent + 1).min(SEQUENCE_MAX);
        Frame { session: self.current.map_or(0, |c| c.id), sequence: self.sent, message }
    }

    /// Where the pack's frames go: the present session's console, once a
    /// session has been opened.
    pub fn peer(&self) -> Option<Peer> {
        self.current.map(|c| c.peer)
    }

    pub fn id(&self) -> Option<u64> {
        self.current.map(|c| c.id)
    }
}

/// The console's side: the session the pack named, the newest frame taken in
/// it, and the hello that asks for the next one.
#[derive(Debug, Clone, Default)]
pub struct ConsoleSession {
    current: Option<u64>,
    /// The console's own sequence in the present session.
    sent: u64,
    /// The newest sequence taken from the pack.
    newest: u64,
    /// The nonces of the latest hellos, newest last: a welcome must echo one.
    nonces: VecDeque<u64>,
    /// The pack's limits digest, from its welcome.
    pub limits: Option<[u8; 8]>,
}

impl ConsoleSession {
    /// A hello with a fresh nonce; a welcome to any earlier hello is stale from now on.
    pub fn hello(&mut self) -> Frame {
        let nonce = random_nonzero();
        if self.nonces.len() == HELLOS_REMEMBERED {
            self.nonces.pop_front();
        }
        self.nonces.push_back(nonce);
        Frame { session: 0, sequence: 0, message: Message::Hello { nonce } }
    }

    /// The message as a frame of the present session; `None` before the first welcome.
    pub fn frame(&mut self, message: Message) -> Option<Frame> {
        let session = self.current?;
        self.sent = (self.sent + 1).min(SEQUENCE_MAX);
        Some(Frame { session, sequence: self.sent, message })
    }

    pub fn id(&self) -> Option<u64> {
        self.current
    }

    /// Check a verified frame from the pack: a welcome to the latest hello
    /// starts its session; any other frame must be of the session and newer.
    pub fn admit(&mut self, frame: Frame, stats: &mut LinkStats) -> Result<Frame, FrameError> {
        if frame.message.from_console() {
            return Err(FrameError::WrongDirection);
        }
        if let Message::Welcome { nonce, limits } = frame.message
            && self.current != Some(frame.session)
        {
            if !self.nonces.contains(&nonce) || frame.session == 0 {
                return Err(FrameError::Stale);
            }
            self.nonces.clear();
            self.current = Some(frame.session);
            self.sent = 0;
            self.newest = frame.sequence;
            self.limits = Some(limits);
            stats.received += 1;
            stats.sessions += 1;
            return Ok(frame);
        }
        if self.current != Some(frame.session) {
            return Err(FrameError::OtherSession);
        }
        if frame.sequence <= self.newest {
            return Err(FrameError::Stale);
        }
        count_taken(stats, frame.sequence, self.newest);
        self.newest = frame.sequence;
        Ok(frame)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn view(armed: bool) -> PackView {
        PackView { armed, quiet_after: 0.1, unauthenticated: false }
    }

    fn address(port: u16) -> Peer {
        Some(SocketAddr::from(([127, 0, 0, 1], port)))
    }

    /// The welcome a pack sends for an admitted hello.
    fn welcome(admitted: Result<Admitted, FrameError>) -> Frame {
        let Ok(Admitted::Hello { nonce, session, sequence }) = admitted else { panic!("hello refused: {admitted:?}") };
        Frame { session, sequence, message: Message::Welcome { nonce, limits: [0; 8] } }
    }

    /// A console and a pack through a session's handshake and its first frame.
    fn handshake(console: &mut ConsoleSession, pack: &mut PackSession, from: Peer, now: f64) {
        let mut stats = LinkStats::default();
        let hello = console.hello();
        assert!(console.admit(welcome(pack.admit(hello, from, now, view(false), &mut stats)), &mut stats).is_ok());
        let first = console.frame(Message::Heartbeat { time_us: 0 }).expect("in session");
        assert!(matches!(pack.admit(first, from, now, view(false), &mut stats), Ok(Admitted::Opened(_))));
    }

    #[test]
    fn replays_and_old_sessions_are_refused_and_counted() {
        let (mut console, mut pack, mut stats) =
            (ConsoleSession::default(), PackSession::default(), LinkStats::default());
        assert!(console.frame(Message::Heartbeat { time_us: 0 }).is_none(), "nothing but a hello before a session");
        handshake(&mut console, &mut pack, address(1), 0.0);
        let first = console.frame(Message::Heartbeat { time_us: 1 }).expect("in session");
        assert_eq!(first.sequence, 2, "the handshake's heartbeat was the first");
        let second = console.frame(Message::Heartbeat { time_us: 2 }).expect("in session");
        assert!(pack.admit(second.clone(), address(1), 0.001, view(false), &mut stats).is_ok());
        // Reordered, then replayed.
        assert_eq!(pack.admit(first, address(1), 0.002, view(false), &mut stats), Err(FrameError::Stale));
        assert_eq!(pack.admit(second.clone(), address(1), 0.002, view(false), &mut stats), Err(FrameError::Stale));
        // The same fresh frame from another address is not the console's.
        let third = console.frame(Message::Heartbeat { time_us: 3 }).expect("in session");
        assert_eq!(
            pack.admit(third.clone(), address(2), 0.003, view(false), &mut stats),
            Err(FrameError::OtherAddress)
        );
        assert!(pack.admit(third, address(1), 0.003, view(false), &mut stats).is_ok());
        // A new session (after quiet): the old one's frames mean nothing.
        handshake(&mut console, &mut pack, address(1), 1.0);
        assert_eq!(pack.admit(second, address(1), 1.001, view(false), &mut stats), Err(FrameError::OtherSession));
    }

    #[test]
    fn a_replayed_hello_is_welcomed_but_takes_nothing() {
        let (mut console, mut pack, mut stats) =
            (ConsoleSession::default(), PackSession::default(), LinkStats::default());
        let captured = console.hello();
        handshake(&mut console, &mut pack, address(1), 0.0);
        let live = pack.id();
        // Replayed from elsewhere while the console is live: refused.
        assert_eq!(
            pack.admit(captured.clone(), address(2), 0.05, view(false), &mut stats),
            Err(FrameError::HelloRefused)
        );
        // The console quiet for longer than the watchdog: a welcome goes back
        // to the replayer, and the present session is untouched.
        let _ = welcome(pack.admit(captured.clone(), address(2), 0.5, view(false), &mut stats));
        assert_eq!((pack.id(), pack.peer()), (live, Some(address(1))));
        // Armed: refused outright.
        assert_eq!(pack.admit(captured, address(2), 0.6, view(true), &mut stats), Err(FrameError::HelloRefused));
        // The console's own session goes on.
        let next = console.frame(Message::Heartbeat { time_us: 1 }).expect("in session");
        assert!(matches!(pack.admit(next, address(1), 0.7, view(false), &mut stats), Ok(Admitted::Take(_))));
    }

    #[test]
    fn a_second_console_opens_a_session_only_when_the_first_is_quiet_and_the_pack_not_armed() {
        let (mut console, mut pack, mut stats) =
            (ConsoleSession::default(), PackSession::default(), LinkStats::default());
        handshake(&mut console, &mut pack, address(1), 0.0);
        let mut other = ConsoleSession::default();
        // The first console was heard within the watchdog time: no offer.
        assert_eq!(pack.admit(other.hello(), address(2), 0.01, view(false), &mut stats), Err(FrameError::HelloRefused));
        let hello = other.hello();
        assert!(other.admit(welcome(pack.admit(hello, address(2), 0.2, view(false), &mut stats)), &mut stats).is_ok());
        let first = other.frame(Message::Heartbeat { time_us: 0 }).expect("in session");
        // The first console spoke again meanwhile, or the pack is armed: not opened.
        let again = console.frame(Message::Heartbeat { time_us: 0 }).expect("in session");
        assert!(pack.admit(again, address(1), 0.25, view(false), &mut stats).is_ok());
        assert_eq!(pack.admit(first.clone(), address(2), 0.3, view(false), &mut stats), Err(FrameError::HelloRefused));
        assert_eq!(pack.admit(first.clone(), address(2), 0.5, view(true), &mut stats), Err(FrameError::HelloRefused));
        // Quiet for longer than the watchdog, and not armed: opened.
        assert!(matches!(pack.admit(first, address(2), 0.5, view(false), &mut stats), Ok(Admitted::Opened(_))));
        assert_eq!(pack.peer(), Some(address(2)));
    }

    #[test]
    fn a_welcome_must_answer_one_of_the_latest_hellos() {
        let (mut console, mut pack, mut stats) =
            (ConsoleSession::default(), PackSession::default(), LinkStats::default());
        let old = console.hello();
        let reply = welcome(pack.admit(old, address(1), 0.0, view(false), &mut stats));
        for _ in 0..HELLOS_REMEMBERED {
            let _newer = console.hello();
        }
        assert_eq!(console.admit(reply, &mut stats), Err(FrameError::Stale), "a welcome to a forgotten hello");
        assert_eq!(console.id(), None);
    }

    #[test]
    fn hellos_crossing_their_welcomes_on_a_slow_link_keep_one_session() {
        // A round trip longer than the hello period: the second hello reaches
        // the pack before the first welcome reaches the console.
        let (mut console, mut pack, mut stats) =
            (ConsoleSession::default(), PackSession::default(), LinkStats::default());
        let (first, second) = (console.hello(), console.hello());
        let welcomes: Vec<Frame> = [first, second]
            .into_iter()
            .map(|h| welcome(pack.admit(h, address(1), 0.06, view(false), &mut stats)))
            .collect();
        assert_eq!(welcomes[0].session, welcomes[1].session, "one session for both hellos");
        assert!(console.admit(welcomes[0].clone(), &mut stats).is_ok());
        assert!(console.admit(welcomes[1].clone(), &mut stats).is_ok(), "the second welcome is a frame of the session");
        let heartbeat = console.frame(Message::Heartbeat { time_us: 0 }).expect("in session");
        assert!(matches!(pack.admit(heartbeat, address(1), 0.2, view(false), &mut stats), Ok(Admitted::Opened(_))));
        // The pack's own sequence goes on from its welcomes.
        assert_eq!(pack.frame(Message::Heartbeat { time_us: 0 }).sequence, 3);
    }

    #[test]
    fn unauthenticated_frames_only_from_this_machine() {
        let (mut console, mut pack, mut stats) =
            (ConsoleSession::default(), PackSession::default(), LinkStats::default());
        let keyless = PackView { unauthenticated: true, ..view(false) };
        let remote = Some(SocketAddr::from(([192, 168, 1, 20], 9000)));
        assert_eq!(pack.admit(console.hello(), remote, 0.0, keyless, &mut stats), Err(FrameError::Unauthenticated));
        assert!(pack.admit(console.hello(), address(1), 0.0, keyless, &mut stats).is_ok());
        assert!(pack.admit(console.hello(), None, 1.0, keyless, &mut stats).is_ok(), "serial is allowed");
        // 127.0.0.1 as a dual-stack socket reports it is this machine too.
        let mapped = Some(SocketAddr::from((std::net::Ipv4Addr::LOCALHOST.to_ipv6_mapped(), 9000)));
        assert!(pack.admit(console.hello(), mapped, 2.0, keyless, &mut stats).is_ok());
    }
}
