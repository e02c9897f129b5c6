//! Version 1 frames, laid out by hand from version 1's document, for the
//! tests that check they are refused (shared by `tests/codec.rs` and
//! `tests/auth.rs`, which include it by path).

use tendon::link::protocol::CRC;

/// Magic, version 1, type, reserved, u32 sequence, u16 payload length,
/// payload, and the CRC-32 over all of it: 14 bytes around the payload, no
/// session, no signature.
pub fn version_1(kind: u8, sequence: u32, payload: &[u8]) -> Vec<u8> {
    let mut raw = vec![0x54, 1, kind, 0];
    raw.extend_from_slice(&sequence.to_le_bytes());
    raw.extend_from_slice(&(payload.len() as u16).to_le_bytes());
    raw.extend_from_slice(payload);
    let crc = CRC.checksum(&raw);
    raw.extend_from_slice(&crc.to_le_bytes());
    raw
}
