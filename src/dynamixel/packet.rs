//! DYNAMIXEL Protocol 2.0 packets as they are on the wire: the header
//! `FF FF FD 00`, the packet id, a little-endian length, the instruction, its
//! parameters and a CRC-16 (polynomial 0x8005, no reflection: CRC-16/UMTS).
//! Wherever `FF FF FD` would appear from the instruction on, a `FD` is stuffed
//! after it, so that it is never taken for a header; the length and the CRC
//! count the stuffed bytes. A status packet is instruction 0x55 with an error
//! byte before its parameters.
//!
//! Pure and both ways: the simulated servos read instruction packets and write
//! status packets with it, and the tests check both against the manual's bytes.

use crc::{CRC_16_UMTS, Crc};

pub const HEADER: [u8; 4] = [0xFF, 0xFF, 0xFD, 0x00];
/// The id every servo answers to (and none replies to, but for ping and the
/// sync and bulk reads, which name their servos).
pub const BROADCAST: u8 = 0xFE;
/// Header, id, length, instruction and CRC: the bytes of a packet with no parameters.
pub const OVERHEAD: usize = 10;

/// The instructions this project sends or answers.
pub mod instruction {
    pub const PING: u8 = 0x01;
    pub const READ: u8 = 0x02;
    pub const WRITE: u8 = 0x03;
    pub const REBOOT: u8 = 0x08;
    pub const STATUS: u8 = 0x55;
    pub const SYNC_READ: u8 = 0x82;
    pub const SYNC_WRITE: u8 = 0x83;
    pub const FAST_SYNC_READ: u8 = 0x8A;
}

const CRC: Crc<u16> = Crc::<u16>::new(&CRC_16_UMTS);

/// A packet, its parameters as meant (unstuffed).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Packet {
    pub id: u8,
    pub instruction: u8,
    pub params: Vec<u8>,
}

impl Packet {
    pub fn new(id: u8, instruction: u8, params: Vec<u8>) -> Packet {
        Packet { id, instruction, params }
    }

    /// A status packet: `error` (0 for none, bit 7 the hardware alert), then `params`.
    pub fn status(id: u8, error: u8, params: &[u8]) -> Packet {
        let mut all = Vec::with_capacity(params.len() + 1);
        all.push(error);
        all.extend_from_slice(params);
        Packet { id, instruction: instruction::STATUS, params: all }
    }

    /// The bytes on the wire, stuffed, with length and CRC.
    pub fn encode(&self) -> Vec<u8> {
        let mut body = Vec::with_capacity(self.params.len() + 1);
        body.push(self.instruction);
        body.extend_from_slice(&self.params);
        let body = stuff(&body);
        // Length counts the instruction, the (stuffed) parameters and the CRC:
        // a few hundred bytes at most for twenty servos, far inside a u16.
        let length = body.len() + 2;
        let mut out = Vec::with_capacity(length + 7);
        out.extend_from_slice(&HEADER);
        out.push(self.id);
        out.extend_from_slice(&(length as u16).to_le_bytes());
        out.extend_from_slice(&body);
        let crc = CRC.checksum(&out);
        out.extend_from_slice(&crc.to_le_bytes());
        out
    }
}

/// `FF FF FD` becomes `FF FF FD FD`, wherever it would start.
pub fn stuff(bytes: &[u8]) -> Vec<u8> {
    let mut out = Vec::with_capacity(bytes.len() + bytes.len() / 3);
    for &b in bytes {
        out.push(b);
        if out.ends_with(&[0xFF, 0xFF, 0xFD]) {
            out.push(0xFD);
        }
    }
    out
}

/// The other way: the `FD` after each `FF FF FD` goes.
pub fn unstuff(bytes: &[u8]) -> Vec<u8> {
    let mut out = Vec::with_capacity(bytes.len());
    let mut i = 0;
    while i < bytes.len() {
        out.push(bytes[i]);
        if out.ends_with(&[0xFF, 0xFF, 0xFD]) && bytes.get(i + 1) == Some(&0xFD) {
            i += 1;
        }
        i += 1;
    }
    out
}

/// Why bytes read were not a packet.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum DecodeError {
    #[error("a packet's CRC does not match its bytes (line noise, or two devices answering at once)")]
    BadCrc,
    #[error("a packet's length field is {0}, shorter than an instruction and a CRC")]
    BadLength(u16),
}

/// Reads packets out of a byte stream that may split them anywhere, skip
/// noise before a header, or hold several at once.
#[derive(Debug, Default)]
pub struct Decoder {
    buf: Vec<u8>,
}

/// The longest packet taken, bytes: a length beyond it is noise, not a packet
/// to wait for.
const LONGEST: usize = 4096;

impl Decoder {
    /// Take `bytes`; every whole packet (or why a framed one was bad) comes out, in order.
    pub fn push(&mut self, bytes: &[u8]) -> Vec<Result<Packet, DecodeError>> {
        self.buf.extend_from_slice(bytes);
        let mut out = Vec::new();
        loop {
            let Some(start) = self.buf.windows(4).position(|w| w == HEADER) else {
                // Keep a tail that may be the start of a header.
                let keep = self.buf.len().min(3);
                self.buf.drain(..self.buf.len() - keep);
                return out;
            };
            self.buf.drain(..start);
            if self.buf.len() < 7 {
                return out;
            }
            let length = u16::from_le_bytes([self.buf[5], self.buf[6]]);
            if length < 3 || usize::from(length) + 7 > LONGEST {
                // Not a packet: look for the next header after this one.
                self.buf.drain(..1);
                if length < 3 {
                    out.push(Err(DecodeError::BadLength(length)));
                }
                continue;
            }
            let total = usize::from(length) + 7;
            if self.buf.len() < total {
                return out;
            }
            let packet: Vec<u8> = self.buf.drain(..total).collect();
            let (framed, crc) = packet.split_at(total - 2);
            if CRC.checksum(framed).to_le_bytes() != [crc[0], crc[1]] {
                out.push(Err(DecodeError::BadCrc));
                continue;
            }
            let body = unstuff(&framed[7..]);
            let Some((&instruction, params)) = body.split_first() else {
                out.push(Err(DecodeError::BadLength(length)));
                continue;
            };
            out.push(Ok(Packet { id: framed[4], instruction, params: params.to_vec() }));
        }
    }
}

/// One servo's part of a Fast Sync Read answer: its error byte, its id and
/// its data, in that order on the wire, then a CRC.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Slot {
    pub error: u8,
    pub id: u8,
    pub data: Vec<u8>,
}

/// Fast Sync Read (0x8A): the request is a sync read's (address, length, the
/// ids); the answer is ONE status packet, id 0xFE, instruction 0x55, that the
/// servos build in turn. The first servo sends the header, the length of the
/// whole packet (`1 + N (L + 4)`: the instruction and N slots) and its slot;
/// each slot is `[error, id, data (L), crc_l, crc_h]`, the first slot's error
/// byte being the packet's error field, and each slot's CRC is the CRC-16 of
/// every byte from the header to the end of its data: the last slot's CRC is
/// the packet's. `8 + N (L + 4)` bytes in all. The answer is not byte-stuffed.
///
/// Source: the ROBOTIS e-manual, Protocol 2.0, "Fast Sync Read (0x8A)" (a
/// newer docs/en/dxl/protocol2.md of ROBOTIS-GIT/emanual than the one without
/// the section): its table of parameters, its notes ("CRC values are used for
/// internal calculation in DYNAMIXEL ... check CRC only at the end"; "Fast
/// Sync Read Status Packet does not perform Byte Stuffing"), and its example
/// of ids 3, 7, 4 (checked below byte for byte, the slot CRCs included). The
/// master side agrees: ROBOTIS DynamixelSDK `GroupFastSyncRead::rxPacket`
/// (error at 8, id at 9, data at 10, a stride of L + 4, the stuffing not
/// removed) and Dynamixel2Arduino `fast_parse_dxl2_0_packet` (one CRC over
/// the whole packet, the slots' CRCs skipped).
///
/// The parts each servo puts on the wire, in order, for `listed` servos named
/// in the request (the length field counts them all) of which `slots` answer.
pub fn fast_status_parts(listed: usize, length: usize, slots: &[Slot]) -> Vec<Vec<u8>> {
    // At most 253 servos of at most a few hundred bytes: inside a u16.
    let total = 1 + listed * (length + 4);
    let mut wire = Vec::with_capacity(total + 7);
    wire.extend_from_slice(&HEADER);
    wire.push(BROADCAST);
    wire.extend_from_slice(&(total as u16).to_le_bytes());
    wire.push(instruction::STATUS);
    let mut parts = Vec::with_capacity(slots.len());
    let mut start = 0;
    for slot in slots {
        wire.push(slot.error);
        wire.push(slot.id);
        wire.extend_from_slice(&slot.data);
        let crc = CRC.checksum(&wire);
        wire.extend_from_slice(&crc.to_le_bytes());
        parts.push(wire[start..].to_vec());
        start = wire.len();
    }
    parts
}

/// Why bytes read were not the Fast Sync Read answer asked for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum FastReadError {
    #[error("the answer has {got} bytes, {expected} expected (a servo did not answer its turn)")]
    Length { expected: usize, got: usize },
    #[error("the answer does not start with a status header for id 0xFE")]
    Header,
    #[error("slot {slot}'s CRC does not match the bytes before it")]
    BadCrc { slot: usize },
    #[error("slot {slot} holds id {got}, id {expected} expected")]
    WrongId { slot: usize, expected: u8, got: u8 },
}

/// The master's side: the slots of a Fast Sync Read answer `wire` (as it
/// came, not unstuffed) to a request naming `ids` for `length` bytes each,
/// every slot's CRC checked.
pub fn decode_fast_status(wire: &[u8], ids: &[u8], length: usize) -> Result<Vec<Slot>, FastReadError> {
    let expected = 8 + ids.len() * (length + 4);
    if wire.len() != expected {
        return Err(FastReadError::Length { expected, got: wire.len() });
    }
    let total = u16::from_le_bytes([wire[5], wire[6]]);
    if wire[..4] != HEADER
        || wire[4] != BROADCAST
        || wire[7] != instruction::STATUS
        || usize::from(total) + 7 != expected
    {
        return Err(FastReadError::Header);
    }
    let mut slots = Vec::with_capacity(ids.len());
    for (slot, &id) in ids.iter().enumerate() {
        let at = 8 + slot * (length + 4);
        let end = at + 2 + length;
        if CRC.checksum(&wire[..end]).to_le_bytes() != [wire[end], wire[end + 1]] {
            return Err(FastReadError::BadCrc { slot });
        }
        if wire[at + 1] != id {
            return Err(FastReadError::WrongId { slot, expected: id, got: wire[at + 1] });
        }
        slots.push(Slot { error: wire[at], id, data: wire[at + 2..end].to_vec() });
    }
    Ok(slots)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn hex(text: &str) -> Vec<u8> {
        text.split_whitespace().map(|b| u8::from_str_radix(b, 16).unwrap_or_else(|e| panic!("{b}: {e}"))).collect()
    }

    /// The examples of the ROBOTIS e-manual's Protocol 2.0 page, byte for byte.
    #[test]
    fn packets_are_the_manuals_bytes() {
        let cases = [
            (Packet::new(1, instruction::PING, vec![]), "FF FF FD 00 01 03 00 01 19 4E"),
            (Packet::status(1, 0, &[0x06, 0x04, 0x26]), "FF FF FD 00 01 07 00 55 00 06 04 26 65 5D"),
            (Packet::new(BROADCAST, instruction::PING, vec![]), "FF FF FD 00 FE 03 00 01 31 42"),
            (Packet::status(2, 0, &[0x06, 0x04, 0x26]), "FF FF FD 00 02 07 00 55 00 06 04 26 6F 6D"),
            // Read present position (132, 4 bytes) of id 1; it answers 166.
            (Packet::new(1, instruction::READ, vec![0x84, 0, 4, 0]), "FF FF FD 00 01 07 00 02 84 00 04 00 1D 15"),
            (Packet::status(1, 0, &[0xA6, 0, 0, 0]), "FF FF FD 00 01 08 00 55 00 A6 00 00 00 8C C0"),
            // Write 512 to goal position (116) of id 1, and its answer.
            (
                Packet::new(1, instruction::WRITE, vec![0x74, 0, 0, 2, 0, 0]),
                "FF FF FD 00 01 09 00 03 74 00 00 02 00 00 CA 89",
            ),
            (Packet::status(1, 0, &[]), "FF FF FD 00 01 04 00 55 00 A1 0C"),
            (Packet::new(1, instruction::REBOOT, vec![]), "FF FF FD 00 01 03 00 08 2F 4E"),
            // Sync read of present position from ids 1 and 2; id 2 answers 2079.
            (
                Packet::new(BROADCAST, instruction::SYNC_READ, vec![0x84, 0, 4, 0, 1, 2]),
                "FF FF FD 00 FE 09 00 82 84 00 04 00 01 02 CE FA",
            ),
            (Packet::status(2, 0, &[0x1F, 0x08, 0, 0]), "FF FF FD 00 02 08 00 55 00 1F 08 00 00 BA BE"),
            // Sync write of goal positions 150 and 170 to ids 1 and 2.
            (
                Packet::new(
                    BROADCAST,
                    instruction::SYNC_WRITE,
                    vec![0x74, 0, 4, 0, 1, 0x96, 0, 0, 0, 2, 0xAA, 0, 0, 0],
                ),
                "FF FF FD 00 FE 11 00 83 74 00 04 00 01 96 00 00 00 02 AA 00 00 00 82 87",
            ),
        ];
        for (packet, bytes) in cases {
            let wire = hex(bytes);
            assert_eq!(packet.encode(), wire, "{packet:?}");
            assert_eq!(Decoder::default().push(&wire), [Ok(packet.clone())], "{bytes}");
        }
    }

    /// The manual's Fast Sync Read example: present position of ids 3, 7 and 4
    /// (166, 2079, 1023), the request and each servo's part of the answer.
    #[test]
    fn fast_sync_read_is_the_manuals_bytes() {
        let request = Packet::new(BROADCAST, instruction::FAST_SYNC_READ, vec![0x84, 0, 4, 0, 3, 7, 4]);
        assert_eq!(request.encode(), hex("FF FF FD 00 FE 0A 00 8A 84 00 04 00 03 07 04 20 F2"));
        let slot = |id: u8, value: u32| Slot { error: 0, id, data: value.to_le_bytes().to_vec() };
        let slots = [slot(3, 166), slot(7, 2079), slot(4, 1023)];
        let parts = fast_status_parts(3, 4, &slots);
        assert_eq!(parts[0], hex("FF FF FD 00 FE 19 00 55 00 03 A6 00 00 00 84 08"));
        assert_eq!(parts[1], hex("00 07 1F 08 00 00 16 CA"));
        assert_eq!(parts[2], hex("00 04 FF 03 00 00 D1 9E"));
        let wire = parts.concat();
        assert_eq!(wire.len(), 8 + 3 * (4 + 4));
        assert_eq!(decode_fast_status(&wire, &[3, 7, 4], 4), Ok(slots.to_vec()));
        // It frames and checks as one status packet: the CRC is over it all,
        // and the last slot's CRC is the packet's (3 x 8 bytes less 2).
        let Ok(one) = &Decoder::default().push(&wire)[0] else { panic!("one packet") };
        assert_eq!((one.id, one.instruction, one.params.len()), (BROADCAST, instruction::STATUS, 22));
        // A servo that does not answer its turn leaves the packet short.
        let short = parts[..2].concat();
        assert_eq!(decode_fast_status(&short, &[3, 7, 4], 4), Err(FastReadError::Length { expected: 32, got: 24 }));
        let mut bad = wire.clone();
        bad[11] ^= 0x40;
        assert_eq!(decode_fast_status(&bad, &[3, 7, 4], 4), Err(FastReadError::BadCrc { slot: 0 }));
        assert_eq!(
            decode_fast_status(&wire, &[3, 8, 4], 4),
            Err(FastReadError::WrongId { slot: 1, expected: 8, got: 7 })
        );
    }

    #[test]
    fn a_fast_answer_is_not_stuffed() {
        // Data that holds FF FF FD goes out as it is, and comes back as it was.
        let slot = Slot { error: 0, id: 1, data: vec![0xFF, 0xFF, 0xFD, 0x00] };
        let wire = fast_status_parts(1, 4, std::slice::from_ref(&slot)).concat();
        assert_eq!(wire.len(), 16);
        assert_eq!(&wire[10..14], &[0xFF, 0xFF, 0xFD, 0x00]);
        assert_eq!(decode_fast_status(&wire, &[1], 4), Ok(vec![slot]));
    }

    #[test]
    fn a_header_in_the_parameters_is_stuffed_counted_and_taken_out_again() {
        let packet = Packet::new(3, instruction::WRITE, vec![0x74, 0, 0xFF, 0xFF, 0xFD, 0x01]);
        let wire = packet.encode();
        // One FD stuffed: the length is 3 + 6 + 1.
        assert_eq!(u16::from_le_bytes([wire[5], wire[6]]), 10);
        assert_eq!(&wire[8..15], &[0x74, 0, 0xFF, 0xFF, 0xFD, 0xFD, 0x01]);
        assert_eq!(Decoder::default().push(&wire), [Ok(packet)]);
        // The instruction byte counts too: FF FF then FD as the first parameter.
        assert_eq!(stuff(&[0xFF, 0xFF, 0xFD, 0xFF, 0xFF, 0xFD]), [0xFF, 0xFF, 0xFD, 0xFD, 0xFF, 0xFF, 0xFD, 0xFD]);
        assert_eq!(unstuff(&stuff(&[0xFF, 0xFF, 0xFD, 0xFD])), [0xFF, 0xFF, 0xFD, 0xFD]);
    }

    #[test]
    fn a_stream_split_anywhere_with_noise_and_a_bad_crc_reads_as_the_packets_it_holds() {
        let a = Packet::new(1, instruction::PING, vec![]);
        let b = Packet::status(7, 0x80, &[1, 2, 3]);
        let mut bad = Packet::new(2, instruction::READ, vec![0x84, 0, 4, 0]).encode();
        let last = bad.len() - 1;
        bad[last] ^= 0x01;
        let mut stream = vec![0x00, 0xFF, 0x13, 0xFF, 0xFF];
        stream.extend(a.encode());
        stream.extend(&bad);
        stream.extend(b.encode());
        for split in 0..stream.len() {
            let mut decoder = Decoder::default();
            let mut got = decoder.push(&stream[..split]);
            got.extend(decoder.push(&stream[split..]));
            assert_eq!(got, [Ok(a.clone()), Err(DecodeError::BadCrc), Ok(b.clone())], "split at {split}");
        }
    }
}
