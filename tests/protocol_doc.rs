//! docs/protocol.md is a contract for people who never read this code: its
//! worked examples are checked here byte for byte. Each example's frame is
//! built from the values the document states in words (repeated below), and
//! must encode to the document's bytes; the document's bytes must decode to
//! it; and the signature is recomputed with the `hmac` crate directly, as a
//! firmware author would, from the document's key.

use hmac::{Hmac, Mac};
use sha2::Sha256;
use tendon::link::auth::{Key, Signer};
use tendon::link::framing::encode_serial;
use tendon::link::limits::Limits;
use tendon::link::protocol::{
    CRC, Command, Frame, MOTION_ENABLED, MOTORS, Message, MotorReport, MotorState, PackState, Reply, Setpoint,
    Telemetry, decode, encode,
};
use tendon::profile::Profile;

const DOC: &str = include_str!("../docs/protocol.md");

/// The document's example key: bytes 0x00, 0x01, ... 0x1f.
fn raw_key() -> [u8; 32] {
    std::array::from_fn(|i| i as u8)
}

fn key() -> Key {
    Key::from_bytes(raw_key())
}

const SESSION: u64 = 0x0123_4567_89AB_CDEF;

/// The examples, as the document describes them in words.
fn examples() -> Vec<(&'static str, Frame)> {
    let mut positions = [0i32; MOTORS];
    positions[0] = 1000;
    positions[1] = -1000;
    positions[18] = 2048;
    let setpoint = Setpoint { time_us: 1_500_000, positions, spindle_rpm: 9000, flags: MOTION_ENABLED };
    // A hold from a console whose E-STOP is latched: flag bit 1 alone.
    let latched =
        Setpoint { time_us: 1_700_000, positions, spindle_rpm: 0, flags: tendon::link::protocol::ESTOP_LATCHED };
    let mut motors =
        [MotorReport { state: MotorState::Enabled, temperature_decidegrees: 251, ..Default::default() }; MOTORS];
    motors[0] = MotorReport {
        position: 998,
        velocity: 5000,
        current_ma: 120,
        temperature_decidegrees: 312,
        state: MotorState::Enabled,
        errors: 0,
    };
    motors[4].errors = tendon::link::protocol::errors::SETPOINT_OUT_OF_RANGE;
    let telemetry = Telemetry {
        time_us: 2_000_000,
        last_setpoint: 41,
        state: PackState::Armed,
        flags: 0,
        spindle_rpm: 8950,
        refused: 3,
        motors,
    };
    let limits = Limits::from_profile(&Profile::builtin().expect("valid")).digest();
    vec![
        ("hello", Frame { session: 0, sequence: 0, message: Message::Hello { nonce: 0x0F1E_2D3C_4B5A_6978 } }),
        (
            "welcome",
            Frame { session: SESSION, sequence: 1, message: Message::Welcome { nonce: 0x0F1E_2D3C_4B5A_6978, limits } },
        ),
        ("setpoint", Frame { session: SESSION, sequence: 42, message: Message::Setpoint(setpoint) }),
        ("command", Frame { session: SESSION, sequence: 43, message: Message::command(Command::Enable, 0) }),
        ("heartbeat", Frame { session: SESSION, sequence: 44, message: Message::Heartbeat { time_us: 1_600_000 } }),
        ("telemetry", Frame { session: SESSION, sequence: 1000, message: Message::Telemetry(Box::new(telemetry)) }),
        (
            "ack",
            Frame {
                session: SESSION,
                sequence: 1001,
                message: Message::Ack { sequence: 43, command: Command::Enable as u8, reply: Reply::Accepted },
            },
        ),
        ("estop-setpoint", Frame { session: SESSION, sequence: 45, message: Message::Setpoint(latched) }),
        ("reset-stop", Frame { session: SESSION, sequence: 46, message: Message::command(Command::ResetStop, 0) }),
        (
            "refused-ack",
            Frame {
                session: SESSION,
                sequence: 1002,
                message: Message::Ack { sequence: 47, command: Command::Enable as u8, reply: Reply::StopLatched },
            },
        ),
    ]
}

/// The message table of docs/protocol.md: each example's type and payload bytes.
const DOCUMENTED_TYPES: [(&str, u8, u64); 10] = [
    ("setpoint", 0x01, 88),
    ("command", 0x02, 4),
    ("heartbeat", 0x03, 8),
    ("hello", 0x04, 8),
    ("telemetry", 0x10, 328),
    ("ack", 0x11, 12),
    ("welcome", 0x12, 16),
    ("estop-setpoint", 0x01, 88),
    ("reset-stop", 0x02, 4),
    ("refused-ack", 0x11, 12),
];

fn hex(bytes: &[u8]) -> String {
    bytes
        .chunks(16)
        .map(|row| row.iter().map(|b| format!("{b:02x}")).collect::<Vec<_>>().join(" "))
        .collect::<Vec<_>>()
        .join("\n")
}

/// The bytes of the document's example `name`: the ```text block after the
/// line `<!-- example NAME -->`.
fn documented(name: &str) -> Option<Vec<u8>> {
    let marker = format!("<!-- example {name} -->");
    let after = &DOC[DOC.find(&marker)? + marker.len()..];
    let block = &after[after.find("```text")? + 7..];
    let block = &block[..block.find("```")?];
    block.split_whitespace().map(|h| u8::from_str_radix(h, 16).ok()).collect()
}

#[test]
fn every_example_in_the_document_is_byte_exact() {
    let signer = Signer::new(&key());
    let mut missing = Vec::new();
    for (name, frame) in examples() {
        let mut bytes = Vec::new();
        encode(&frame, &signer, &mut bytes);
        if std::env::var_os("TENDON_PRINT_EXAMPLES").is_some() {
            println!("<!-- example {name} -->\n```text\n{}\n```\n", hex(&bytes));
        }
        let Some(doc) = documented(name) else {
            missing.push(name);
            continue;
        };
        // The header read at the document's offsets, not by the decoder: magic,
        // version, type, session (4..12), sequence (12..18, 48 bits), payload
        // length (18..20) as the message table gives it, 40 bytes around it.
        let (kind, payload) =
            DOCUMENTED_TYPES.iter().find(|(n, _, _)| *n == name).map(|&(_, k, p)| (k, p)).expect("a type");
        assert_eq!(doc[..3], [0x54, 2, kind], "example {name}: magic, version, type");
        let le = |range: std::ops::Range<usize>| doc[range].iter().rev().fold(0u64, |v, &b| v << 8 | u64::from(b));
        assert_eq!((le(4..12), le(12..18)), (frame.session, frame.sequence), "example {name}: session, sequence");
        assert_eq!((le(18..20), doc.len()), (payload, 40 + payload as usize), "example {name}: length");
        assert_eq!(hex(&doc), hex(&bytes), "example {name}: the document's bytes differ from the encoder's");
        assert_eq!(decode(&doc, &signer), Ok(frame), "example {name} decodes to what the document says");
        // The CRC and the signature, recomputed from the document's rules alone.
        let n = doc.len();
        assert_eq!(CRC.checksum(&doc[..n - 20]).to_le_bytes(), doc[n - 20..n - 16], "example {name}: CRC");
        let mut mac = <Hmac<Sha256> as Mac>::new_from_slice(&raw_key()).expect("any key length");
        mac.update(&doc[..n - 16]);
        assert_eq!(mac.finalize().into_bytes()[..16], doc[n - 16..], "example {name}: signature");
    }
    assert!(missing.is_empty(), "examples missing from docs/protocol.md: {missing:?}");
}

#[test]
fn the_serial_example_is_the_command_cobs_encoded() {
    let signer = Signer::new(&key());
    let (_, command) = examples().into_iter().find(|(n, _)| *n == "command").expect("a command example");
    let mut bytes = Vec::new();
    encode_serial(&command, &signer, &mut bytes);
    if std::env::var_os("TENDON_PRINT_EXAMPLES").is_some() {
        println!("<!-- example serial-command -->\n```text\n{}\n```\n", hex(&bytes));
    }
    assert_eq!(documented("serial-command").map(|d| hex(&d)), Some(hex(&bytes)));
}
