//! What the console shows of a link: frames each way, losses, and every kind of
//! refused frame, counted.

use super::protocol::FrameError;
use std::collections::BTreeMap;

#[derive(Debug, Default, Clone, PartialEq)]
pub struct LinkStats {
    pub sent: u64,
    pub received: u64,
    /// Signed frames refused as older than, or the same as, one already taken
    /// in the session (replayed or reordered).
    pub stale: u64,
    /// Sessions started (a hello answered by a welcome).
    pub sessions: u64,
    /// Frames the peer sent that never arrived, from gaps in its sequence numbers.
    pub lost: u64,
    /// Frames of the regular stream (the console's setpoints, the pack's
    /// telemetry) not written because the serial line was still busy with
    /// earlier bytes: the next one supersedes each. Not lost: never sent.
    pub skipped: u64,
    /// Refused frames by reason.
    pub errors: BTreeMap<String, u64>,
    /// Round-trip time from a setpoint to the telemetry that reports it applied,
    /// the latest and a smoothed mean (1/16 weight), s.
    pub round_trip: Option<f64>,
    pub round_trip_mean: Option<f64>,
}

impl LinkStats {
    pub fn count_error(&mut self, error: FrameError) {
        if error == FrameError::Stale {
            self.stale += 1;
            return;
        }
        *self.errors.entry(format!("{error:?}")).or_insert(0) += 1;
    }

    /// Every refused frame, stale ones included.
    pub fn error_total(&self) -> u64 {
        self.errors.values().sum::<u64>() + self.stale
    }

    /// A frame with sequence `seq` was taken after `last`: count the gap as lost.
    pub fn count_gap(&mut self, seq: u64, last: u64) {
        self.lost += seq.saturating_sub(last).saturating_sub(1);
    }

    pub fn record_round_trip(&mut self, seconds: f64) {
        self.round_trip = Some(seconds);
        self.round_trip_mean = Some(self.round_trip_mean.map_or(seconds, |m| m + (seconds - m) / 16.0));
    }

    /// Frames lost as a fraction of those the peer sent.
    pub fn loss(&self) -> f64 {
        let total = self.received + self.lost;
        if total == 0 { 0.0 } else { self.lost as f64 / total as f64 }
    }
}
