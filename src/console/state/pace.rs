//! When the stream may slow down (docs/protocol.md, "What the console does").

use super::Console;
use crate::link::protocol::PackState;

impl Console {
    /// Disarmed and still, with nothing to answer: not armed or arming, no
    /// command awaiting its acknowledgement or due to be sent, nothing
    /// moving, and the pack reporting IDLE or FAULT (or nothing). The pack's
    /// watchdog runs only while it is armed, so the stream may then send its
    /// holds at the idle rate.
    pub fn idle(&self) -> bool {
        !self.arming.wants_armed()
            && self.commands.is_empty()
            && self.outgoing.is_empty()
            && !self.busy()
            && self.pack.as_ref().is_none_or(|t| matches!(t.state, PackState::Idle | PackState::Fault))
    }
}
