//! Sequence numbers: a receiver takes a frame only if it is newer than the newest
//! taken so far, with wrap-around (docs/protocol.md, "Sequence numbers").

/// Whether `seq` is newer than `last`: (int32)(seq - last) > 0.
pub fn newer(seq: u32, last: u32) -> bool {
    (seq.wrapping_sub(last) as i32) > 0
}

/// The newest sequence taken from one sender.
#[derive(Debug, Default, Clone, Copy)]
pub struct SequenceFilter {
    last: Option<u32>,
}

impl SequenceFilter {
    /// Take `seq` if it is newer (or the first), else refuse it.
    pub fn accept(&mut self, seq: u32) -> bool {
        match self.last {
            Some(last) if !newer(seq, last) => false,
            _ => {
                self.last = Some(seq);
                true
            }
        }
    }

    /// `accept`, keeping `stats`: a refused frame counts as stale, a gap in the
    /// sequence as frames lost. Both ends of a link take frames through this.
    pub fn take(&mut self, seq: u32, stats: &mut super::stats::LinkStats) -> bool {
        let last = self.last;
        if !self.accept(seq) {
            stats.stale += 1;
            return false;
        }
        stats.count_gap(seq, last);
        stats.received += 1;
        true
    }

    /// Forget the sender (a reconnect, or a gap longer than the watchdog).
    pub fn reset(&mut self) {
        self.last = None;
    }

    pub fn last(&self) -> Option<u32> {
        self.last
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn newer_wraps_around() {
        assert!(newer(1, 0));
        assert!(!newer(0, 0));
        assert!(!newer(0, 1));
        assert!(newer(0, u32::MAX));
        assert!(newer(5, u32::MAX - 5));
        assert!(!newer(u32::MAX - 5, 5));
    }

    #[test]
    fn old_and_repeated_frames_are_refused() {
        let mut f = SequenceFilter::default();
        assert!(f.accept(10));
        assert!(!f.accept(10));
        assert!(!f.accept(9));
        assert!(f.accept(12));
        assert!(!f.accept(11));
        f.reset();
        assert!(f.accept(3));
    }
}
