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

/// The pack's side: at most one session, bound to the address its hello came from.
#[derive(Debug, Clone, Default)]
pub struct PackSession {
    current: Option<Conversation>,
    /// The pack's own sequence in the present session.
    sent: u64,
}

#[derive(Debug, Clone, Copy)]
struct Conversation {
    id: u64,
    peer: Peer,
    /// The newest sequence taken from the console (0: none yet).
    newest: u64,
    /// When a frame was last taken in it, s.
    heard: f64,
    /// Nothing but hellos taken yet: the console may not have had the welcome.
    pending: bool,
}

/// What the pack does with a frame it took.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Admitted {
    /// A frame of the session: act on it.
    Take(Frame),
    /// A hello started a new session: answer with a welcome echoing `nonce`.
    Hello { nonce: u64 },
}

/// How the pack's state bears on a hello.
#[derive(Debug, Clone, Copy)]
pub struct PackView {
    pub armed: bool,
    /// A session silent for longer than this, s, gives way to another console's
    /// hello (the pack's watchdog timeout).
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
        if view.unauthenticated && from.is_some_and(|a| !a.ip().is_loopback()) {
            return Err(FrameError::Unauthenticated);
        }
        if let Message::Hello { nonce } = frame.message {
            if frame.session != 0 {
                return Err(FrameError::OtherSession);
            }
            let live_elsewhere = self.current.is_some_and(|c| c.peer != from && now - c.heard <= view.quiet_after);
            if view.armed || live_elsewhere {
                return Err(FrameError::HelloRefused);
            }
            if let Some(c) = self.current.as_mut().filter(|c| c.pending && c.peer == from) {
                // Hellos that crossed their welcomes on a slow link: the same
                // session again, or each would start a new one and none would hold.
                c.heard = now;
                stats.received += 1;
                return Ok(Admitted::Hello { nonce });
            }
            self.current =
                Some(Conversation { id: random_nonzero(), peer: from, newest: 0, heard: now, pending: true });
            self.sent = 0;
            stats.received += 1;
            stats.sessions += 1;
            return Ok(Admitted::Hello { nonce });
        }
        let Some(c) = self.current.as_mut().filter(|c| c.id == frame.session) else {
            return Err(FrameError::OtherSession);
        };
        if c.peer != from {
            return Err(FrameError::OtherAddress);
        }
        if frame.sequence <= c.newest {
            return Err(FrameError::Stale);
        }
        count_taken(stats, frame.sequence, c.newest);
        c.newest = frame.sequence;
        c.heard = now;
        c.pending = false;
        Ok(Admitted::Take(frame))
    }

    /// A frame of the pack's to send in the present session (after a welcome;
    /// before any session, in session 0).
    pub fn frame(&mut self, message: Message) -> Frame {
        self.sent = (self.sent + 1).min(SEQUENCE_MAX);
        Frame { session: self.current.map_or(0, |c| c.id), sequence: self.sent, message }
    }

    /// Where the pack's frames go: the session's console, once there is one.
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

    /// A console and a pack through a session's handshake.
    fn handshake(console: &mut ConsoleSession, pack: &mut PackSession, from: Peer, now: f64) {
        let mut stats = LinkStats::default();
        let hello = console.hello();
        let Ok(Admitted::Hello { nonce }) = pack.admit(hello, from, now, view(false), &mut stats) else {
            panic!("hello refused")
        };
        let welcome = pack.frame(Message::Welcome { nonce, limits: [0; 8] });
        assert!(console.admit(welcome, &mut stats).is_ok());
    }

    #[test]
    fn replays_and_old_sessions_are_refused_and_counted() {
        let (mut console, mut pack, mut stats) =
            (ConsoleSession::default(), PackSession::default(), LinkStats::default());
        assert!(console.frame(Message::Heartbeat { time_us: 0 }).is_none(), "nothing but a hello before a session");
        handshake(&mut console, &mut pack, address(1), 0.0);
        let first = console.frame(Message::Heartbeat { time_us: 1 }).expect("in session");
        assert_eq!(first.sequence, 1);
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
    fn a_hello_cannot_take_a_live_or_armed_session() {
        let (mut console, mut pack, mut stats) =
            (ConsoleSession::default(), PackSession::default(), LinkStats::default());
        handshake(&mut console, &mut pack, address(1), 0.0);
        let mut intruder = ConsoleSession::default();
        // Another address while the console was heard within the watchdog: refused.
        assert_eq!(
            pack.admit(intruder.hello(), address(2), 0.05, view(false), &mut stats),
            Err(FrameError::HelloRefused)
        );
        // Armed: refused from anyone, the console's own address included.
        assert_eq!(
            pack.admit(console.hello(), address(1), 0.05, view(true), &mut stats),
            Err(FrameError::HelloRefused)
        );
        // Quiet for longer than the watchdog and not armed: another console may start.
        assert!(matches!(
            pack.admit(intruder.hello(), address(2), 0.2, view(false), &mut stats),
            Ok(Admitted::Hello { .. })
        ));
        assert_eq!(pack.peer(), Some(address(2)));
    }

    #[test]
    fn a_welcome_must_answer_one_of_the_latest_hellos() {
        let (mut console, mut pack, mut stats) =
            (ConsoleSession::default(), PackSession::default(), LinkStats::default());
        let old = console.hello();
        let Ok(Admitted::Hello { nonce }) = pack.admit(old, address(1), 0.0, view(false), &mut stats) else {
            panic!("hello refused")
        };
        let welcome = pack.frame(Message::Welcome { nonce, limits: [0; 8] });
        for _ in 0..HELLOS_REMEMBERED {
            let _newer = console.hello();
        }
        assert_eq!(console.admit(welcome, &mut stats), Err(FrameError::Stale), "a welcome to a forgotten hello");
        assert_eq!(console.id(), None);
    }

    #[test]
    fn hellos_crossing_their_welcomes_on_a_slow_link_keep_one_session() {
        // A round trip longer than the hello period: the second hello reaches
        // the pack before the first welcome reaches the console.
        let (mut console, mut pack, mut stats) =
            (ConsoleSession::default(), PackSession::default(), LinkStats::default());
        let (first, second) = (console.hello(), console.hello());
        let mut welcomes = Vec::new();
        for hello in [first, second] {
            let Ok(Admitted::Hello { nonce }) = pack.admit(hello, address(1), 0.06, view(false), &mut stats) else {
                panic!("hello refused")
            };
            welcomes.push(pack.frame(Message::Welcome { nonce, limits: [0; 8] }));
        }
        assert_eq!(welcomes[0].session, welcomes[1].session, "one session for both hellos");
        assert!(console.admit(welcomes[0].clone(), &mut stats).is_ok());
        assert!(console.admit(welcomes[1].clone(), &mut stats).is_ok(), "the second welcome is a frame of the session");
        let heartbeat = console.frame(Message::Heartbeat { time_us: 0 }).expect("in session");
        assert!(matches!(pack.admit(heartbeat, address(1), 0.2, view(false), &mut stats), Ok(Admitted::Take(_))));
        // Once the console has spoken in it, a hello starts a new session.
        let Ok(Admitted::Hello { nonce }) = pack.admit(console.hello(), address(1), 0.3, view(false), &mut stats)
        else {
            panic!("hello refused")
        };
        assert_ne!(pack.frame(Message::Welcome { nonce, limits: [0; 8] }).session, welcomes[0].session);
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
    }
}
