//! The wire protocol, version 2: every message round-trips signed, and nothing
//! a broken or hostile peer can send panics a reader or passes for a valid
//! frame. (What each end does with a valid frame, sessions and replays, is
//! `tests/auth.rs`.)

#[path = "common/version1.rs"]
mod version1;

use proptest::prelude::*;
use tendon::link::auth::{Key, Signer, TAG};
use tendon::link::framing::{SerialDecoder, encode_serial};
use tendon::link::protocol::{
    CRC, Command, Frame, FrameError, MOTORS, Message, MotorReport, MotorState, OVERHEAD, PackState, Reply,
    SEQUENCE_MAX, Setpoint, Telemetry, decode, encode, errors,
};
use version1::version_1;

fn motor_state() -> impl Strategy<Value = MotorState> {
    prop::sample::select(vec![
        MotorState::Disabled,
        MotorState::Ready,
        MotorState::Enabled,
        MotorState::QuickStop,
        MotorState::Fault,
    ])
}

/// Every message type, with any value its fields can hold on the wire
/// (sequences in 48 bits).
fn message() -> impl Strategy<Value = Message> {
    let setpoint = (any::<u64>(), prop::array::uniform19(any::<i32>()), any::<u16>(), any::<u16>()).prop_map(
        |(time_us, positions, spindle_rpm, flags)| {
            Message::Setpoint(Setpoint { time_us, positions, spindle_rpm, flags })
        },
    );
    let command = (
        prop::sample::select(vec![
            Command::Enable,
            Command::Disable,
            Command::QuickStop,
            Command::ClearFault,
            Command::SetZero,
            Command::SetWatchdog,
        ]),
        any::<u16>(),
    )
        .prop_map(|(command, argument)| Message::command(command, argument));
    let heartbeat = any::<u64>().prop_map(|time_us| Message::Heartbeat { time_us });
    let hello = any::<u64>().prop_map(|nonce| Message::Hello { nonce });
    let report = (any::<i32>(), any::<i32>(), any::<i16>(), any::<i16>(), motor_state(), 0..=errors::ALL).prop_map(
        |(position, velocity, current_ma, temperature_decidegrees, state, errors)| MotorReport {
            position,
            velocity,
            current_ma,
            temperature_decidegrees,
            state,
            errors,
        },
    );
    let telemetry = (
        any::<u64>(),
        0..=SEQUENCE_MAX,
        prop::sample::select(vec![PackState::Idle, PackState::Armed, PackState::Stopping, PackState::Fault]),
        any::<u8>(),
        any::<u16>(),
        any::<u32>(),
        prop::collection::vec(report, MOTORS),
    )
        .prop_map(|(time_us, last_setpoint, state, flags, spindle_rpm, refused, motors)| {
            let motors: [MotorReport; MOTORS] = std::array::from_fn(|i| motors[i]);
            Message::Telemetry(Box::new(Telemetry {
                time_us,
                last_setpoint,
                state,
                flags,
                spindle_rpm,
                refused,
                motors,
            }))
        });
    let ack = (
        0..=SEQUENCE_MAX,
        any::<u8>(),
        prop::sample::select(vec![
            Reply::Accepted,
            Reply::UnknownCommand,
            Reply::NotInThisState,
            Reply::FaultCausePresent,
            Reply::ArgumentOutOfRange,
            Reply::NotZeroed,
            Reply::StopLatched,
        ]),
    )
        .prop_map(|(sequence, command, reply)| Message::Ack { sequence, command, reply });
    let welcome = (any::<u64>(), any::<[u8; 8]>()).prop_map(|(nonce, limits)| Message::Welcome { nonce, limits });
    prop_oneof![setpoint, command, heartbeat, hello, telemetry, ack, welcome]
}

fn frame() -> impl Strategy<Value = Frame> {
    (any::<u64>(), 0..=SEQUENCE_MAX, message()).prop_map(|(session, sequence, message)| Frame {
        session,
        sequence,
        message,
    })
}

/// A shared key, or none (the all-zero key).
fn signer() -> impl Strategy<Value = Signer> {
    prop_oneof![Just(Signer::unauthenticated()), any::<[u8; 32]>().prop_map(|k| Signer::new(&Key::from_bytes(k)))]
}

fn bytes(frame: &Frame, signer: &Signer) -> Vec<u8> {
    let mut out = Vec::new();
    encode(frame, signer, &mut out);
    out
}

/// A frame signed by `signer` over whatever `edit` made of its header and
/// payload, with their CRC: what a peer with the key could send.
fn resign(mut raw: Vec<u8>, signer: &Signer, edit: impl FnOnce(&mut Vec<u8>)) -> Vec<u8> {
    raw.truncate(raw.len() - 4 - TAG);
    edit(&mut raw);
    let crc = CRC.checksum(&raw);
    raw.extend_from_slice(&crc.to_le_bytes());
    let tag = signer.tag(&raw);
    raw.extend_from_slice(&tag);
    raw
}

proptest! {
    #[test]
    fn every_message_round_trips(frame in frame(), signer in signer()) {
        let raw = bytes(&frame, &signer);
        prop_assert_eq!(Message::frame_size(frame.message.kind()), Some(raw.len()));
        prop_assert_eq!(decode(&raw, &signer), Ok(frame.clone()));
        let mut serial = Vec::new();
        encode_serial(&frame, &signer, &mut serial);
        prop_assert_eq!(serial.iter().filter(|&&b| b == 0).count(), 1, "COBS leaves one zero, the delimiter");
        let mut got = Vec::new();
        SerialDecoder::new().push(&serial, &signer, |f| got.push(f));
        prop_assert_eq!(got, vec![Ok(frame)]);
    }

    #[test]
    fn a_flipped_bit_is_always_caught(frame in frame(), signer in signer(), at in any::<prop::sample::Index>(), bit in 0u8..8) {
        let mut raw = bytes(&frame, &signer);
        let i = at.index(raw.len());
        raw[i] ^= 1 << bit;
        prop_assert!(decode(&raw, &signer).is_err(), "flipping bit {} of byte {} went unnoticed", bit, i);
    }

    #[test]
    fn a_frame_signed_with_another_key_is_refused(frame in frame(), a in any::<[u8; 32]>(), b in any::<[u8; 32]>()) {
        prop_assume!(a != b);
        let (a, b) = (Signer::new(&Key::from_bytes(a)), Signer::new(&Key::from_bytes(b)));
        prop_assert_eq!(decode(&bytes(&frame, &a), &b), Err(FrameError::BadSignature));
        prop_assert_eq!(decode(&bytes(&frame, &Signer::unauthenticated()), &a), Err(FrameError::BadSignature));
    }

    #[test]
    fn cut_short_or_extended_frames_are_refused(frame in frame(), cut in any::<prop::sample::Index>(), extra in prop::collection::vec(any::<u8>(), 1..16)) {
        let signer = Signer::unauthenticated();
        let raw = bytes(&frame, &signer);
        let short = &raw[..cut.index(raw.len())];
        prop_assert!(decode(short, &signer).is_err());
        let mut long = raw.clone();
        long.extend_from_slice(&extra);
        prop_assert_eq!(decode(&long, &signer), Err(FrameError::BadLength));
    }

    #[test]
    fn random_bytes_never_panic(noise in prop::collection::vec(any::<u8>(), 0..2000)) {
        let signer = Signer::unauthenticated();
        let _ = decode(&noise, &signer);
        let mut decoder = SerialDecoder::new();
        decoder.push(&noise, &signer, |f| { let _ = f; });
    }

    #[test]
    fn a_serial_stream_survives_any_split_and_noise(
        frames in prop::collection::vec(frame(), 1..6),
        cuts in prop::collection::vec(any::<prop::sample::Index>(), 0..8),
        noise in prop::collection::vec(1u8..=255, 0..40),
    ) {
        // Noise, a delimiter, then the frames back to back: the noise costs at
        // most one refused frame, and every frame after it arrives intact.
        let signer = Signer::new(&Key::from_bytes([7; 32]));
        let mut stream = noise.clone();
        stream.push(0);
        for f in &frames {
            encode_serial(f, &signer, &mut stream);
        }
        let mut points: Vec<usize> = cuts.iter().map(|c| c.index(stream.len())).collect();
        points.sort();
        let mut decoder = SerialDecoder::new();
        let mut good = Vec::new();
        let mut bad = 0;
        let mut start = 0;
        for end in points.into_iter().chain([stream.len()]) {
            decoder.push(&stream[start..end], &signer, |f| match f { Ok(f) => good.push(f), Err(_) => bad += 1 });
            start = end;
        }
        prop_assert_eq!(good, frames);
        prop_assert!(bad <= usize::from(!noise.is_empty()));
    }
}

#[test]
fn every_refusal_has_its_own_reason() {
    let signer = Signer::new(&Key::from_bytes([0x42; 32]));
    let frame = Frame { session: 9, sequence: 7, message: Message::Heartbeat { time_us: 42 } };
    let raw = bytes(&frame, &signer);
    assert_eq!(raw.len(), OVERHEAD + 8);
    let decode = |bytes: &[u8]| decode(bytes, &signer);
    assert_eq!(decode(&[]), Err(FrameError::Truncated));
    assert_eq!(decode(&raw[..OVERHEAD - 1]), Err(FrameError::Truncated));
    // Version 1's heartbeat is 22 bytes, setpoint 102: both told apart, whatever their length.
    assert_eq!(version_1(0x03, 1, &[0; 8]).len(), 22);
    assert_eq!(decode(&version_1(0x03, 1, &[0; 8])), Err(FrameError::Version1));
    assert_eq!(decode(&version_1(0x01, 5, &[0; 88])), Err(FrameError::Version1));
    assert_eq!(decode(&resign(raw.clone(), &signer, |r| r[0] = 0x55)), Err(FrameError::BadMagic));
    assert_eq!(decode(&resign(raw.clone(), &signer, |r| r[1] = 3)), Err(FrameError::BadVersion));
    assert_eq!(decode(&resign(raw.clone(), &signer, |r| r[18] = 9)), Err(FrameError::BadLength));
    let mut bad_crc = raw.clone();
    bad_crc[OVERHEAD + 8 - TAG - 1] ^= 0xFF;
    assert_eq!(decode(&bad_crc), Err(FrameError::BadCrc));
    // The CRC made good again, but not the signature: only the key could.
    let altered = resign(raw.clone(), &Signer::unauthenticated(), |r| r[20] ^= 1);
    assert_eq!(decode(&altered), Err(FrameError::BadSignature));
    let mut bad_tag = raw.clone();
    let last = bad_tag.len() - 1;
    bad_tag[last] ^= 0x80;
    assert_eq!(decode(&bad_tag), Err(FrameError::BadSignature));
    assert_eq!(decode(&resign(raw.clone(), &signer, |r| r[2] = 0x7F)), Err(FrameError::UnknownType));
    // A heartbeat's length with a command's type.
    assert_eq!(decode(&resign(raw.clone(), &signer, |r| r[2] = 0x02)), Err(FrameError::BadPayloadLength));
    // A command code the protocol does not define decodes: the pack refuses it
    // with an acknowledgement (result 1), which it could not do for a dropped frame.
    let command = bytes(&Frame { session: 9, sequence: 1, message: Message::command(Command::Enable, 0) }, &signer);
    assert_eq!(
        decode(&resign(command, &signer, |r| r[20] = 99)).map(|f| f.message),
        Ok(Message::Command { code: 99, argument: 0 })
    );
    // A pack state, a motor state and an acknowledgement result the protocol does not define.
    let telemetry = Frame {
        session: 9,
        sequence: 1,
        message: Message::Telemetry(Box::new(Telemetry {
            time_us: 0,
            last_setpoint: 0,
            state: PackState::Idle,
            flags: 0,
            spindle_rpm: 0,
            refused: 0,
            motors: [MotorReport::default(); MOTORS],
        })),
    };
    let telemetry = bytes(&telemetry, &signer);
    assert_eq!(decode(&resign(telemetry.clone(), &signer, |r| r[20 + 16] = 4)), Err(FrameError::BadValue));
    assert_eq!(decode(&resign(telemetry, &signer, |r| r[20 + 24 + 12] = 5)), Err(FrameError::BadValue));
    let ack =
        Frame { session: 9, sequence: 2, message: Message::Ack { sequence: 1, command: 1, reply: Reply::Accepted } };
    assert_eq!(decode(&resign(bytes(&ack, &signer), &signer, |r| r[20 + 9] = 7)), Err(FrameError::BadValue));
}

#[test]
fn sequences_are_48_bits_and_sessions_64_on_the_wire() {
    let signer = Signer::unauthenticated();
    let frame = Frame {
        session: u64::MAX,
        sequence: SEQUENCE_MAX,
        message: Message::Ack { sequence: SEQUENCE_MAX, command: 6, reply: Reply::ArgumentOutOfRange },
    };
    let raw = bytes(&frame, &signer);
    assert_eq!(&raw[4..12], &[0xFF; 8]);
    assert_eq!(&raw[12..18], &[0xFF; 6]);
    assert_eq!(decode(&raw, &signer), Ok(frame));
}

#[test]
fn serial_frames_split_across_reads_and_two_in_one_read() {
    let signer = Signer::new(&Key::from_bytes([1; 32]));
    let a = Frame { session: 3, sequence: 1, message: Message::Heartbeat { time_us: 1 } };
    let b = Frame { session: 3, sequence: 2, message: Message::command(Command::QuickStop, 0) };
    let mut stream = Vec::new();
    encode_serial(&a, &signer, &mut stream);
    encode_serial(&b, &signer, &mut stream);
    let mut decoder = SerialDecoder::new();
    let mut got = Vec::new();
    // Byte by byte.
    for byte in &stream {
        decoder.push(std::slice::from_ref(byte), &signer, |f| got.push(f));
    }
    // Both in one read.
    decoder.push(&stream, &signer, |f| got.push(f));
    assert_eq!(got, vec![Ok(a.clone()), Ok(b.clone()), Ok(a), Ok(b)]);
}

#[test]
fn an_overlong_serial_frame_is_dropped_and_the_next_one_read() {
    let signer = Signer::unauthenticated();
    let good = Frame { session: 3, sequence: 3, message: Message::Heartbeat { time_us: 3 } };
    let mut stream = vec![0x41; 5000];
    stream.push(0);
    encode_serial(&good, &signer, &mut stream);
    let mut got = Vec::new();
    SerialDecoder::new().push(&stream, &signer, |f| got.push(f));
    assert_eq!(got, vec![Err(FrameError::FrameTooLong), Ok(good)]);
}

#[test]
fn the_longest_frame_fits_the_serial_limit() {
    // Telemetry, the longest frame: 368 bytes, one COBS overhead byte per
    // started 254, and the delimiter.
    let signer = Signer::unauthenticated();
    let telemetry = Frame {
        session: 1,
        sequence: 1,
        message: Message::Telemetry(Box::new(Telemetry {
            time_us: 1,
            last_setpoint: 1,
            state: PackState::Armed,
            flags: 0,
            spindle_rpm: 1,
            refused: 1,
            motors: [MotorReport { position: 1, velocity: 1, ..MotorReport::default() }; MOTORS],
        })),
    };
    let mut stream = Vec::new();
    encode_serial(&telemetry, &signer, &mut stream);
    assert!(stream.len() <= 368 + 2 + 1, "{} bytes", stream.len());
    let mut got = Vec::new();
    SerialDecoder::new().push(&stream, &signer, |f| got.push(f));
    assert_eq!(got, vec![Ok(telemetry)]);
}
