//! Serial framing: COBS-encoded frames, each ended by a 0x00 byte
//! (docs/protocol.md, "Transport"). The decoder resynchronises on the next
//! delimiter after any bad frame, so one bad byte costs one frame.

use super::protocol::{Frame, FrameError, MAX_FRAME, decode, encode};

/// An encoded frame is at most this long; anything longer is noise.
pub const MAX_ENCODED: usize = MAX_FRAME + MAX_FRAME / 254 + 2;

/// Append one frame, COBS-encoded and delimited, to `out`.
pub fn encode_serial(frame: &Frame, out: &mut Vec<u8>) {
    let mut raw = Vec::with_capacity(MAX_FRAME);
    encode(frame, &mut raw);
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
    /// bad, is handed to `each` in order. Empty frames (two delimiters in a row)
    /// are skipped silently: senders may use a delimiter to flush a line.
    pub fn push(&mut self, bytes: &[u8], mut each: impl FnMut(Result<Frame, FrameError>)) {
        for &b in bytes {
            if b == 0 {
                if self.discarding {
                    self.discarding = false;
                } else if !self.pending.is_empty() {
                    each(cobs::decode_vec(&self.pending).map_err(|_| FrameError::BadCobs).and_then(|raw| decode(&raw)));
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
