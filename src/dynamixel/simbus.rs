//! Simulated servos on a pseudo-terminal: the master (the pack, a test,
//! `dynamixel2`) opens `path()` as it would a U2D2, and a thread on the other
//! end reads instruction packets, steps the servos in real time and answers
//! as the bus would: each status after the servo's return delay time and
//! the wire time of its bytes at the bus's baud rate (10 bits a byte), the
//! servos of a sync read one after the other in the order the request names
//! them, a fast sync read as one packet the servos build in turn.
//!
//! Where the manual says nothing, the bus does this: an instruction with a
//! bad CRC is counted and dropped (no servo answers it); in a sync read the
//! servos after a silent one still answer, each after its return delay from
//! the end of the last status on the wire; in a fast sync read a silent
//! servo ends the packet (the servos after it wait for a turn that never
//! comes), so the master gets the bytes before it and times out.
//!
//! A pty has no baud rate of its own: the thread holds each answer back
//! until the moment its last byte would have arrived on a real bus, and an
//! instruction is taken as arriving once the bus is free and its bytes have
//! had their wire time.

use std::fs::File;
use std::io::{self, Read, Write};
use std::os::fd::{AsFd, OwnedFd};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use nix::fcntl::{FcntlArg, OFlag, fcntl};
use nix::poll::{PollFd, PollFlags, PollTimeout, poll};
use nix::sys::termios::{SetArg, cfmakeraw, tcgetattr, tcsetattr};

use super::packet::{BROADCAST, Decoder, Packet, fast_status_parts, instruction};
use super::servo::{Answer, Slot};
use super::sim::SimServo;

/// What the bus thread saw and sent.
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq)]
pub struct Seen {
    /// Instruction packets taken (a good CRC).
    pub instructions: u64,
    /// Packets refused: a bad CRC or length.
    pub bad_packets: u64,
    pub bytes_in: u64,
    /// Status packets (or fast sync read parts) sent, and their bytes.
    pub statuses: u64,
    pub bytes_out: u64,
    /// Answers dropped because nobody read the pty.
    pub dropped: u64,
}

/// The servos and the counts, shared between the bus thread and the test.
#[derive(Debug)]
pub struct BusState {
    pub servos: Vec<SimServo>,
    pub seen: Seen,
}

impl BusState {
    pub fn servo(&self, id: u8) -> Option<&SimServo> {
        self.servos.iter().find(|s| s.id() == id)
    }

    pub fn servo_mut(&mut self, id: u8) -> Option<&mut SimServo> {
        self.servos.iter_mut().find(|s| s.id() == id)
    }
}

/// A simulated bus; dropping it stops its thread.
#[derive(Debug)]
pub struct SimBus {
    path: PathBuf,
    state: Arc<Mutex<BusState>>,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
    /// Kept open so that the pty does not hang up between masters.
    _slave: OwnedFd,
}

/// Open a pty pair and put `servos` on it at `baud`.
pub fn spawn(servos: Vec<SimServo>, baud: u32) -> io::Result<SimBus> {
    if baud == 0 {
        return Err(io::Error::new(io::ErrorKind::InvalidInput, "a baud rate of 0"));
    }
    let pty = nix::pty::openpty(None, None)?;
    // Raw until the master configures it: no echo of our own answers.
    let mut termios = tcgetattr(&pty.slave)?;
    cfmakeraw(&mut termios);
    tcsetattr(&pty.slave, SetArg::TCSANOW, &termios)?;
    let path = nix::unistd::ttyname(&pty.slave)?;
    let flags = OFlag::from_bits_truncate(fcntl(&pty.master, FcntlArg::F_GETFL)?);
    fcntl(&pty.master, FcntlArg::F_SETFL(flags | OFlag::O_NONBLOCK))?;
    let state = Arc::new(Mutex::new(BusState { servos, seen: Seen::default() }));
    let stop = Arc::new(AtomicBool::new(false));
    let thread = {
        let (state, stop) = (state.clone(), stop.clone());
        let master = File::from(pty.master);
        std::thread::Builder::new().name("dxl-sim".into()).spawn(move || run(master, &state, &stop, baud))?
    };
    Ok(SimBus { path, state, stop, thread: Some(thread), _slave: pty.slave })
}

impl SimBus {
    /// The device the master opens (/dev/pts/N).
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The servos and counts, shared with the bus thread: hold the lock briefly.
    pub fn state(&self) -> Arc<Mutex<BusState>> {
        self.state.clone()
    }

    /// Run `f` on the servos under the lock.
    pub fn with<R>(&self, f: impl FnOnce(&mut BusState) -> R) -> R {
        f(&mut lock(&self.state))
    }

    /// Run `f` on servo `id`, if it is on the bus.
    pub fn with_servo<R>(&self, id: u8, f: impl FnOnce(&mut SimServo) -> R) -> Option<R> {
        lock(&self.state).servo_mut(id).map(f)
    }

    pub fn seen(&self) -> Seen {
        lock(&self.state).seen
    }
}

impl Drop for SimBus {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(thread) = self.thread.take() {
            let _ = thread.join();
        }
    }
}

fn lock(state: &Mutex<BusState>) -> MutexGuard<'_, BusState> {
    state.lock().unwrap_or_else(|poisoned| poisoned.into_inner())
}

/// Seconds `bytes` take on the wire at `baud`, 8N1.
fn wire(bytes: usize, baud: u32) -> Duration {
    Duration::from_secs_f64(bytes as f64 * 10.0 / f64::from(baud))
}

fn run(mut master: File, state: &Mutex<BusState>, stop: &AtomicBool, baud: u32) {
    let mut decoder = Decoder::default();
    let mut buf = [0u8; 1024];
    let mut last = Instant::now();
    let mut bus_free = last;
    while !stop.load(Ordering::Relaxed) {
        let mut fds = [PollFd::new(master.as_fd(), PollFlags::POLLIN)];
        let ready = poll(&mut fds, PollTimeout::from(1u16)).unwrap_or(0) > 0;
        let now = Instant::now();
        let mut st = lock(state);
        let dt = now.duration_since(last).as_secs_f64();
        last = now;
        for servo in &mut st.servos {
            servo.step(dt);
        }
        if !ready {
            continue;
        }
        let n = match master.read(&mut buf) {
            Ok(n) => n,
            Err(e) if e.kind() == io::ErrorKind::WouldBlock || e.kind() == io::ErrorKind::Interrupted => 0,
            // EIO while no master has the pty open: wait for one.
            Err(_) => {
                drop(st);
                std::thread::sleep(Duration::from_millis(1));
                continue;
            }
        };
        st.seen.bytes_in += n as u64;
        let mut replies = Vec::new();
        for result in decoder.push(&buf[..n]) {
            let Ok(packet) = result else {
                st.seen.bad_packets += 1;
                continue;
            };
            if packet.instruction == instruction::STATUS {
                continue;
            }
            st.seen.instructions += 1;
            let arrived = now.max(bus_free) + wire(packet.encode().len(), baud);
            let mut answers = answer_all(&mut st.servos, &packet, arrived, baud);
            bus_free = answers.last().map_or(arrived, |(at, _)| *at);
            replies.append(&mut answers);
        }
        drop(st);
        for (at, bytes) in replies {
            sleep_until(at);
            let sent = send(&mut master, &bytes);
            let mut st = lock(state);
            if sent {
                st.seen.statuses += 1;
                st.seen.bytes_out += bytes.len() as u64;
            } else {
                st.seen.dropped += 1;
            }
        }
    }
}

/// Every servo takes `packet`; the answers, each with the moment its last
/// byte is on the wire.
fn answer_all(servos: &mut [SimServo], packet: &Packet, arrived: Instant, baud: u32) -> Vec<(Instant, Vec<u8>)> {
    let p = &packet.params;
    let listed: &[u8] = if packet.id == BROADCAST
        && (packet.instruction == instruction::SYNC_READ || packet.instruction == instruction::FAST_SYNC_READ)
    {
        p.get(4..).unwrap_or(&[])
    } else {
        &[]
    };
    // The servos a read names answer in its order; the rest take it after.
    let mut order: Vec<usize> = listed.iter().filter_map(|id| servos.iter().position(|s| s.id() == *id)).collect();
    let rest: Vec<usize> = (0..servos.len()).filter(|i| !order.contains(i)).collect();
    order.extend(rest);
    let mut out = Vec::new();
    let mut t = arrived;
    if packet.instruction == instruction::FAST_SYNC_READ && packet.id == BROADCAST {
        let length = p.get(2..4).map_or(0, |l| usize::from(u16::from_le_bytes([l[0], l[1]])));
        let mut slots: Vec<(Slot, bool, f64)> = Vec::new();
        let mut broken = false;
        for &id in listed {
            let Some(servo) = servos.iter_mut().find(|s| s.id() == id) else {
                broken = true;
                continue;
            };
            let answer = servo.handle(packet);
            match answer {
                Answer::Slot(slot) if !broken => slots.push((slot, servo.take_corruption(), servo.return_delay_s())),
                // Silent (off the bus, status return level 0): the servos after
                // it wait for a turn that does not come; the packet ends here.
                _ => broken = true,
            }
        }
        for &i in order.iter().skip(listed.len()) {
            servos[i].handle(packet);
        }
        let plain: Vec<Slot> = slots.iter().map(|(s, _, _)| s.clone()).collect();
        let parts = fast_status_parts(listed.len(), length, &plain);
        if let Some((_, _, delay)) = slots.first() {
            t += Duration::from_secs_f64(*delay);
        }
        for (mut part, (_, corrupt, _)) in parts.into_iter().zip(&slots) {
            if *corrupt {
                flip(&mut part);
            }
            t += wire(part.len(), baud);
            out.push((t, part));
        }
        return out;
    }
    for i in order {
        let servo = &mut servos[i];
        if let Answer::Status(status) = servo.handle(packet) {
            let mut bytes = status.encode();
            if servo.take_corruption() {
                flip(&mut bytes);
            }
            t += Duration::from_secs_f64(servo.return_delay_s()) + wire(bytes.len(), baud);
            out.push((t, bytes));
        }
    }
    out
}

/// A byte flipped after the CRC: the last before it.
fn flip(bytes: &mut [u8]) {
    if let Some(i) = bytes.len().checked_sub(3) {
        bytes[i] ^= 0x01;
    }
}

fn sleep_until(at: Instant) {
    let now = Instant::now();
    if at <= now {
        return;
    }
    let left = at - now;
    // The scheduler overshoots a sleep by 50-100 us: sleep short, then spin.
    if left > Duration::from_micros(300) {
        std::thread::sleep(left - Duration::from_micros(200));
    }
    while Instant::now() < at {
        std::thread::yield_now();
    }
}

/// Write all of `bytes`; false if nobody reads the pty for 20 ms.
fn send(master: &mut File, bytes: &[u8]) -> bool {
    let deadline = Instant::now() + Duration::from_millis(20);
    let mut at = 0;
    while at < bytes.len() {
        match master.write(&bytes[at..]) {
            Ok(n) => at += n,
            Err(e) if e.kind() == io::ErrorKind::WouldBlock || e.kind() == io::ErrorKind::Interrupted => {
                if Instant::now() > deadline {
                    return false;
                }
                std::thread::sleep(Duration::from_micros(100));
            }
            Err(_) => return false,
        }
    }
    let _ = master.flush();
    true
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_ping_through_the_pty_comes_back_after_the_return_delay() {
        let bus = spawn(vec![SimServo::new(1020, 1)], 1_000_000).expect("pty");
        let mut port = std::fs::OpenOptions::new().read(true).write(true).open(bus.path()).expect("open");
        let mut termios = tcgetattr(&port).expect("termios");
        cfmakeraw(&mut termios);
        tcsetattr(&port, SetArg::TCSANOW, &termios).expect("raw");
        let start = Instant::now();
        port.write_all(&Packet::new(1, instruction::PING, vec![]).encode()).expect("write");
        let mut decoder = Decoder::default();
        let mut got = Vec::new();
        let mut buf = [0u8; 64];
        while got.is_empty() {
            let n = port.read(&mut buf).expect("read");
            got = decoder.push(&buf[..n]);
        }
        // 10 bytes in, 500 us, 14 bytes out at 1 Mbps: 0.74 ms at least.
        assert!(start.elapsed() >= Duration::from_micros(740), "{:?}", start.elapsed());
        assert_eq!(got, [Ok(Packet::status(1, 0, &[0xFC, 0x03, super::super::sim::FIRMWARE]))]);
        assert_eq!(bus.seen().instructions, 1);
        // A bad CRC: counted, not answered.
        let mut bad = Packet::new(1, instruction::PING, vec![]).encode();
        bad[8] ^= 0xFF;
        port.write_all(&bad).expect("write");
        let start = Instant::now();
        while bus.seen().bad_packets == 0 {
            assert!(start.elapsed() < Duration::from_secs(5));
            std::thread::sleep(Duration::from_millis(1));
        }
        let seen = bus.seen();
        assert_eq!((seen.instructions, seen.statuses, seen.bytes_in, seen.bytes_out), (1, 1, 20, 14));
    }
}
