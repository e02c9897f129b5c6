//! How long one bus cycle takes, computed from the bytes on the wire and the
//! servos' return delay: a sync write of every goal, then a sync read of
//! every servo's state, each servo answering in turn after its return delay,
//! or a fast sync read, one packet the servos build in turn after the first
//! one's return delay (each later servo sends its slot right after the one
//! before it: the manual gives no delay between slots).
//! A byte is 10 bits on the wire (8N1). Byte stuffing can add one byte per
//! `FF FF FD` in a packet; the figures here are without it.

use super::packet::OVERHEAD;

/// A bus and its servos' timing.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Bus {
    pub baud: u32,
    /// Each servo's wait before it answers, us (the table's value times 2 us).
    pub return_delay_us: f64,
}

/// Bytes of a sync write of `servos` items `length` bytes wide: address and
/// length, then each servo's id and its bytes.
pub fn sync_write_bytes(servos: usize, length: usize) -> usize {
    OVERHEAD + 4 + servos * (1 + length)
}

/// Bytes of a sync read request naming `servos` servos.
pub fn sync_read_request_bytes(servos: usize) -> usize {
    OVERHEAD + 4 + servos
}

/// Bytes of one status packet with `length` bytes of data (and its error byte).
pub fn status_bytes(length: usize) -> usize {
    OVERHEAD + 1 + length
}

/// Bytes of a fast sync read's one answer from `servos` servos of `length`
/// bytes each: `8 + N (L + 4)` (never stuffed).
pub fn fast_status_bytes(servos: usize, length: usize) -> usize {
    8 + servos * (length + 4)
}

/// The baud rates the budget is given for (the X-series take 1, 2, 3 and 4 Mbps).
pub const RATES: [u32; 4] = [1_000_000, 2_000_000, 3_000_000, 4_000_000];

impl Bus {
    /// Seconds `bytes` take on the wire.
    pub fn seconds(&self, bytes: usize) -> f64 {
        bytes as f64 * 10.0 / f64::from(self.baud)
    }

    /// One cycle, s: write `write_length` bytes to each of `servos`, then read
    /// `read_length` bytes back from each.
    pub fn cycle(&self, servos: usize, write_length: usize, read_length: usize) -> f64 {
        let write = self.seconds(sync_write_bytes(servos, write_length));
        let request = self.seconds(sync_read_request_bytes(servos));
        let answers = servos as f64 * (self.return_delay_us * 1e-6 + self.seconds(status_bytes(read_length)));
        write + request + answers
    }

    /// One cycle with a fast sync read, s: the request is a sync read's.
    pub fn fast_cycle(&self, servos: usize, write_length: usize, read_length: usize) -> f64 {
        let write = self.seconds(sync_write_bytes(servos, write_length));
        let request = self.seconds(sync_read_request_bytes(servos));
        let answer = self.return_delay_us * 1e-6 + self.seconds(fast_status_bytes(servos, read_length));
        write + request + answer
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dynamixel::packet::{BROADCAST, Packet, instruction};

    /// The sizes are those of the packets this project builds (and the
    /// manual's examples: a 24-byte sync write of two goals, a 16-byte
    /// request naming two servos, a 15-byte answer of four bytes).
    #[test]
    fn packet_sizes_are_the_encoded_packets() {
        for servos in [1, 2, 20] {
            let mut write = vec![0x74, 0, 4, 0];
            let mut read = vec![0x84, 0, 4, 0];
            for id in 1..=servos as u8 {
                write.extend([id, 1, 2, 3, 4]);
                read.push(id);
            }
            assert_eq!(
                Packet::new(BROADCAST, instruction::SYNC_WRITE, write).encode().len(),
                sync_write_bytes(servos, 4)
            );
            assert_eq!(
                Packet::new(BROADCAST, instruction::SYNC_READ, read).encode().len(),
                sync_read_request_bytes(servos)
            );
        }
        assert_eq!((sync_write_bytes(2, 4), sync_read_request_bytes(2), status_bytes(4)), (24, 16, 15));
        assert_eq!(Packet::status(1, 0, &[0; 25]).encode().len(), status_bytes(25));
    }

    #[test]
    fn twenty_servos_at_1_and_4_mbps() {
        // Goals of 4 bytes; the 25 bytes from Moving (122) to Present
        // Temperature (146) back. 114 + 34 + 20 x 36 = 868 bytes.
        let bytes = sync_write_bytes(20, 4) + sync_read_request_bytes(20) + 20 * status_bytes(25);
        assert_eq!(bytes, 868);
        let at = |baud, delay| Bus { baud, return_delay_us: delay }.cycle(20, 4, 25);
        assert!((at(1_000_000, 0.0) - 8.68e-3).abs() < 1e-9);
        assert!((at(4_000_000, 0.0) - 2.17e-3).abs() < 1e-9);
        // The factory return delay (250 x 2 us) adds 10 ms over twenty servos.
        assert!((at(1_000_000, 500.0) - 18.68e-3).abs() < 1e-9);
    }

    #[test]
    fn a_fast_sync_read_is_one_packet_of_8_plus_n_l_plus_4_bytes() {
        use crate::dynamixel::packet::{Slot, fast_status_parts};
        for (servos, length) in [(1, 4), (3, 4), (20, 25)] {
            let slots: Vec<Slot> = (1..=servos as u8).map(|id| Slot { error: 0, id, data: vec![0; length] }).collect();
            assert_eq!(fast_status_parts(servos, length, &slots).concat().len(), fast_status_bytes(servos, length));
        }
        // The manual's example: 3 servos, 4 bytes, 32 bytes back.
        assert_eq!(fast_status_bytes(3, 4), 32);
        // 20 servos, 25 bytes: 114 + 34 + 588 = 736 bytes; 10 us a byte at 1 Mbps.
        let at = |baud, delay| Bus { baud, return_delay_us: delay }.fast_cycle(20, 4, 25);
        let expected = [7.36e-3, 3.68e-3, 2.453_333e-3, 1.84e-3];
        for (baud, ms) in RATES.into_iter().zip(expected) {
            assert!((at(baud, 0.0) - ms).abs() < 1e-8, "{baud}: {}", at(baud, 0.0));
        }
        // One return delay, not twenty.
        assert!((at(1_000_000, 500.0) - 7.86e-3).abs() < 1e-9);
    }
}
