//! The link's defences (protocol version 2): what a peer can make the pack do
//! with frames it forged, altered, captured and replayed, reordered, or sent
//! in version 1 or without the key. Nothing, each time, in three senses: the
//! pack did not move (its motors and its state are those of a twin that was
//! never attacked), its replies still go to the legitimate console (which
//! keeps taking its telemetry), and the refusal is counted under its own name.
//!
//! Against `Pack` directly where simulated time will do; against the mock pack
//! on UDP loopback where addresses and real time matter; against the
//! `tendon mock` process where the binary itself is the subject.

#[path = "common/version1.rs"]
mod version1;

use proptest::prelude::*;
use std::collections::BTreeMap;
use std::io::BufRead;
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use tendon::link::auth::{Key, Signer, TAG};
use tendon::link::protocol::{
    CRC, Command, Frame, FrameError, MOTION_ENABLED, MOTORS, Message, MotorReport, MotorState, PackState, Reply,
    SEQUENCE_MAX, Setpoint, Telemetry, decode, encode,
};
use tendon::link::session::{Admitted, ConsoleSession, PackSession, PackView, Peer};
use tendon::link::stats::LinkStats;
use tendon::link::transport::Link;
use tendon::pack::serve::{Impairments, PackWire, spawn};
use tendon::pack::{Pack, PackConfig};
use tendon::profile::Profile;
use tokio::net::UdpSocket;
use version1::version_1;

/// The tests on real sockets and real time, one at a time (the machine is shared).
static SERIAL: tokio::sync::Mutex<()> = tokio::sync::Mutex::const_new(());

const CONSOLE: SocketAddr = SocketAddr::new(std::net::IpAddr::V4(std::net::Ipv4Addr::LOCALHOST), 40_001);
const OBSERVER: SocketAddr = SocketAddr::new(std::net::IpAddr::V4(std::net::Ipv4Addr::LOCALHOST), 40_002);
const INTRUDER: SocketAddr = SocketAddr::new(std::net::IpAddr::V4(std::net::Ipv4Addr::LOCALHOST), 40_003);
/// Beyond this machine.
const REMOTE: SocketAddr = SocketAddr::new(std::net::IpAddr::V4(std::net::Ipv4Addr::new(192, 168, 1, 77)), 9000);

fn config() -> PackConfig {
    PackConfig::from_profile(&Profile::builtin().expect("valid"))
}

fn key() -> Key {
    Key::random().expect("system randomness")
}

fn setpoint(positions: [i32; MOTORS]) -> Message {
    Message::Setpoint(Setpoint { time_us: 0, positions, spindle_rpm: 0, flags: MOTION_ENABLED })
}

/// Every cable motor 3000 counts (7 mm of cable) out: well inside travel, a move.
fn far() -> [i32; MOTORS] {
    let mut goal = [3000; MOTORS];
    goal[MOTORS - 1] = 0;
    goal
}

fn signed(frame: &Frame, signer: &Signer) -> Vec<u8> {
    let mut bytes = Vec::new();
    encode(frame, signer, &mut bytes);
    bytes
}

/// A console talking to a `Pack` without a wire but through the wire's bytes,
/// from one address, keeping every datagram it sent.
struct Console {
    session: ConsoleSession,
    signer: Signer,
    from: Peer,
    stats: LinkStats,
    sent: Vec<Vec<u8>>,
}

impl Console {
    fn new(key: &Key, from: SocketAddr) -> Console {
        Console {
            session: ConsoleSession::default(),
            signer: Signer::new(key),
            from: Some(from),
            stats: LinkStats::default(),
            sent: Vec::new(),
        }
    }

    fn keep(&mut self, frame: &Frame) -> Vec<u8> {
        let bytes = signed(frame, &self.signer);
        self.sent.push(bytes.clone());
        bytes
    }

    /// Its hello, and the pack's welcome taken.
    fn open(&mut self, pack: &mut Pack, now: f64) {
        let hello = self.session.hello();
        let bytes = self.keep(&hello);
        let welcome = pack.receive(&bytes, self.from, now).expect("a welcome");
        assert!(matches!(self.take(pack, welcome), Ok(Frame { message: Message::Welcome { .. }, .. })));
    }

    /// A frame of the pack's, as this console's link takes it off the wire.
    fn take(&mut self, pack: &Pack, frame: Frame) -> Result<Frame, FrameError> {
        let bytes = signed(&frame, pack.signer());
        decode(&bytes, &self.signer).and_then(|f| self.session.admit(f, &mut self.stats))
    }

    /// The message as the next datagram of the session.
    fn datagram(&mut self, message: Message) -> Vec<u8> {
        let frame = self.session.frame(message).expect("in a session");
        self.keep(&frame)
    }

    /// Send a command and take its acknowledgement.
    fn command(&mut self, pack: &mut Pack, command: Command, now: f64) -> Reply {
        let bytes = self.datagram(Message::command(command, 0));
        let ack = pack.receive(&bytes, self.from, now).expect("an acknowledgement");
        match self.take(pack, ack) {
            Ok(Frame { message: Message::Ack { reply, .. }, .. }) => reply,
            other => panic!("not an acknowledgement: {other:?}"),
        }
    }
}

/// A pack under attack beside its twin, which only the console reaches: both
/// take the same frames from the console, and step together.
struct Scene {
    pack: Pack,
    twin: Pack,
    console: Console,
    t: f64,
}

impl Scene {
    /// `pack`, armed by its console at `CONSOLE`, holding still for 100 ms.
    fn armed(mut pack: Pack, key: &Key) -> Scene {
        let mut console = Console::new(key, CONSOLE);
        console.open(&mut pack, 0.0);
        assert_eq!(console.command(&mut pack, Command::Enable, 0.0), Reply::Accepted);
        let twin = pack.clone();
        let mut scene = Scene { pack, twin, console, t: 0.0 };
        scene.run(0.1, |_| Vec::new());
        assert_eq!(scene.pack.state, PackState::Armed);
        scene
    }

    /// A frame from the console to both packs; neither answers.
    fn both(&mut self, bytes: &[u8]) {
        let from = self.console.from;
        assert!(self.pack.receive(bytes, from, self.t).is_none());
        assert!(self.twin.receive(bytes, from, self.t).is_none());
    }

    /// A frame to the attacked pack only, which gives nothing back.
    fn attack(&mut self, bytes: &[u8], from: SocketAddr) {
        let reply = self.pack.receive(bytes, Some(from), self.t);
        assert!(reply.is_none(), "the pack answered an attacker: {reply:?}");
    }

    fn step(&mut self) {
        self.t += 0.001;
        self.pack.step(self.t);
        self.twin.step(self.t);
    }

    /// `seconds` of the console's 1 kHz stream holding every motor at zero;
    /// each millisecond, after the console's setpoint, what `attacks` makes
    /// goes to the attacked pack only.
    fn run(&mut self, seconds: f64, mut attacks: impl FnMut(&mut Scene) -> Vec<(Vec<u8>, SocketAddr)>) {
        for _ in 0..(seconds * 1000.0).round() as usize {
            let hold = self.console.datagram(setpoint([0; MOTORS]));
            self.both(&hold);
            for (bytes, from) in attacks(self) {
                self.attack(&bytes, from);
            }
            self.step();
        }
    }

    /// What the attacked pack refused beyond its twin, by name; stale frames as "Stale".
    fn refused(&self) -> BTreeMap<String, u64> {
        let mut out = BTreeMap::new();
        for (name, n) in &self.pack.stats.errors {
            let extra = n - self.twin.stats.errors.get(name).copied().unwrap_or(0);
            if extra > 0 {
                out.insert(name.clone(), extra);
            }
        }
        if self.pack.stats.stale > self.twin.stats.stale {
            out.insert("Stale".into(), self.pack.stats.stale - self.twin.stats.stale);
        }
        out
    }

    /// The attack changed nothing: motors and state as the twin's, replies to
    /// the console, whose link takes the pack's telemetry, the same as the twin's.
    fn assert_unmoved(&mut self) {
        assert_eq!(self.pack.state, self.twin.state);
        for (i, (a, b)) in self.pack.bus.axes.iter().zip(&self.twin.bus.axes).enumerate() {
            assert_eq!(
                (a.position(), a.target, a.state, a.errors),
                (b.position(), b.target, b.state, b.errors),
                "motor {}",
                i + 1
            );
        }
        assert_eq!(self.pack.peer(), Some(self.console.from), "the pack's replies went elsewhere");
        let (ours, theirs) = (self.pack.telemetry(), self.twin.telemetry());
        let heard = self.console.take(&self.pack, ours).expect("the console takes the pack's telemetry");
        match (heard.message, theirs.message) {
            (Message::Telemetry(a), Message::Telemetry(b)) => {
                assert_eq!((a.state, a.last_setpoint, a.motors), (b.state, b.last_setpoint, b.motors));
                let beyond = u64::from(a.refused - b.refused);
                assert_eq!(beyond, self.refused().values().sum::<u64>(), "the telemetry counts the refusals");
            }
            other => panic!("not telemetry: {other:?}"),
        }
    }
}

fn counts(pairs: &[(&str, u64)]) -> BTreeMap<String, u64> {
    pairs.iter().map(|(k, v)| ((*k).to_string(), *v)).collect()
}

#[test]
fn forged_frames_signed_with_another_key_move_nothing() {
    refused_when_signed_with(&Signer::new(&Key::random().expect("randomness")));
}

#[test]
fn an_altered_frame_is_caught_by_the_signature_when_its_crc_is_made_good() {
    let key = key();
    let mut scene = Scene::armed(Pack::new(config()).with_key(&key), &key);
    // The console's next frame, a move, caught on its way and altered bit by bit.
    let moving = scene.console.datagram(setpoint(far()));
    let n = moving.len();
    let (body, crc_at) = (n - TAG - 4, n - TAG);
    let mut sent = 0;
    for i in 0..n {
        for bit in 0..8 {
            let mut altered = moving.clone();
            altered[i] ^= 1 << bit;
            if i < body {
                let crc = CRC.checksum(&altered[..body]);
                altered[body..crc_at].copy_from_slice(&crc.to_le_bytes());
            }
            scene.attack(&altered, CONSOLE);
            sent += 1;
        }
    }
    assert_eq!(sent, 8 * 128);
    // Magic, version and length are checked first, the CRC's own bytes by the
    // CRC; every other bit, of the header, the payload or the tag, by the signature.
    let signature = 8 * (body as u64 - 4) + 8 * TAG as u64;
    assert_eq!(
        scene.refused(),
        counts(&[("BadCrc", 32), ("BadLength", 16), ("BadMagic", 8), ("BadSignature", signature), ("BadVersion", 8)])
    );
    // None used up the frame's sequence: the frame itself is still taken.
    scene.both(&moving);
    assert_eq!(scene.pack.bus.axes[0].target, far()[0]);
    scene.step();
    scene.run(0.05, |_| Vec::new());
    scene.assert_unmoved();
}

#[test]
fn reordered_frames_are_stale_and_the_older_one_is_not_applied() {
    let key = key();
    let mut scene = Scene::armed(Pack::new(config()).with_key(&key), &key);
    for _ in 0..100 {
        // A move, then a hold; the hold arrives first.
        let early = scene.console.datagram(setpoint(far()));
        let late = scene.console.datagram(setpoint([0; MOTORS]));
        scene.both(&late);
        scene.attack(&early, CONSOLE);
        scene.step();
    }
    assert_eq!(scene.refused(), counts(&[("Stale", 100)]));
    scene.assert_unmoved();
    assert!(scene.pack.bus.axes.iter().all(|a| a.target == 0));
}

#[test]
fn the_consoles_own_frames_replayed_within_its_session_are_refused() {
    let key = key();
    let mut scene = Scene::armed(Pack::new(config()).with_key(&key), &key);
    // Everything it sent so far: its hello, the enable, 100 setpoints.
    let captured = scene.console.sent.clone();
    assert_eq!(captured.len(), 102);
    for from in [CONSOLE, INTRUDER] {
        let mut replay = captured.iter();
        scene.run(0.11, |_| replay.next().map(|b| vec![(b.clone(), from)]).unwrap_or_default());
    }
    // An armed pack takes no hello; the rest are old (from the console's
    // address, spoofed) or from another address.
    assert_eq!(scene.refused(), counts(&[("HelloRefused", 2), ("OtherAddress", 101), ("Stale", 101)]));
    scene.assert_unmoved();
}

#[test]
fn a_whole_captured_session_replayed_later_moves_nothing() {
    let key = key();
    let mut pack = Pack::new(config()).with_key(&key);
    // The first console's session: hello, enable, half a second of a move.
    let mut first = Console::new(&key, CONSOLE);
    first.open(&mut pack, 0.0);
    assert_eq!(first.command(&mut pack, Command::Enable, 0.0), Reply::Accepted);
    let mut t = 0.0;
    for _ in 0..500 {
        t += 0.001;
        let bytes = first.datagram(setpoint(far()));
        pack.receive(&bytes, first.from, t);
        pack.step(t);
    }
    assert!(pack.bus.axes[0].position() > 1000, "it moved: {}", pack.bus.axes[0].position());
    // It stops without a word; the watchdog stops the pack.
    pack.step(t + 1.0);
    assert_eq!(pack.state, PackState::Fault);
    // Another console takes over and clears the fault: a replayed enable
    // would arm the pack again, were it taken.
    let mut observer = Console::new(&key, OBSERVER);
    observer.open(&mut pack, t + 1.0);
    assert_eq!(observer.command(&mut pack, Command::ClearFault, t + 1.0), Reply::Accepted);
    assert_eq!(pack.state, PackState::Idle);
    let twin = pack.clone();
    let mut scene = Scene { pack, twin, console: observer, t: t + 1.0 };
    let captured = first.sent.clone();
    for from in [INTRUDER, CONSOLE] {
        let mut replay = captured.iter();
        scene.run(0.6, |_| replay.next().map(|b| vec![(b.clone(), from)]).unwrap_or_default());
    }
    // Its hello cannot take the observer's live session; the rest belong to a
    // session that is over.
    assert_eq!(scene.refused(), counts(&[("HelloRefused", 2), ("OtherSession", 2 * 501)]));
    scene.assert_unmoved();
    assert_eq!(scene.pack.state, PackState::Idle);
}

#[test]
fn version_1_frames_are_refused_as_version_1() {
    let key = key();
    let mut scene = Scene::armed(Pack::new(config()).with_key(&key), &key);
    let mut move_payload = vec![0u8; 8];
    for p in far() {
        move_payload.extend_from_slice(&p.to_le_bytes());
    }
    move_payload.extend_from_slice(&0u16.to_le_bytes());
    move_payload.extend_from_slice(&MOTION_ENABLED.to_le_bytes());
    assert_eq!(move_payload.len(), 88);
    let mut sequence = 0u32;
    scene.run(0.1, |_| {
        sequence += 1;
        vec![
            (version_1(0x01, sequence, &move_payload), CONSOLE),
            (version_1(0x03, sequence, &[0; 8]), CONSOLE),
            (version_1(0x02, sequence, &[Command::Disable as u8, 0, 0, 0]), INTRUDER),
        ]
    });
    assert_eq!(version_1(0x01, 1, &move_payload).len(), 14 + 88);
    assert_eq!(scene.refused(), counts(&[("Version1", 300)]));
    scene.assert_unmoved();
}

#[test]
fn unauthenticated_frames_to_a_keyed_pack_are_refused() {
    refused_when_signed_with(&Signer::unauthenticated());
}

/// A keyed, armed pack sent frames signed with `wrong` for 100 ms: a session
/// of their own from a new address, a move and a disarm in the console's
/// session from the console's own. Every one is refused for its signature,
/// and nothing moves.
fn refused_when_signed_with(wrong: &Signer) {
    let key = key();
    let mut scene = Scene::armed(Pack::new(config()).with_key(&key), &key);
    let session = scene.console.session.id().expect("a session");
    let mut sequence = 1_000;
    scene.run(0.1, |_| {
        sequence += 1;
        vec![
            (signed(&Frame { session: 0, sequence: 0, message: Message::Hello { nonce: 7 } }, wrong), INTRUDER),
            (signed(&Frame { session, sequence, message: setpoint(far()) }, wrong), CONSOLE),
            (signed(&Frame { session, sequence, message: Message::command(Command::Disable, 0) }, wrong), CONSOLE),
        ]
    });
    assert_eq!(scene.refused(), counts(&[("BadSignature", 300)]));
    scene.assert_unmoved();
    assert_eq!(scene.pack.state, PackState::Armed);
}

#[test]
fn a_keyless_pack_refuses_frames_from_beyond_this_machine() {
    // The session's rules alone: a hello from 192.168.x.x starts nothing, one
    // from this machine or a serial line (no address) does.
    let keyless = PackView { armed: false, quiet_after: 0.1, unauthenticated: true };
    let (mut session, mut console, mut stats) =
        (PackSession::default(), ConsoleSession::default(), LinkStats::default());
    assert_eq!(
        session.admit(console.hello(), Some(REMOTE), 0.0, keyless, &mut stats),
        Err(FrameError::Unauthenticated)
    );
    assert_eq!((session.id(), session.peer()), (None, None));
    assert!(matches!(
        session.admit(console.hello(), Some(CONSOLE), 0.0, keyless, &mut stats),
        Ok(Admitted::Hello { .. })
    ));
    assert!(matches!(session.admit(console.hello(), None, 1.0, keyless, &mut stats), Ok(Admitted::Hello { .. })));
    // With a key, the address is no matter: the signature is.
    let keyed = PackView { unauthenticated: false, ..keyless };
    assert!(matches!(
        PackSession::default().admit(console.hello(), Some(REMOTE), 0.0, keyed, &mut stats),
        Ok(Admitted::Hello { .. })
    ));

    // A fresh keyless pack: a remote hello is refused and names no console.
    let mut pack = Pack::new(config());
    let hello = ConsoleSession::default().hello();
    assert!(pack.handle(hello, Some(REMOTE), 0.0).is_none());
    assert_eq!((pack.peer(), pack.stats.errors.get("Unauthenticated")), (None, Some(&1)));

    // Armed by a console on this machine, it refuses whatever comes from
    // beyond, validly signed with the zero key and in the session though it is.
    let mut scene = Scene::armed(Pack::new(config()), &Key::unauthenticated());
    let zero = Signer::unauthenticated();
    let session = scene.console.session.id().expect("a session");
    let mut sequence = 1_000;
    scene.run(0.1, |_| {
        sequence += 1;
        vec![
            (signed(&Frame { session: 0, sequence: 0, message: Message::Hello { nonce: 1 } }, &zero), REMOTE),
            (signed(&Frame { session, sequence, message: setpoint(far()) }, &zero), REMOTE),
            (signed(&Frame { session, sequence, message: Message::command(Command::Disable, 0) }, &zero), REMOTE),
        ]
    });
    assert_eq!(scene.refused(), counts(&[("Unauthenticated", 300)]));
    scene.assert_unmoved();
}

/// One change to a frame's bytes.
#[derive(Debug, Clone)]
enum Mutation {
    Flip(prop::sample::Index, u8),
    Insert(prop::sample::Index, u8),
    Delete(prop::sample::Index),
    Truncate(prop::sample::Index),
    Duplicate(prop::sample::Index, usize),
}

fn mutation() -> impl Strategy<Value = Mutation> {
    prop_oneof![
        (any::<prop::sample::Index>(), 0u8..8).prop_map(|(i, b)| Mutation::Flip(i, b)),
        (any::<prop::sample::Index>(), any::<u8>()).prop_map(|(i, b)| Mutation::Insert(i, b)),
        any::<prop::sample::Index>().prop_map(Mutation::Delete),
        any::<prop::sample::Index>().prop_map(Mutation::Truncate),
        (any::<prop::sample::Index>(), 1usize..32).prop_map(|(i, n)| Mutation::Duplicate(i, n)),
    ]
}

fn mutate(bytes: &mut Vec<u8>, m: &Mutation) {
    if bytes.is_empty() {
        if let Mutation::Insert(_, b) = m {
            bytes.push(*b);
        }
        return;
    }
    match *m {
        Mutation::Flip(i, bit) => {
            let i = i.index(bytes.len());
            bytes[i] ^= 1 << bit;
        }
        Mutation::Insert(i, b) => bytes.insert(i.index(bytes.len() + 1), b),
        Mutation::Delete(i) => {
            bytes.remove(i.index(bytes.len()));
        }
        Mutation::Truncate(i) => bytes.truncate(i.index(bytes.len())),
        Mutation::Duplicate(i, n) => {
            let from = i.index(bytes.len());
            let run: Vec<u8> = bytes[from..(from + n).min(bytes.len())].to_vec();
            let at = from + run.len();
            bytes.splice(at..at, run);
        }
    }
}

/// A frame of every type, with values its fields can hold on the wire.
fn any_frame() -> impl Strategy<Value = Frame> {
    let report = (any::<i32>(), any::<i32>(), 0u8..5, 0u16..0x80).prop_map(|(position, velocity, s, errors)| {
        let state =
            [MotorState::Disabled, MotorState::Ready, MotorState::Enabled, MotorState::QuickStop, MotorState::Fault]
                [usize::from(s)];
        MotorReport { position, velocity, current_ma: 1, temperature_decidegrees: 250, state, errors }
    });
    let state = prop::sample::select(vec![PackState::Idle, PackState::Armed, PackState::Stopping, PackState::Fault]);
    let reply = prop::sample::select(vec![Reply::Accepted, Reply::NotInThisState, Reply::ArgumentOutOfRange]);
    let message = prop_oneof![
        (prop::array::uniform19(any::<i32>()), any::<u16>(), any::<u16>()).prop_map(
            |(positions, spindle_rpm, flags)| {
                Message::Setpoint(Setpoint { time_us: 1, positions, spindle_rpm, flags })
            }
        ),
        (any::<u8>(), any::<u16>()).prop_map(|(code, argument)| Message::Command { code, argument }),
        any::<u64>().prop_map(|time_us| Message::Heartbeat { time_us }),
        any::<u64>().prop_map(|nonce| Message::Hello { nonce }),
        (0..=SEQUENCE_MAX, state, any::<u32>(), prop::collection::vec(report, MOTORS)).prop_map(
            |(last_setpoint, state, refused, motors)| {
                let motors: [MotorReport; MOTORS] = std::array::from_fn(|i| motors[i]);
                Message::Telemetry(Box::new(Telemetry {
                    time_us: 9,
                    last_setpoint,
                    state,
                    flags: 0,
                    spindle_rpm: 100,
                    refused,
                    motors,
                }))
            }
        ),
        (0..=SEQUENCE_MAX, any::<u8>(), reply).prop_map(|(sequence, command, reply)| Message::Ack {
            sequence,
            command,
            reply
        }),
        (any::<u64>(), any::<[u8; 8]>()).prop_map(|(nonce, limits)| Message::Welcome { nonce, limits }),
    ];
    (any::<u64>(), 0..=SEQUENCE_MAX, message).prop_map(|(session, sequence, message)| Frame {
        session,
        sequence,
        message,
    })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(2048))]

    /// Flipped, inserted, deleted, cut or repeated bytes of a signed frame:
    /// `decode` never panics, and what it takes is the frame itself, unchanged.
    #[test]
    fn a_mutated_frame_never_decodes_to_another_valid_frame(
        frame in any_frame(),
        key in prop_oneof![Just([0u8; 32]), any::<[u8; 32]>()],
        mutations in prop::collection::vec(mutation(), 1..5),
    ) {
        let signer = Signer::new(&Key::from_bytes(key));
        let original = signed(&frame, &signer);
        let mut bytes = original.clone();
        for m in &mutations {
            mutate(&mut bytes, m);
            if let Ok(taken) = decode(&bytes, &signer) {
                prop_assert_eq!(&taken, &frame, "a mutation decoded to another frame");
                prop_assert!(bytes == original, "altered bytes taken");
            }
        }
    }
}

// The mock pack on real sockets.

/// Send a command on `link` and wait for its acknowledgement, feeding the
/// watchdog with heartbeats meanwhile.
async fn command(link: &mut Link, command: Command) -> Reply {
    let sequence = link.send(Message::command(command, 0)).await.expect("sent").expect("in a session");
    let deadline = Instant::now() + Duration::from_secs(2);
    while Instant::now() < deadline {
        while let Ok(Some(frame)) = link.recv(Duration::from_millis(1)).await {
            if let Message::Ack { sequence: s, reply, .. } = frame.message
                && s == sequence
            {
                return reply;
            }
        }
        link.send(Message::Heartbeat { time_us: 0 }).await.expect("sent");
    }
    panic!("no acknowledgement of {command:?}");
}

/// Send `message()` every millisecond until telemetry shows `done`, for at most `within`.
async fn drive_until(
    link: &mut Link,
    message: impl Fn() -> Message,
    within: Duration,
    done: impl Fn(&Telemetry) -> bool,
) -> Telemetry {
    let deadline = Instant::now() + within;
    let mut tick = tokio::time::interval(Duration::from_millis(1));
    let mut last = None;
    while Instant::now() < deadline {
        tick.tick().await;
        link.send(message()).await.expect("sent");
        while let Ok(Some(frame)) = link.recv(Duration::ZERO).await {
            if let Message::Telemetry(t) = frame.message {
                if done(&t) {
                    return *t;
                }
                last = Some(*t);
            }
        }
    }
    panic!("not seen within {within:?}; the last telemetry: {last:?}");
}

fn still_at(t: &Telemetry, at: &[MotorReport; MOTORS], counts: i32) -> bool {
    t.motors.iter().zip(at).all(|(m, a)| (m.position - a.position).abs() <= counts)
}

/// A console's stale frames, sent again from a second address while it is
/// live, at 500 Hz: refused as from another address; the second socket hears
/// nothing, and the console every frame the pack sends.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_spoofed_stale_frame_from_a_second_address_gets_nothing() {
    let _serial = SERIAL.lock().await;
    let key = key();
    let signer = Signer::new(&key);
    let socket = UdpSocket::bind("127.0.0.1:0").await.expect("bind");
    let address = socket.local_addr().expect("address");
    let running = spawn(Pack::new(config()).with_key(&key), PackWire::Udp(socket), Impairments::default());
    let mut link = Link::open(&format!("udp://{address}").parse().expect("address"), &key).await.expect("open");
    link.connect(Duration::from_secs(2)).await.expect("welcomed");
    let session = link.session().expect("a session");
    assert_eq!(command(&mut link, Command::Enable).await, Reply::Accepted);
    // A move out and back: its frames are what the spoofer will send.
    let mut moving = Vec::new();
    for _ in 0..200 {
        let sequence = link.send(setpoint(far())).await.expect("sent").expect("in a session");
        moving.push(Frame { session, sequence, message: setpoint(far()) });
        tokio::time::sleep(Duration::from_millis(1)).await;
        while let Ok(Some(_)) = link.recv(Duration::ZERO).await {}
    }
    let home = drive_until(
        &mut link,
        || setpoint([0; MOTORS]),
        Duration::from_secs(5),
        |t| t.motors.iter().all(|m| m.position.abs() <= 2 && m.velocity == 0),
    )
    .await;

    let spoofer = std::net::UdpSocket::bind("127.0.0.1:0").expect("bind");
    spoofer.connect(address).expect("connect");
    spoofer.set_nonblocking(true).expect("nonblocking");
    let (lost, sessions) = (link.stats.lost, link.stats.sessions);
    let (mut spoofed, mut heard_by_spoofer, mut telemetry) = (0u64, 0, 0);
    let mut tick = tokio::time::interval(Duration::from_millis(1));
    for k in 0..500 {
        tick.tick().await;
        link.send(setpoint([0; MOTORS])).await.expect("sent");
        if k % 2 == 0 {
            // Byte for byte what the console sent then: the same frame, signed with the same key.
            let replayed = signed(&moving[(k / 2) % moving.len()], &signer);
            spoofer.send(&replayed).expect("sent");
            spoofed += 1;
        }
        let mut buf = [0u8; 2048];
        while spoofer.recv(&mut buf).is_ok() {
            heard_by_spoofer += 1;
        }
        while let Ok(Some(frame)) = link.recv(Duration::ZERO).await {
            if let Message::Telemetry(t) = frame.message {
                telemetry += 1;
                assert_eq!(t.state, PackState::Armed);
                assert!(still_at(&t, &home.motors, 3), "moved: {:?}", t.motors);
            }
        }
    }
    tokio::time::sleep(Duration::from_millis(50)).await;
    while let Ok(Some(_)) = link.recv(Duration::ZERO).await {}
    let mut buf = [0u8; 2048];
    while spoofer.recv(&mut buf).is_ok() {
        heard_by_spoofer += 1;
    }
    assert_eq!(heard_by_spoofer, 0, "the spoofer was sent something");
    assert!(telemetry >= 250, "the console took {telemetry} telemetry frames in 500 ms");
    assert_eq!(link.stats.lost - lost, 0, "telemetry missed the console");
    assert_eq!((link.stats.sessions, link.session()), (sessions, Some(session)));
    let pack = running.pack.lock().expect("pack");
    assert_eq!(pack.stats.errors.get("OtherAddress"), Some(&spoofed));
    assert_eq!((pack.stats.stale, pack.stats.error_total()), (0, spoofed));
    assert_eq!(pack.state, PackState::Armed);
    assert_ne!(pack.peer(), Some(Some(spoofer.local_addr().expect("bound"))));
}

/// The console goes quiet; its last heartbeat is sent again every 2 ms, from
/// its own address. Stale: the watchdog stops the pack as if nothing came.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_replayed_heartbeat_does_not_hold_off_the_watchdog() {
    let _serial = SERIAL.lock().await;
    let key = key();
    let signer = Signer::new(&key);
    let socket = UdpSocket::bind("127.0.0.1:0").await.expect("bind");
    let address = socket.local_addr().expect("address");
    let running = spawn(Pack::new(config()).with_key(&key), PackWire::Udp(socket), Impairments::default());
    // A console by hand, to keep the very bytes it sent.
    let console = UdpSocket::bind("127.0.0.1:0").await.expect("bind");
    console.connect(address).await.expect("connect");
    let (mut session, mut stats) = (ConsoleSession::default(), LinkStats::default());
    let mut buf = [0u8; 2048];
    let mut take = |bytes: &[u8], session: &mut ConsoleSession| {
        decode(bytes, &signer).and_then(|f| session.admit(f, &mut stats)).ok()
    };
    let deadline = Instant::now() + Duration::from_secs(2);
    while session.id().is_none() {
        assert!(Instant::now() < deadline, "no welcome");
        console.send(&signed(&session.hello(), &signer)).await.expect("sent");
        if let Ok(Ok(n)) = tokio::time::timeout(Duration::from_millis(50), console.recv(&mut buf)).await {
            take(&buf[..n], &mut session);
        }
    }
    let enable = session.frame(Message::command(Command::Enable, 0)).expect("in a session");
    console.send(&signed(&enable, &signer)).await.expect("sent");
    let mut tick = tokio::time::interval(Duration::from_millis(1));
    let mut last = Vec::new();
    // 200 ms of a move (so that stopping takes a while), then a heartbeat.
    for k in 0..=200 {
        tick.tick().await;
        let message = if k < 200 { setpoint(far()) } else { Message::Heartbeat { time_us: 1 } };
        last = signed(&session.frame(message).expect("in a session"), &signer);
        console.send(&last).await.expect("sent");
        while let Ok(n) = console.try_recv(&mut buf) {
            take(&buf[..n], &mut session);
        }
    }
    let quiet = Instant::now();
    assert_eq!(running.pack.lock().expect("pack").state, PackState::Armed);

    let (mut replays, mut stopped_after, mut states) = (0u64, None, Vec::new());
    while quiet.elapsed() < Duration::from_secs(2) && states.last() != Some(&PackState::Fault) {
        tick.tick().await;
        if quiet.elapsed() >= Duration::from_millis(2 * replays + 2) {
            console.send(&last).await.expect("sent");
            replays += 1;
        }
        if stopped_after.is_none() && running.pack.lock().expect("pack").state != PackState::Armed {
            stopped_after = Some(quiet.elapsed());
        }
        while let Ok(n) = console.try_recv(&mut buf) {
            if let Some(Frame { message: Message::Telemetry(t), .. }) = take(&buf[..n], &mut session)
                && states.last() != Some(&t.state)
            {
                states.push(t.state);
            }
        }
    }
    let ms = stopped_after.expect("the watchdog fired").as_secs_f64() * 1e3;
    assert!((80.0..=120.0).contains(&ms), "stopped {ms:.1} ms after the last fresh frame");
    // The pack's telemetry, still to the console: stopping, then fault.
    assert_eq!(states, [PackState::Armed, PackState::Stopping, PackState::Fault]);
    tokio::time::sleep(Duration::from_millis(20)).await;
    let pack = running.pack.lock().expect("pack");
    assert!(replays >= 40, "{replays} replays");
    assert_eq!((pack.stats.stale, pack.stats.error_total()), (replays, replays));
    assert!(pack.bus.axes.iter().all(|a| a.errors & tendon::link::protocol::errors::WATCHDOG != 0));
}

// The `tendon` binary.

/// A scratch directory of the test's own, removed when it ends.
struct Scratch(PathBuf);

impl Scratch {
    fn new(name: &str) -> Scratch {
        let dir = std::env::temp_dir().join(format!("tendon-auth-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).expect("a scratch directory");
        Scratch(dir)
    }

    fn path(&self, name: &str) -> PathBuf {
        self.0.join(name)
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// `tendon ARGS`, killed if it is still running after 20 s (a refusal is immediate).
fn tendon(args: &[&std::ffi::OsStr]) -> std::process::Output {
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_tendon"))
        .args(args)
        .stdin(std::process::Stdio::null())
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("the binary runs");
    let deadline = Instant::now() + Duration::from_secs(20);
    while child.try_wait().expect("waits").is_none() && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(20));
    }
    let _ = child.kill();
    child.wait_with_output().expect("output")
}

fn os<'a>(args: &'a [&'a str]) -> Vec<&'a std::ffi::OsStr> {
    args.iter().map(std::ffi::OsStr::new).collect()
}

/// Refused at once: exit code 1, one line on stderr saying `says`.
fn assert_refused(o: &std::process::Output, says: &str) {
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "stderr: {err}");
    assert_eq!(err.trim_end().lines().count(), 1, "{err}");
    assert!(err.starts_with("tendon: ") && err.contains(says), "expected {says:?} in {err}");
}

fn keygen(file: &Path) -> std::process::Output {
    tendon(&[std::ffi::OsStr::new("keygen"), file.as_os_str()])
}

#[cfg(unix)]
fn mode(path: &Path) -> u32 {
    use std::os::unix::fs::PermissionsExt;
    std::fs::metadata(path).expect("exists").permissions().mode() & 0o777
}

#[cfg(unix)]
#[test]
fn keygen_writes_a_private_key_and_never_overwrites_one() {
    let scratch = Scratch::new("keygen");
    let file = scratch.path("link.key");
    let o = keygen(&file);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(String::from_utf8_lossy(&o.stdout).contains("--key"));
    assert_eq!(mode(&file), 0o600);
    let text = std::fs::read_to_string(&file).expect("readable by its owner");
    let hex = text.strip_suffix('\n').expect("one line");
    assert!(hex.len() == 64 && hex.chars().all(|c| c.is_ascii_hexdigit()), "{text:?}");
    let key = Key::load(&file).expect("loads");
    assert!(!key.is_unauthenticated());
    // Never over an existing key: the other end may hold it.
    assert_refused(&keygen(&file), "exists already");
    assert_eq!(std::fs::read_to_string(&file).expect("still there"), text);
    // Each key is new.
    let other = scratch.path("other.key");
    assert!(keygen(&other).status.success());
    assert_ne!(Key::load(&other).expect("loads"), key);
}

#[cfg(unix)]
#[test]
fn a_key_file_others_can_read_is_refused_with_chmod_600() {
    use std::os::unix::fs::PermissionsExt;
    let scratch = Scratch::new("readable");
    let file = scratch.path("link.key");
    assert!(keygen(&file).status.success());
    let log = scratch.path("console.log");
    let key = file.to_str().expect("utf-8");
    for readable in [0o640, 0o604, 0o660] {
        std::fs::set_permissions(&file, std::fs::Permissions::from_mode(readable)).expect("chmod");
        assert_refused(&tendon(&os(&["mock", "--udp", "127.0.0.1:0", "--key", key])), "chmod 600");
        let log = log.to_str().expect("utf-8");
        let o = tendon(&os(&["--log", log, "console", "--link", "udp://127.0.0.1:9", "--key", key]));
        assert_refused(&o, "chmod 600");
    }
}

#[test]
fn without_a_key_nothing_listens_or_connects_beyond_this_machine() {
    let scratch = Scratch::new("keyless");
    let o = tendon(&os(&["mock", "--udp", "0.0.0.0:9000"]));
    assert_refused(&o, "tendon keygen");
    assert!(String::from_utf8_lossy(&o.stderr).contains("--key"));
    let log = scratch.path("console.log");
    let log = log.to_str().expect("utf-8");
    let o = tendon(&os(&["--log", log, "console", "--link", "udp://192.0.2.1:9000"]));
    assert_refused(&o, "tendon keygen");
}

/// `tendon mock --udp 127.0.0.1:0 ARGS` and where it listens; killed when dropped.
struct Mock {
    child: std::process::Child,
    address: SocketAddr,
    _stdout: std::io::BufReader<std::process::ChildStdout>,
}

impl Mock {
    fn start(key: &Path) -> Mock {
        let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_tendon"))
            .args(["mock", "--udp", "127.0.0.1:0", "--key"])
            .arg(key)
            .stdout(std::process::Stdio::piped())
            .spawn()
            .expect("tendon mock starts");
        // Kept open: the pack's further lines have somewhere to go.
        let mut stdout = std::io::BufReader::new(child.stdout.take().expect("stdout"));
        let mut first = String::new();
        stdout.read_line(&mut first).expect("it says where it listens");
        let address = first.trim().rsplit("udp://").next().and_then(|a| a.parse().ok());
        Mock { child, address: address.unwrap_or_else(|| panic!("no address in {first:?}")), _stdout: stdout }
    }
}

impl Drop for Mock {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// Datagrams as they were sent, each with its time.
type Capture = Arc<Mutex<Vec<(Instant, Vec<u8>)>>>;

/// Between a console (at `front`) and the pack (through `back`): every
/// datagram the console sends is recorded with its time, and forwarded.
async fn relay(front: UdpSocket, back: UdpSocket, capture: Capture) {
    let (mut up, mut down) = ([0u8; 2048], [0u8; 2048]);
    let mut console = None;
    loop {
        tokio::select! {
            got = front.recv_from(&mut up) => {
                let Ok((n, from)) = got else { continue };
                console = Some(from);
                capture.lock().expect("capture").push((Instant::now(), up[..n].to_vec()));
                let _ = back.send(&up[..n]).await;
            }
            got = back.recv(&mut down) => {
                let (Ok(n), Some(to)) = (got, console) else { continue };
                let _ = front.send_to(&down[..n], to).await;
            }
        }
    }
}

/// Every datagram of a console's session with a `tendon mock --key` process,
/// its hello, enable and moving setpoints, recorded; the console stopped; the
/// recording replayed at its own pace from a new socket while another console
/// holds the pack: nothing moves, every replayed frame is refused, the new
/// socket hears nothing, and the console keeps its telemetry.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_whole_captured_session_replayed_to_tendon_mock_moves_nothing() {
    let _serial = SERIAL.lock().await;
    let scratch = Scratch::new("replay");
    let key_file = scratch.path("link.key");
    assert!(keygen(&key_file).status.success());
    let key = Key::load(&key_file).expect("a key");
    let mock = Mock::start(&key_file);

    // The first console, through a relay that records what it sends.
    let front = UdpSocket::bind("127.0.0.1:0").await.expect("bind");
    let back = UdpSocket::bind("127.0.0.1:0").await.expect("bind");
    back.connect(mock.address).await.expect("connect");
    let relay_at = front.local_addr().expect("bound");
    let capture = Arc::new(Mutex::new(Vec::new()));
    let relaying = tokio::spawn(relay(front, back, capture.clone()));
    let mut first = Link::open(&format!("udp://{relay_at}").parse().expect("address"), &key).await.expect("open");
    first.connect(Duration::from_secs(2)).await.expect("welcomed");
    assert_eq!(command(&mut first, Command::Enable).await, Reply::Accepted);
    drive_until(&mut first, || setpoint(far()), Duration::from_secs(5), |t| t.motors[0].position > 1500).await;
    // It stops.
    drop(first);
    relaying.abort();
    let _ = relaying.await;
    let captured = capture.lock().expect("capture").clone();
    let kinds: Vec<Message> = captured
        .iter()
        .map(|(_, b)| decode(b, &Signer::new(&key)).expect("the console's own frames").message)
        .collect();
    assert!(kinds.iter().any(|m| matches!(m, Message::Hello { .. })));
    assert!(kinds.iter().any(|m| *m == Message::command(Command::Enable, 0)));
    let moves = kinds.iter().filter(|m| **m == setpoint(far())).count();
    assert!(moves >= 20, "{moves} moving setpoints captured");

    // Another console: welcomed once the watchdog has stopped the pack; it
    // clears the fault, so that a replayed enable would arm it again.
    let mut console =
        Link::open(&format!("udp://{}", mock.address).parse().expect("address"), &key).await.expect("open");
    console.connect(Duration::from_secs(2)).await.expect("welcomed after the watchdog");
    let heartbeat = || Message::Heartbeat { time_us: 0 };
    drive_until(&mut console, heartbeat, Duration::from_secs(5), |t| t.state == PackState::Fault).await;
    assert_eq!(command(&mut console, Command::ClearFault).await, Reply::Accepted);
    let before = drive_until(&mut console, heartbeat, Duration::from_secs(2), |t| t.state == PackState::Idle).await;
    let session = console.session();

    // The replay, at the pace it was recorded, from a socket of its own.
    let replayer = UdpSocket::bind("127.0.0.1:0").await.expect("bind");
    replayer.connect(mock.address).await.expect("connect");
    let replay = tokio::spawn(async move {
        let (start, recorded) = (tokio::time::Instant::now(), captured[0].0);
        for (at, bytes) in &captured {
            tokio::time::sleep_until(start + (*at - recorded)).await;
            replayer.send(bytes).await.expect("sent");
        }
        // Anything the pack sends it, then or soon after.
        let mut heard = 0;
        let mut buf = [0u8; 2048];
        while let Ok(Ok(_)) = tokio::time::timeout(Duration::from_millis(200), replayer.recv(&mut buf)).await {
            heard += 1;
        }
        (captured.len() as u32, heard)
    });
    let mut tick = tokio::time::interval(Duration::from_millis(1));
    let (mut telemetry, mut latest) = (0, before);
    while !replay.is_finished() {
        tick.tick().await;
        console.send(heartbeat()).await.expect("sent");
        while let Ok(Some(frame)) = console.recv(Duration::ZERO).await {
            if let Message::Telemetry(t) = frame.message {
                assert_eq!(t.state, PackState::Idle, "the replay changed the pack's state");
                assert!(still_at(&t, &before.motors, 3), "the replay moved a motor: {:?}", t.motors);
                telemetry += 1;
                latest = *t;
            }
        }
    }
    let (replayed, heard) = replay.await.expect("the replay ran");
    assert_eq!(heard, 0, "the pack sent the replayer something");
    assert!(telemetry > 200, "the console took {telemetry} telemetry frames during the replay");
    assert_eq!(console.session(), session);
    // Every replayed frame refused, and nothing else.
    let refused = before.refused + replayed;
    let last = drive_until(&mut console, heartbeat, Duration::from_secs(2), |t| t.refused >= refused).await;
    assert_eq!((last.refused, latest.state), (refused, PackState::Idle));
    assert!(still_at(&last, &before.motors, 3));
}
