//! The report's series over time, for its figures: each stage's planned and
//! measured tip path, the following error per motor decimated to time bins,
//! and the link's statistics once a second.

use crate::link::protocol::MOTORS;

/// The measured tip at one run record, against the planned point then.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    /// Seconds from the start of the recording.
    pub time_s: f64,
    pub tip: [f64; 3],
    pub planned: [f64; 3],
    pub error_mm: f64,
}

/// One stage of a run, as `StageError` reports it.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct StageSeries {
    /// The plan's points of the stage and its arm, mm.
    pub planned: Vec<[f64; 3]>,
    /// The measured tip, in time order.
    pub measured: Vec<Sample>,
}

/// One `/tendon/link` record.
#[derive(Debug, Clone, PartialEq)]
pub struct LinkSample {
    pub time_s: f64,
    /// `stats`, `lost` or `back`.
    pub event: String,
    pub sent: u64,
    pub lost: u64,
    pub round_trip_ms: Option<f64>,
}

/// Bins at most; when time runs past them they merge in pairs, so an hour
/// and a minute alike end with between half this and this many.
pub const MAX_BINS: usize = 1000;
/// The first bins' width: 10 ms, ten telemetry frames at 1 kHz.
const FIRST_WIDTH_S: f64 = 0.01;

/// The largest |commanded - measured| per motor per time bin, counts, while
/// the pack was armed: a per-motor series at 1 kHz for an hour is too much to
/// draw, and its peaks are what a person looks for.
#[derive(Debug, Clone, PartialEq)]
pub struct MaxBins {
    pub width_s: f64,
    /// Per bin, per motor (index = motor id - 1): its largest error, or None
    /// with no armed frame in it.
    pub bins: Vec<[Option<i64>; MOTORS]>,
}

impl Default for MaxBins {
    fn default() -> MaxBins {
        MaxBins { width_s: FIRST_WIDTH_S, bins: Vec::new() }
    }
}

impl MaxBins {
    /// Add the errors of a frame at `time_s`.
    pub fn add(&mut self, time_s: f64, errors: &[Option<i64>; MOTORS]) {
        let mut bin = (time_s.max(0.0) / self.width_s) as usize;
        while bin >= MAX_BINS {
            self.halve();
            bin = (time_s.max(0.0) / self.width_s) as usize;
        }
        if self.bins.len() <= bin {
            self.bins.resize(bin + 1, [None; MOTORS]);
        }
        for (b, e) in self.bins[bin].iter_mut().zip(errors) {
            *b = (*b).max(*e);
        }
    }

    /// Merge neighbouring bins: the width doubles.
    fn halve(&mut self) {
        self.width_s *= 2.0;
        self.bins =
            self.bins.chunks(2).map(|pair| std::array::from_fn(|m| pair.iter().filter_map(|b| b[m]).max())).collect();
    }

    /// Motor `m`'s (0-based) bins with a value: (bin start, s; counts).
    pub fn motor(&self, m: usize) -> impl Iterator<Item = (f64, i64)> + '_ {
        self.bins.iter().enumerate().filter_map(move |(i, b)| Some((i as f64 * self.width_s, b.get(m).copied()??)))
    }
}

/// Everything the figures draw that the report's numbers do not hold.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Series {
    pub duration_s: f64,
    /// Per run of the report, per stage of it (as `RunReport::stages`).
    pub runs: Vec<Vec<StageSeries>>,
    pub following: MaxBins,
    /// The gripper's motor id: it stands short on purpose while it grips, so
    /// its following error is drawn to a scale of its own.
    pub gripper_motor: Option<usize>,
    pub link: Vec<LinkSample>,
}

#[cfg(test)]
mod tests {
    use super::*;

    fn one(m: usize, e: i64) -> [Option<i64>; MOTORS] {
        let mut errors = [None; MOTORS];
        errors[m] = Some(e);
        errors
    }

    #[test]
    fn bins_keep_each_motors_largest_error_as_they_merge() {
        let mut bins = MaxBins::default();
        // An hour at 10 Hz, motor 3 at 1 count but for one 50-count peak.
        for k in 0..36_000 {
            let t = f64::from(k) * 0.1;
            bins.add(t, &one(2, if k == 20_000 { 50 } else { 1 }));
        }
        assert!((MAX_BINS / 2..=MAX_BINS).contains(&bins.bins.len()), "{}", bins.bins.len());
        let values: Vec<(f64, i64)> = bins.motor(2).collect();
        assert_eq!(values.iter().filter(|(_, e)| *e == 50).count(), 1);
        let (at, _) = values.iter().find(|(_, e)| *e == 50).copied().unwrap_or_default();
        assert!(at <= 2000.0 && 2000.0 < at + bins.width_s, "{at} {}", bins.width_s);
        assert!(values.iter().all(|(_, e)| *e == 1 || *e == 50));
        assert_eq!(bins.motor(0).count(), 0, "motor 1 never armed");
    }
}
