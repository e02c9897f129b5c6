//! The wire protocol: every message round-trips, and nothing a broken or hostile
//! peer can send panics a reader or passes for a valid frame.

use proptest::prelude::*;
use tendon::link::framing::{SerialDecoder, encode_serial};
use tendon::link::protocol::{
    CRC, Command, Frame, FrameError, MOTORS, Message, MotorReport, MotorState, PackState, Reply, Setpoint, Telemetry,
    decode, encode, errors,
};
use tendon::link::sequence::SequenceFilter;

fn motor_state() -> impl Strategy<Value = MotorState> {
    prop::sample::select(vec![
        MotorState::Disabled,
        MotorState::Ready,
        MotorState::Enabled,
        MotorState::QuickStop,
        MotorState::Fault,
    ])
}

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
        any::<u32>(),
        prop::sample::select(vec![PackState::Idle, PackState::Armed, PackState::Stopping, PackState::Fault]),
        any::<u16>(),
        prop::collection::vec(report, MOTORS),
    )
        .prop_map(|(time_us, last_setpoint, state, spindle_rpm, motors)| {
            let motors: [MotorReport; MOTORS] = std::array::from_fn(|i| motors[i]);
            Message::Telemetry(Box::new(Telemetry { time_us, last_setpoint, state, spindle_rpm, motors }))
        });
    let ack = (
        any::<u32>(),
        any::<u8>(),
        prop::sample::select(vec![
            Reply::Accepted,
            Reply::UnknownCommand,
            Reply::NotInThisState,
            Reply::FaultCausePresent,
            Reply::ArgumentOutOfRange,
        ]),
    )
        .prop_map(|(sequence, command, reply)| Message::Ack { sequence, command, reply });
    prop_oneof![setpoint, command, heartbeat, telemetry, ack]
}

fn frame() -> impl Strategy<Value = Frame> {
    (any::<u32>(), message()).prop_map(|(sequence, message)| Frame { sequence, message })
}

fn bytes(frame: &Frame) -> Vec<u8> {
    let mut out = Vec::new();
    encode(frame, &mut out);
    out
}

/// A frame with a valid CRC over whatever `edit` made of the body.
fn recrc(mut raw: Vec<u8>, edit: impl FnOnce(&mut Vec<u8>)) -> Vec<u8> {
    raw.truncate(raw.len() - 4);
    edit(&mut raw);
    let crc = CRC.checksum(&raw);
    raw.extend_from_slice(&crc.to_le_bytes());
    raw
}

proptest! {
    #[test]
    fn every_message_round_trips(frame in frame()) {
        prop_assert_eq!(decode(&bytes(&frame)), Ok(frame.clone()));
        let mut serial = Vec::new();
        encode_serial(&frame, &mut serial);
        prop_assert_eq!(serial.iter().filter(|&&b| b == 0).count(), 1, "COBS leaves one zero, the delimiter");
        let mut got = Vec::new();
        SerialDecoder::new().push(&serial, |f| got.push(f));
        prop_assert_eq!(got, vec![Ok(frame)]);
    }

    #[test]
    fn a_flipped_byte_is_always_caught(frame in frame(), at in any::<prop::sample::Index>(), bit in 0u8..8) {
        let mut raw = bytes(&frame);
        let i = at.index(raw.len());
        raw[i] ^= 1 << bit;
        prop_assert!(decode(&raw).is_err(), "flipping bit {} of byte {} went unnoticed", bit, i);
    }

    #[test]
    fn cut_short_or_extended_frames_are_refused(frame in frame(), cut in any::<prop::sample::Index>(), extra in prop::collection::vec(any::<u8>(), 1..16)) {
        let raw = bytes(&frame);
        let short = &raw[..cut.index(raw.len())];
        prop_assert!(decode(short).is_err());
        let mut long = raw.clone();
        long.extend_from_slice(&extra);
        prop_assert_eq!(decode(&long), Err(FrameError::BadLength));
    }

    #[test]
    fn random_bytes_never_panic(noise in prop::collection::vec(any::<u8>(), 0..2000)) {
        let _ = decode(&noise);
        let mut decoder = SerialDecoder::new();
        decoder.push(&noise, |f| { let _ = f; });
    }

    #[test]
    fn a_serial_stream_survives_any_split_and_noise(
        frames in prop::collection::vec(frame(), 1..6),
        cuts in prop::collection::vec(any::<prop::sample::Index>(), 0..8),
        noise in prop::collection::vec(1u8..=255, 0..40),
    ) {
        // Noise, a delimiter, then the frames back to back: the noise costs at
        // most one refused frame, and every frame after it arrives intact.
        let mut stream = noise.clone();
        stream.push(0);
        for f in &frames {
            encode_serial(f, &mut stream);
        }
        let mut points: Vec<usize> = cuts.iter().map(|c| c.index(stream.len())).collect();
        points.sort();
        let mut decoder = SerialDecoder::new();
        let mut good = Vec::new();
        let mut bad = 0;
        let mut start = 0;
        for end in points.into_iter().chain([stream.len()]) {
            decoder.push(&stream[start..end], |f| match f { Ok(f) => good.push(f), Err(_) => bad += 1 });
            start = end;
        }
        prop_assert_eq!(good, frames);
        prop_assert!(bad <= usize::from(!noise.is_empty()));
    }
}

#[test]
fn every_refusal_has_its_own_reason() {
    let frame = Frame { sequence: 7, message: Message::Heartbeat { time_us: 42 } };
    let raw = bytes(&frame);
    assert_eq!(decode(&[]), Err(FrameError::Truncated));
    assert_eq!(decode(&raw[..13]), Err(FrameError::Truncated));
    assert_eq!(decode(&recrc(raw.clone(), |r| r[0] = 0x55)), Err(FrameError::BadMagic));
    assert_eq!(decode(&recrc(raw.clone(), |r| r[1] = 2)), Err(FrameError::BadVersion));
    assert_eq!(decode(&recrc(raw.clone(), |r| r[8] = 9)), Err(FrameError::BadLength));
    let mut bad_crc = raw.clone();
    let last = bad_crc.len() - 1;
    bad_crc[last] ^= 0xFF;
    assert_eq!(decode(&bad_crc), Err(FrameError::BadCrc));
    assert_eq!(decode(&recrc(raw.clone(), |r| r[2] = 0x7F)), Err(FrameError::UnknownType));
    // A heartbeat's length with a command's type.
    assert_eq!(decode(&recrc(raw.clone(), |r| r[2] = 0x02)), Err(FrameError::BadPayloadLength));
    // A command code the protocol does not define decodes: the pack refuses it
    // with an acknowledgement (result 1), which it could not do for a dropped frame.
    let command = bytes(&Frame { sequence: 1, message: Message::command(Command::Enable, 0) });
    assert_eq!(
        decode(&recrc(command, |r| r[10] = 99)).map(|f| f.message),
        Ok(Message::Command { code: 99, argument: 0 })
    );
    // A motor state the protocol does not define.
    let telemetry = Frame {
        sequence: 1,
        message: Message::Telemetry(Box::new(Telemetry {
            time_us: 0,
            last_setpoint: 0,
            state: PackState::Idle,
            spindle_rpm: 0,
            motors: [MotorReport::default(); MOTORS],
        })),
    };
    assert_eq!(decode(&recrc(bytes(&telemetry), |r| r[10 + 16 + 12] = 9)), Err(FrameError::BadValue));
}

#[test]
fn serial_frames_split_across_reads_and_two_in_one_read() {
    let a = Frame { sequence: 1, message: Message::Heartbeat { time_us: 1 } };
    let b = Frame { sequence: 2, message: Message::command(Command::QuickStop, 0) };
    let mut stream = Vec::new();
    encode_serial(&a, &mut stream);
    encode_serial(&b, &mut stream);
    let mut decoder = SerialDecoder::new();
    let mut got = Vec::new();
    // Byte by byte.
    for byte in &stream {
        decoder.push(std::slice::from_ref(byte), |f| got.push(f));
    }
    // Both in one read.
    decoder.push(&stream, |f| got.push(f));
    assert_eq!(got, vec![Ok(a.clone()), Ok(b.clone()), Ok(a), Ok(b)]);
}

#[test]
fn an_overlong_serial_frame_is_dropped_and_the_next_one_read() {
    let good = Frame { sequence: 3, message: Message::Heartbeat { time_us: 3 } };
    let mut stream = vec![0x41; 5000];
    stream.push(0);
    encode_serial(&good, &mut stream);
    let mut got = Vec::new();
    SerialDecoder::new().push(&stream, |f| got.push(f));
    assert_eq!(got, vec![Err(FrameError::FrameTooLong), Ok(good)]);
}

#[test]
fn replayed_frames_are_refused_by_sequence() {
    let mut filter = SequenceFilter::default();
    let taken: Vec<bool> = [5u32, 6, 6, 4, 7, u32::MAX].into_iter().map(|s| filter.accept(s)).collect();
    assert_eq!(taken, [true, true, false, false, true, false]);
}
