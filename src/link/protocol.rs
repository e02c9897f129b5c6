//! The wire protocol of `docs/protocol.md`, both ends: every message, its fixed
//! little-endian layout, and the checks a receiver makes. Offsets and sizes here
//! are the document's tables; change one, change both.

use super::auth::{Signer, TAG};
use crc::{CRC_32_ISO_HDLC, Crc, Table};

pub const MAGIC: u8 = 0x54;
pub const VERSION: u8 = 2;
/// Header (20 bytes), CRC (4) and signature (16) around every payload.
pub const OVERHEAD: usize = HEADER + 4 + TAG;
const HEADER: usize = 20;
/// Position-controlled motors in a setpoint and in telemetry (18 cables, the gripper).
pub const MOTORS: usize = 19;
/// The largest payload of any message type.
pub const MAX_PAYLOAD: usize = TELEMETRY_SIZE;
pub const MAX_FRAME: usize = OVERHEAD + MAX_PAYLOAD;
/// Sequence numbers are 48 bits on the wire.
pub const SEQUENCE_MAX: u64 = (1 << 48) - 1;

pub const SETPOINT_SIZE: usize = 88;
pub const COMMAND_SIZE: usize = 4;
pub const HEARTBEAT_SIZE: usize = 8;
pub const HELLO_SIZE: usize = 8;
pub const TELEMETRY_SIZE: usize = 24 + 16 * MOTORS;
pub const ACK_SIZE: usize = 12;
pub const WELCOME_SIZE: usize = 16;

/// CRC-32/ISO-HDLC: the CRC-32 of Ethernet and zlib (slice-by-16 tables: the
/// telemetry frame is 368 bytes, and a byte-wise table made the codec twice as slow).
pub const CRC: Crc<u32, Table<16>> = Crc::<u32, Table<16>>::new(&CRC_32_ISO_HDLC);

/// Why a frame was refused. Every kind is counted; none stops a reader.
/// The order is the order of the checks (docs/protocol.md, "Refusing frames").
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, thiserror::Error)]
#[non_exhaustive]
pub enum FrameError {
    #[error("frame shorter than the 40-byte minimum")]
    Truncated,
    #[error("bad magic byte")]
    BadMagic,
    #[error("a protocol version 1 frame (unsigned): update the other end to version 2")]
    Version1,
    #[error("unsupported protocol version")]
    BadVersion,
    #[error("payload length disagrees with the frame")]
    BadLength,
    #[error("CRC mismatch")]
    BadCrc,
    #[error("signature mismatch: forged, altered, or signed with another key")]
    BadSignature,
    #[error("unknown message type")]
    UnknownType,
    #[error("payload length wrong for its message type")]
    BadPayloadLength,
    #[error("a field holds a value the protocol does not define")]
    BadValue,
    #[error("serial frame longer than any valid frame")]
    FrameTooLong,
    #[error("serial frame not valid COBS")]
    BadCobs,
    #[error("a message type the other end sends, not this one")]
    WrongDirection,
    #[error("not in the present session (an old or another console's session)")]
    OtherSession,
    #[error("sequence not newer than one already taken (a replay or a reordering)")]
    Stale,
    #[error("from another address than the session's console")]
    OtherAddress,
    #[error("a hello refused: the pack is armed, or another console's session is live")]
    HelloRefused,
    #[error("unauthenticated frame from beyond this machine: give both ends a key (--key)")]
    Unauthenticated,
}

/// Motor states, in the spirit of CiA 402 drives.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum MotorState {
    #[default]
    Disabled = 0,
    Ready = 1,
    Enabled = 2,
    QuickStop = 3,
    Fault = 4,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum PackState {
    #[default]
    Idle = 0,
    Armed = 1,
    Stopping = 2,
    Fault = 3,
}

/// A winding above this temperature is over-temperature, degrees C
/// (docs/protocol.md, "Faults").
pub const OVER_TEMPERATURE_DEGC: f64 = 80.0;

/// A motor's error bits.
pub mod errors {
    pub const FOLLOWING: u16 = 1 << 0;
    pub const OVER_CURRENT: u16 = 1 << 1;
    pub const OVER_TEMPERATURE: u16 = 1 << 2;
    pub const ENCODER: u16 = 1 << 3;
    pub const TRAVEL_LIMIT: u16 = 1 << 4;
    pub const WATCHDOG: u16 = 1 << 5;
    pub const SETPOINT_OUT_OF_RANGE: u16 = 1 << 6;
    /// The drive's supply: input voltage out of range, or a shock on its circuit.
    pub const SUPPLY: u16 = 1 << 7;
    /// The drive does not answer on its bus, or its answers are corrupt.
    pub const BUS: u16 = 1 << 8;
    /// The bits that put a motor, and the pack, into fault.
    pub const FAULTS: u16 =
        FOLLOWING | OVER_CURRENT | OVER_TEMPERATURE | ENCODER | TRAVEL_LIMIT | WATCHDOG | SUPPLY | BUS;
    /// Every bit the protocol defines.
    pub const ALL: u16 = FAULTS | SETPOINT_OUT_OF_RANGE;
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Command {
    Enable = 1,
    Disable = 2,
    QuickStop = 3,
    ClearFault = 4,
    SetZero = 5,
    SetWatchdog = 6,
    /// Reset the pack's E-STOP latch (docs/protocol.md, "E-STOP").
    ResetStop = 7,
}

/// An acknowledgement's result.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Reply {
    Accepted = 0,
    UnknownCommand = 1,
    NotInThisState = 2,
    FaultCausePresent = 3,
    ArgumentOutOfRange = 4,
    /// Enable refused: the pack's positions have no zero since it started
    /// (its drives lose their turns over a restart): set zero first.
    NotZeroed = 5,
    /// Enable refused: the pack's E-STOP is latched; reset it (command 7) first.
    StopLatched = 6,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Setpoint {
    pub time_us: u64,
    pub positions: [i32; MOTORS],
    pub spindle_rpm: u16,
    /// Bit 0: motion enabled; bit 1: the console's E-STOP is latched.
    pub flags: u16,
}

pub const MOTION_ENABLED: u16 = 1;
/// Setpoint flag: the console's E-STOP is latched; the pack latches its own.
pub const ESTOP_LATCHED: u16 = 1 << 1;
/// Telemetry's pack flags, bit 0: the pack's E-STOP is latched.
pub const PACK_ESTOP: u8 = 1;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct MotorReport {
    pub position: i32,
    pub velocity: i32,
    pub current_ma: i16,
    pub temperature_decidegrees: i16,
    pub state: MotorState,
    pub errors: u16,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Telemetry {
    pub time_us: u64,
    /// The sequence of the last setpoint applied in this session; 0 for none yet.
    pub last_setpoint: u64,
    pub state: PackState,
    /// Bit 0 (`PACK_ESTOP`): the pack's E-STOP is latched.
    pub flags: u8,
    pub spindle_rpm: u16,
    /// Frames the pack has refused since it started, for every reason.
    pub refused: u32,
    pub motors: [MotorReport; MOTORS],
}

#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Message {
    Setpoint(Setpoint),
    /// A command by its code: a code the protocol does not define still decodes,
    /// so that the pack can refuse it with an acknowledgement.
    Command {
        code: u8,
        argument: u16,
    },
    Heartbeat {
        time_us: u64,
    },
    /// The console asks for a session; `nonce` is fresh for every hello.
    Hello {
        nonce: u64,
    },
    Telemetry(Box<Telemetry>),
    Ack {
        sequence: u64,
        command: u8,
        reply: Reply,
    },
    /// The pack's answer to a hello: the hello's nonce, and the digest of the
    /// limits the pack enforces (`limits::digest`).
    Welcome {
        nonce: u64,
        limits: [u8; 8],
    },
}

impl Message {
    pub fn command(command: Command, argument: u16) -> Message {
        Message::Command { code: command as u8, argument }
    }

    pub fn kind(&self) -> u8 {
        match self {
            Message::Setpoint(_) => 0x01,
            Message::Command { .. } => 0x02,
            Message::Heartbeat { .. } => 0x03,
            Message::Hello { .. } => 0x04,
            Message::Telemetry(_) => 0x10,
            Message::Ack { .. } => 0x11,
            Message::Welcome { .. } => 0x12,
        }
    }

    /// Whether the console sends this kind (types below 0x10); the pack sends the rest.
    pub fn from_console(&self) -> bool {
        self.kind() < 0x10
    }

    fn payload_size(kind: u8) -> Option<usize> {
        match kind {
            0x01 => Some(SETPOINT_SIZE),
            0x02 => Some(COMMAND_SIZE),
            0x03 => Some(HEARTBEAT_SIZE),
            0x04 => Some(HELLO_SIZE),
            0x10 => Some(TELEMETRY_SIZE),
            0x11 => Some(ACK_SIZE),
            0x12 => Some(WELCOME_SIZE),
            _ => None,
        }
    }

    /// The whole frame's size for a message type, bytes (before any serial framing).
    pub fn frame_size(kind: u8) -> Option<usize> {
        Message::payload_size(kind).map(|n| OVERHEAD + n)
    }
}

#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Frame {
    /// The session the frame belongs to: 0 in a hello, else the one the
    /// pack's welcome named.
    pub session: u64,
    /// 48 bits, strictly increasing per sender within a session, from 1.
    pub sequence: u64,
    pub message: Message,
}

/// Append the frame's bytes to `out`, signed by `signer`.
pub fn encode(frame: &Frame, signer: &Signer, out: &mut Vec<u8>) {
    let start = out.len();
    let kind = frame.message.kind();
    let size = Message::payload_size(kind).unwrap_or(0);
    out.extend_from_slice(&[MAGIC, VERSION, kind, 0]);
    out.extend_from_slice(&frame.session.to_le_bytes());
    out.extend_from_slice(&(frame.sequence & SEQUENCE_MAX).to_le_bytes()[..6]);
    out.extend_from_slice(&(size as u16).to_le_bytes());
    match &frame.message {
        Message::Setpoint(s) => {
            out.extend_from_slice(&s.time_us.to_le_bytes());
            for p in s.positions {
                out.extend_from_slice(&p.to_le_bytes());
            }
            out.extend_from_slice(&s.spindle_rpm.to_le_bytes());
            out.extend_from_slice(&s.flags.to_le_bytes());
        }
        Message::Command { code, argument } => {
            out.extend_from_slice(&[*code, 0]);
            out.extend_from_slice(&argument.to_le_bytes());
        }
        Message::Heartbeat { time_us } => out.extend_from_slice(&time_us.to_le_bytes()),
        Message::Hello { nonce } => out.extend_from_slice(&nonce.to_le_bytes()),
        Message::Telemetry(t) => {
            out.extend_from_slice(&t.time_us.to_le_bytes());
            out.extend_from_slice(&(t.last_setpoint & SEQUENCE_MAX).to_le_bytes());
            out.extend_from_slice(&[t.state as u8, t.flags]);
            out.extend_from_slice(&t.spindle_rpm.to_le_bytes());
            out.extend_from_slice(&t.refused.to_le_bytes());
            for m in &t.motors {
                out.extend_from_slice(&m.position.to_le_bytes());
                out.extend_from_slice(&m.velocity.to_le_bytes());
                out.extend_from_slice(&m.current_ma.to_le_bytes());
                out.extend_from_slice(&m.temperature_decidegrees.to_le_bytes());
                out.extend_from_slice(&[m.state as u8, 0]);
                out.extend_from_slice(&m.errors.to_le_bytes());
            }
        }
        Message::Ack { sequence, command, reply } => {
            out.extend_from_slice(&(sequence & SEQUENCE_MAX).to_le_bytes());
            out.extend_from_slice(&[*command, *reply as u8, 0, 0]);
        }
        Message::Welcome { nonce, limits } => {
            out.extend_from_slice(&nonce.to_le_bytes());
            out.extend_from_slice(limits);
        }
    }
    debug_assert_eq!(out.len() - start, HEADER + size);
    let crc = CRC.checksum(&out[start..]);
    out.extend_from_slice(&crc.to_le_bytes());
    let tag = signer.tag(&out[start..]);
    out.extend_from_slice(&tag);
}

/// Little-endian reads from a payload whose length was checked beforehand.
struct Reader<'a> {
    bytes: &'a [u8],
    at: usize,
}

impl Reader<'_> {
    fn take<const N: usize>(&mut self) -> [u8; N] {
        let mut out = [0; N];
        out.copy_from_slice(&self.bytes[self.at..self.at + N]);
        self.at += N;
        out
    }
    fn u8(&mut self) -> u8 {
        self.take::<1>()[0]
    }
    fn u16(&mut self) -> u16 {
        u16::from_le_bytes(self.take())
    }
    fn i16(&mut self) -> i16 {
        i16::from_le_bytes(self.take())
    }
    fn u32(&mut self) -> u32 {
        u32::from_le_bytes(self.take())
    }
    fn i32(&mut self) -> i32 {
        i32::from_le_bytes(self.take())
    }
    fn u64(&mut self) -> u64 {
        u64::from_le_bytes(self.take())
    }
}

/// Check and read one frame (a whole UDP datagram, or one COBS-decoded serial
/// frame), in the document's order: size, magic, version, length, CRC,
/// signature, type, payload length, values.
pub fn decode(bytes: &[u8], signer: &Signer) -> Result<Frame, FrameError> {
    // A version 1 frame is at least 14 bytes: told apart before the v2 minimum.
    if bytes.len() >= 2 && bytes[0] == MAGIC && bytes[1] == 1 {
        return Err(FrameError::Version1);
    }
    if bytes.len() < OVERHEAD {
        return Err(FrameError::Truncated);
    }
    if bytes[0] != MAGIC {
        return Err(FrameError::BadMagic);
    }
    if bytes[1] != VERSION {
        return Err(FrameError::BadVersion);
    }
    let size = usize::from(u16::from_le_bytes([bytes[18], bytes[19]]));
    if bytes.len() != OVERHEAD + size {
        return Err(FrameError::BadLength);
    }
    let (signed, tag) = bytes.split_at(HEADER + size + 4);
    let (body, crc) = signed.split_at(HEADER + size);
    if CRC.checksum(body) != u32::from_le_bytes([crc[0], crc[1], crc[2], crc[3]]) {
        return Err(FrameError::BadCrc);
    }
    if !signer.verify(signed, tag) {
        return Err(FrameError::BadSignature);
    }
    let kind = bytes[2];
    let expected = Message::payload_size(kind).ok_or(FrameError::UnknownType)?;
    if size != expected {
        return Err(FrameError::BadPayloadLength);
    }
    let mut r = Reader { bytes: body, at: 4 };
    let session = r.u64();
    let mut sequence = [0u8; 8];
    sequence[..6].copy_from_slice(&r.take::<6>());
    let sequence = u64::from_le_bytes(sequence);
    let _size = r.u16();
    let message = match kind {
        0x01 => Message::Setpoint(Setpoint {
            time_us: r.u64(),
            positions: std::array::from_fn(|_| r.i32()),
            spindle_rpm: r.u16(),
            flags: r.u16(),
        }),
        0x02 => {
            let code = r.u8();
            let _reserved = r.u8();
            let argument = r.u16();
            Message::Command { code, argument }
        }
        0x03 => Message::Heartbeat { time_us: r.u64() },
        0x04 => Message::Hello { nonce: r.u64() },
        0x10 => {
            let time_us = r.u64();
            let last_setpoint = r.u64() & SEQUENCE_MAX;
            let state = pack_state(r.u8()).ok_or(FrameError::BadValue)?;
            let flags = r.u8();
            let spindle_rpm = r.u16();
            let refused = r.u32();
            let mut motors = [MotorReport::default(); MOTORS];
            for m in &mut motors {
                m.position = r.i32();
                m.velocity = r.i32();
                m.current_ma = r.i16();
                m.temperature_decidegrees = r.i16();
                m.state = motor_state(r.u8()).ok_or(FrameError::BadValue)?;
                let _reserved = r.u8();
                m.errors = r.u16();
            }
            Message::Telemetry(Box::new(Telemetry {
                time_us,
                last_setpoint,
                state,
                flags,
                spindle_rpm,
                refused,
                motors,
            }))
        }
        0x11 => {
            let sequence = r.u64() & SEQUENCE_MAX;
            let command = r.u8();
            let reply = reply(r.u8()).ok_or(FrameError::BadValue)?;
            Message::Ack { sequence, command, reply }
        }
        0x12 => Message::Welcome { nonce: r.u64(), limits: r.take() },
        _ => return Err(FrameError::UnknownType),
    };
    Ok(Frame { session, sequence, message })
}

pub fn command(code: u8) -> Option<Command> {
    Some(match code {
        1 => Command::Enable,
        2 => Command::Disable,
        3 => Command::QuickStop,
        4 => Command::ClearFault,
        5 => Command::SetZero,
        6 => Command::SetWatchdog,
        7 => Command::ResetStop,
        _ => return None,
    })
}

fn pack_state(code: u8) -> Option<PackState> {
    Some(match code {
        0 => PackState::Idle,
        1 => PackState::Armed,
        2 => PackState::Stopping,
        3 => PackState::Fault,
        _ => return None,
    })
}

fn motor_state(code: u8) -> Option<MotorState> {
    Some(match code {
        0 => MotorState::Disabled,
        1 => MotorState::Ready,
        2 => MotorState::Enabled,
        3 => MotorState::QuickStop,
        4 => MotorState::Fault,
        _ => return None,
    })
}

fn reply(code: u8) -> Option<Reply> {
    Some(match code {
        0 => Reply::Accepted,
        1 => Reply::UnknownCommand,
        2 => Reply::NotInThisState,
        3 => Reply::FaultCausePresent,
        4 => Reply::ArgumentOutOfRange,
        5 => Reply::NotZeroed,
        6 => Reply::StopLatched,
        _ => return None,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crc_is_the_named_standard() {
        // The check value every CRC-32/ISO-HDLC implementation agrees on.
        assert_eq!(CRC.checksum(b"123456789"), 0xCBF4_3926);
    }

    #[test]
    fn sizes_match_the_document() {
        let frame = |kind| Message::frame_size(kind).unwrap_or(0);
        assert_eq!([frame(0x01), frame(0x02), frame(0x03), frame(0x04)], [128, 44, 48, 48]);
        assert_eq!([frame(0x10), frame(0x11), frame(0x12)], [368, 52, 56]);
        assert_eq!(MAX_FRAME, 368);
    }

    #[test]
    fn a_setpoint_laid_out_byte_by_byte() {
        // Built by hand from docs/protocol.md, not by `encode`.
        let mut positions = [0i32; MOTORS];
        positions[0] = -2;
        positions[18] = 0x0102_0304;
        let setpoint = Setpoint { time_us: 0x1122_3344_5566_7788, positions, spindle_rpm: 9000, flags: MOTION_ENABLED };
        let mut bytes = vec![0x54, 2, 0x01, 0];
        bytes.extend_from_slice(&[0x08, 0x07, 0x06, 0x05, 0x04, 0x03, 0x02, 0x01]);
        bytes.extend_from_slice(&[0x78, 0x56, 0x34, 0x12, 0xBC, 0x9A, 88, 0]);
        bytes.extend_from_slice(&[0x88, 0x77, 0x66, 0x55, 0x44, 0x33, 0x22, 0x11]);
        bytes.extend_from_slice(&[0xFE, 0xFF, 0xFF, 0xFF]);
        bytes.extend(std::iter::repeat_n(0u8, 4 * 17));
        bytes.extend_from_slice(&[0x04, 0x03, 0x02, 0x01]);
        bytes.extend_from_slice(&[0x28, 0x23, 0x01, 0x00]);
        let crc = CRC.checksum(&bytes);
        bytes.extend_from_slice(&crc.to_le_bytes());
        let signer = Signer::unauthenticated();
        let tag = signer.tag(&bytes);
        bytes.extend_from_slice(&tag);
        let frame =
            Frame { session: 0x0102_0304_0506_0708, sequence: 0x9ABC_1234_5678, message: Message::Setpoint(setpoint) };
        let mut encoded = Vec::new();
        encode(&frame, &signer, &mut encoded);
        assert_eq!(encoded, bytes);
        assert_eq!(decode(&bytes, &signer), Ok(frame));
    }
}
