//! What the console shows of a link: frames each way, losses, and every kind of
//! refused frame, counted.

use super::protocol::FrameError;
use std::collections::BTreeMap;

#[derive(Debug, Default, Clone, PartialEq)]
pub struct LinkStats {
    pub sent: u64,
    pub received: u64,
    /// Valid frames refused as older than, or the same as, one already taken.
    pub stale: u64,
    /// Times the pack's sequence was taken afresh after a silence longer than
    /// the resync gap (a restarted pack).
    pub resyncs: u64,
    /// Frames the peer sent that never arrived, from gaps in its sequence numbers.
    pub lost: u64,
    /// Refused frames by reason.
    pub errors: BTreeMap<String, u64>,
    /// Round-trip time from a setpoint to the telemetry that reports it applied,
    /// the latest and a smoothed mean (1/16 weight), s.
    pub round_trip: Option<f64>,
    pub round_trip_mean: Option<f64>,
}

impl LinkStats {
    pub fn count_error(&mut self, error: FrameError) {
        *self.errors.entry(format!("{error:?}")).or_insert(0) += 1;
    }

    pub fn error_total(&self) -> u64 {
        self.errors.values().sum()
    }

    /// A frame with sequence `seq` was taken after `last`: count the gap as lost.
    pub fn count_gap(&mut self, seq: u32, last: Option<u32>) {
        if let Some(last) = last {
            let gap = seq.wrapping_sub(last);
            // A jump of more than a second's frames is a restart, not loss.
            if (2..=10_000).contains(&gap) {
                self.lost += u64::from(gap - 1);
            }
        }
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
