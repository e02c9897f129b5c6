//! Motion trusts telemetry only while it is fresh (issue 22, finding 9).
//!
//! The pack stops when it has heard no setpoint for its watchdog time; the
//! console applies the same rule the other way: telemetry older than
//! `STALE_TELEMETRY` (the pack's watchdog, which the console never changes)
//! and it holds. Every move, job and run is dropped or halted, the
//! setpoints say hold, and the operator is told why, long before the link
//! counts as lost (`--timeout-ms`, which `MAX_LINK_TIMEOUT_MS` bounds). With
//! only the way back lost the pack still hears the console, and the holds
//! keep it braked where it is until the link counts as lost and the
//! quick-stop goes out.

use super::Console;

/// The pack's watchdog timeout, s: a pack starts at 100 ms, and the console
/// sends no set watchdog (docs/protocol.md, "Watchdog").
pub const PACK_WATCHDOG: f64 = 0.1;
/// Telemetry older than this (stream time, s) and motion holds.
pub const STALE_TELEMETRY: f64 = PACK_WATCHDOG;
/// The longest link timeout the console takes, ms: five times the pack's
/// watchdog, so that with only the way back lost the pack is stopped (by the
/// console's quick-stop, or by its watchdog once the setpoints stop) within
/// 0.6 s of its last telemetry, having held since 0.1 s.
pub const MAX_LINK_TIMEOUT_MS: u64 = 5 * (PACK_WATCHDOG * 1000.0) as u64;

impl Console {
    /// Whether the latest telemetry is fresh enough to move on. On the tick it
    /// goes stale while armed, the console holds and says so; on the first
    /// fresh one after, it holds where the arms are measured, and moves only
    /// when asked again.
    pub(super) fn telemetry_fresh(&mut self) -> bool {
        let age = self.now - self.heard_at;
        let stale = self.pack.is_some() && age > STALE_TELEMETRY;
        if stale && !self.stale_hold && self.armed() && !self.link_lost {
            self.stale_hold = true;
            let why = format!("no telemetry for {:.0} ms", age * 1e3);
            self.halt(&why);
            self.drop_moves();
            self.alarm(format!(
                "HOLDING: {why} (the pack's watchdog time): every move dropped, the motors hold; the link \
                 counts as lost if none comes within the link timeout"
            ));
        } else if !stale && self.stale_hold {
            self.stale_hold = false;
            if self.armed() {
                self.settle();
                self.say("telemetry is back: the arms hold where they are; jog, home or resume (r) to go on");
            }
        }
        !stale
    }

    /// Every move, job and waiting jog dropped where the stream has got to:
    /// the positions stay as last commanded (a hold's are not applied), and
    /// the goals are re-seated on the measured arms when telemetry is back.
    fn drop_moves(&mut self) {
        self.in_flight = None;
        self.intents.clear();
        self.gripper_move = None;
        for state in &mut self.arms {
            state.moving = None;
            state.next = None;
        }
    }

    /// Whether the console holds for telemetry gone stale.
    pub fn holding_for_telemetry(&self) -> bool {
        self.stale_hold
    }
}
