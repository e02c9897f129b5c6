//! What the console shows of a link: frames each way, losses, and every kind of
//! refused frame, counted.

use super::protocol::FrameError;
use std::collections::BTreeMap;

#[derive(Debug, Default, Clone, PartialEq, Eq)]
pub struct LinkStats {
    pub sent: u64,
    pub received: u64,
    /// Valid frames refused as older than, or the same as, one already taken.
    pub stale: u64,
    /// Refused frames by reason.
    pub errors: BTreeMap<String, u64>,
}

impl LinkStats {
    pub fn count_error(&mut self, error: FrameError) {
        *self.errors.entry(format!("{error:?}")).or_insert(0) += 1;
    }

    pub fn error_total(&self) -> u64 {
        self.errors.values().sum()
    }
}
