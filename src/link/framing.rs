//! Serial framing: COBS-encoded frames, each ended by a 0x00 byte
//! (docs/protocol.md, "Transport"). The decoder resynchronises on the next
//! delimiter after any bad frame, so one bad byte costs one frame.

use super::auth::Signer;
use super::protocol::{Frame, FrameError, MAX_FRAME, decode, encode};

/// An encoded frame is at most this long; anything longer is noise.
pub const MAX_ENCODED: usize = encoded_size(MAX_FRAME) - 1;

/// The encoded size of a frame of `n` bytes, its delimiter included: COBS
/// adds one byte per started block of 254 bytes (plain COBS, Cheshire & Baker).
pub const fn encoded_size(n: usize) -> usize {
    n + n / 254 + 1 + 1
}

/// Append one frame, signed, COBS-encoded and delimited, to `out`.
pub fn encode_serial(frame: &Frame, signer: &Signer, out: &mut Vec<u8>) {
    let mut raw = Vec::with_capacity(MAX_FRAME);
    encode(frame, signer, &mut raw);
    out.extend_from_slice(&cobs::encode_vec(&raw));
    out.push(0);
}

/// Collects bytes from a serial stream and yields the frames in them.
#[derive(Debug, Default)]
pub struct SerialDecoder {
    pending: Vec<u8>,
    /// Inside an overlong frame: skip to the next delimiter.
    discarding: bool,
}

impl SerialDecoder {
    pub fn new() -> Self {
        Self::default()
    }

    /// Feed bytes as they arrive (any split); every complete frame, good or
    /// bad, is checked and handed to `each` in order. Empty frames (two
    /// delimiters in a row) are skipped silently: senders may use a delimiter
    /// to flush a line.
    pub fn push(&mut self, bytes: &[u8], signer: &Signer, mut each: impl FnMut(Result<Frame, FrameError>)) {
        self.push_raw(bytes, |raw| each(raw.and_then(|raw| decode(&raw, signer))));
    }

    /// `push`, but each frame's bytes as they were sent, COBS undone, unchecked.
    pub fn push_raw(&mut self, bytes: &[u8], mut each: impl FnMut(Result<Vec<u8>, FrameError>)) {
        for &b in bytes {
            if b == 0 {
                if self.discarding {
                    self.discarding = false;
                } else if !self.pending.is_empty() {
                    each(cobs::decode_vec(&self.pending).map_err(|_| FrameError::BadCobs));
                }
                self.pending.clear();
            } else if !self.discarding {
                self.pending.push(b);
                if self.pending.len() > MAX_ENCODED {
                    each(Err(FrameError::FrameTooLong));
                    self.pending.clear();
                    self.discarding = true;
                }
            }
        }
    }
}
