//! A serial line's budget. At 8N1 a byte is 10 bits on the line (start, 8
//! data, stop), so a line carries baud / 10 bytes a second, each way. The
//! regular stream of each direction (setpoints to the pack, telemetry back) is
//! planned to fill at most 80 % of it: the rest is room for commands,
//! acknowledgements and a late tick. Frame sizes are the protocol's with COBS
//! and the delimiter (`framing::encoded_size`).
//!
//! Pure arithmetic, in whole numbers where the answer is a count, and a model
//! of a writer's transmit queue (`Line`) with time passed in.

use super::framing::encoded_size;
use super::protocol::{OVERHEAD, SETPOINT_SIZE, TELEMETRY_SIZE};
use std::fmt;
use std::time::{Duration, Instant};

/// Bits on the line per byte at 8N1.
pub const BITS_PER_BYTE: u64 = 10;
/// The share of the line, percent, the regular stream of a direction may fill.
pub const SHARE_PERCENT: u64 = 80;
/// A setpoint frame on the line.
pub const SETPOINT_BYTES: usize = encoded_size(OVERHEAD + SETPOINT_SIZE);
/// A telemetry frame on the line.
pub const TELEMETRY_BYTES: usize = encoded_size(OVERHEAD + TELEMETRY_SIZE);
/// The pack must send telemetry at least this often (docs/protocol.md).
pub const TELEMETRY_PERIOD_MAX_MS: u64 = 10;
/// The slowest line whose telemetry fits every `TELEMETRY_PERIOD_MAX_MS`
/// within its share: bytes x 1000 ms x bits x 100 % / (share x period).
pub const MIN_BAUD: u32 =
    (TELEMETRY_BYTES as u64 * 1000 * BITS_PER_BYTE * 100).div_ceil(SHARE_PERCENT * TELEMETRY_PERIOD_MAX_MS) as u32;

/// Bytes a second the line carries each way.
pub fn bytes_per_second(baud: u32) -> f64 {
    f64::from(baud) / BITS_PER_BYTE as f64
}

/// How long `bytes` take on the line.
pub fn transfer_time(bytes: usize, baud: u32) -> Duration {
    let nanos = bytes as u128 * u128::from(BITS_PER_BYTE) * 1_000_000_000 / u128::from(baud.max(1));
    Duration::from_nanos(u64::try_from(nanos).unwrap_or(u64::MAX))
}

/// The most setpoints a second that keep the console's direction within its
/// share: floor(share x baud / 10 / setpoint bytes).
pub fn max_setpoint_rate(baud: u32) -> u32 {
    let rate = u64::from(baud) * SHARE_PERCENT / (BITS_PER_BYTE * 100 * SETPOINT_BYTES as u64);
    u32::try_from(rate).unwrap_or(u32::MAX)
}

/// The pack's telemetry period on this line: the fewest whole milliseconds
/// whose telemetry stays within the share, ceil(bytes / (share x baud / 10 / 1000)).
pub fn telemetry_period_ms(baud: u32) -> u64 {
    let share = u64::from(baud.max(1)) * SHARE_PERCENT;
    (TELEMETRY_BYTES as u64 * 1000 * BITS_PER_BYTE * 100).div_ceil(share)
}

/// Why a line cannot carry the protocol.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum LineError {
    #[error(
        "serial at {baud} baud is too slow: the pack's telemetry ({bytes} bytes a frame on the line) must \
         arrive at least every {period_ms} ms, and within {share} % of the line that needs {min} baud or more \
         (8N1, 10 bits a byte); set the pack and the link to 500000 baud or faster, e.g. serial:PATH@921600"
    )]
    TooSlow { baud: u32, min: u32, bytes: usize, period_ms: u64, share: u64 },
}

/// Refuse a line slower than `MIN_BAUD`.
pub fn check(baud: u32) -> Result<(), LineError> {
    if baud < MIN_BAUD {
        return Err(LineError::TooSlow {
            baud,
            min: MIN_BAUD,
            bytes: TELEMETRY_BYTES,
            period_ms: TELEMETRY_PERIOD_MAX_MS,
            share: SHARE_PERCENT,
        });
    }
    Ok(())
}

/// A setpoint rate asked for that the line does not carry, and the one used.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Lowered {
    pub baud: u32,
    pub asked: f64,
    pub rate: u32,
}

impl fmt::Display for Lowered {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "serial at {} baud carries at most {} setpoints a second within {} % of the line: streaming at {} Hz \
             instead of {}",
            self.baud, self.rate, SHARE_PERCENT, self.rate, self.asked
        )
    }
}

/// The setpoint rate for a line: `asked` if it fits, else the largest that
/// does (and the note saying so); a line too slow for the protocol is refused.
pub fn setpoint_rate(baud: u32, asked: f64) -> Result<(f64, Option<Lowered>), LineError> {
    check(baud)?;
    let rate = max_setpoint_rate(baud);
    if asked > f64::from(rate) {
        return Ok((f64::from(rate), Some(Lowered { baud, asked, rate })));
    }
    Ok((asked, None))
}

/// A writer's model of its line: when everything written so far will have
/// gone out. Frames of the regular stream are skipped while it is busy, so
/// that what must go at once (a quick-stop) never queues behind a backlog.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Line {
    baud: u32,
    free_at: Option<Instant>,
}

impl Line {
    pub fn new(baud: u32) -> Line {
        Line { baud, free_at: None }
    }

    /// How long `bytes` take on this line.
    pub fn time(&self, bytes: usize) -> Duration {
        transfer_time(bytes, self.baud)
    }

    /// What is still to go out at `now`.
    pub fn backlog(&self, now: Instant) -> Duration {
        self.free_at.map_or(Duration::ZERO, |t| t.saturating_duration_since(now))
    }

    /// Whether more than `slack` is still to go out at `now`.
    pub fn busy(&self, now: Instant, slack: Duration) -> bool {
        self.backlog(now) > slack
    }

    /// `bytes` were written at `now`: they go out after what is queued.
    pub fn wrote(&mut self, bytes: usize, now: Instant) {
        let start = self.free_at.map_or(now, |t| t.max(now));
        self.free_at = Some(start + self.time(bytes));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    // Figures by hand: a byte is 10 bits at 8N1; 80 % of the line; a setpoint
    // is 128 bytes + 1 COBS + 1 delimiter = 130, telemetry 368 + 2 + 1 = 371.

    #[test]
    fn frames_on_the_line() {
        assert_eq!((SETPOINT_BYTES, TELEMETRY_BYTES), (130, 371));
    }

    #[test]
    fn bytes_a_second_at_8n1() {
        assert_eq!(bytes_per_second(921_600), 92_160.0);
        assert_eq!(bytes_per_second(115_200), 11_520.0);
        // 130 bytes x 10 bits / 921600 baud = 1.41059 ms.
        assert_eq!(transfer_time(130, 921_600), Duration::from_nanos(1_410_590));
    }

    #[test]
    fn setpoint_rates() {
        // 0.8 x 92160 = 73728 B/s; / 130 = 567.1.
        assert_eq!(max_setpoint_rate(921_600), 567);
        // 0.8 x 100000 / 130 = 615.4; 160000 / 130 = 1230.8; 240000 / 130 = 1846.2; 320000 / 130 = 2461.5.
        assert_eq!(max_setpoint_rate(1_000_000), 615);
        assert_eq!(max_setpoint_rate(2_000_000), 1230);
        assert_eq!(max_setpoint_rate(3_000_000), 1846);
        assert_eq!(max_setpoint_rate(4_000_000), 2461);
    }

    #[test]
    fn telemetry_periods() {
        // 73.728 B/ms at 921600: 371 / 73.728 = 5.03 -> 6 ms.
        assert_eq!(telemetry_period_ms(921_600), 6);
        // 80, 160, 240, 320 B/ms: 4.64 -> 5, 2.32 -> 3, 1.55 -> 2, 1.16 -> 2.
        assert_eq!(telemetry_period_ms(1_000_000), 5);
        assert_eq!(telemetry_period_ms(2_000_000), 3);
        assert_eq!(telemetry_period_ms(3_000_000), 2);
        assert_eq!(telemetry_period_ms(4_000_000), 2);
    }

    #[test]
    fn the_slowest_line_keeps_telemetry_every_10_ms() {
        // 371 bytes per 10 ms = 37100 B/s = 80 % of 46375 B/s = 463750 baud.
        assert_eq!(MIN_BAUD, 463_750);
        assert_eq!(telemetry_period_ms(463_750), 10);
        assert_eq!(telemetry_period_ms(463_749), 11);
        assert!(check(463_750).is_ok());
        // The standard 460800 falls just short: 36864 B/s of budget, 37100 needed.
        let refused = check(460_800).unwrap_err().to_string();
        assert!(refused.contains("463750 baud or more"), "{refused}");
        assert!(refused.contains("500000 baud or faster"), "{refused}");
    }

    #[test]
    fn a_rate_too_high_is_lowered_and_said() {
        let (rate, lowered) = setpoint_rate(921_600, 1000.0).expect("fits");
        assert_eq!(rate, 567.0);
        assert_eq!(
            lowered.map(|l| l.to_string()).as_deref(),
            Some(
                "serial at 921600 baud carries at most 567 setpoints a second within 80 % of the line: \
                 streaming at 567 Hz instead of 1000"
            )
        );
        assert_eq!(setpoint_rate(2_000_000, 1000.0), Ok((1000.0, None)));
        assert_eq!(setpoint_rate(921_600, 500.0), Ok((500.0, None)));
        assert!(setpoint_rate(115_200, 100.0).is_err());
    }

    #[test]
    fn the_line_model_queues_behind_what_is_going_out() {
        let t0 = Instant::now();
        let ms = Duration::from_millis;
        // 921.6 bytes per 10 ms at 921600 baud: 92 bytes take 0.998 ms.
        let mut line = Line::new(921_600);
        assert_eq!(line.backlog(t0), Duration::ZERO);
        line.wrote(921, t0);
        assert_eq!(line.backlog(t0), Duration::from_nanos(9_993_489));
        line.wrote(92, t0 + ms(5));
        assert_eq!(line.backlog(t0 + ms(5)), Duration::from_nanos(9_993_489 + 998_263 - 5_000_000));
        assert!(line.busy(t0 + ms(5), ms(5)));
        assert!(!line.busy(t0 + ms(6), ms(5)));
        // Idle: the next bytes start when written.
        line.wrote(92, t0 + ms(100));
        assert_eq!(line.backlog(t0 + ms(100)), Duration::from_nanos(998_263));
    }
}
