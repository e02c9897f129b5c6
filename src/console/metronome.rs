//! The stream's clock. Tokio's timers have millisecond steps, so a 1 kHz
//! interval is woken anywhere within the next millisecond; a Linux timerfd in
//! the runtime's reactor wakes the stream once per period, to the microsecond.
//! Elsewhere (or if the timerfd cannot be made) a tokio interval stands in.

use std::time::Duration;

pub struct Metronome {
    #[cfg(target_os = "linux")]
    timer: Option<tokio::io::unix::AsyncFd<Timer>>,
    fallback: tokio::time::Interval,
}

#[cfg(target_os = "linux")]
struct Timer(nix::sys::timerfd::TimerFd);

#[cfg(target_os = "linux")]
impl std::os::fd::AsRawFd for Timer {
    fn as_raw_fd(&self) -> std::os::fd::RawFd {
        use std::os::fd::AsFd;
        self.0.as_fd().as_raw_fd()
    }
}

impl Metronome {
    /// Must be made inside the runtime that awaits it.
    pub fn new(period: Duration) -> Metronome {
        let mut fallback = tokio::time::interval(period);
        fallback.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
        Metronome {
            #[cfg(target_os = "linux")]
            timer: timerfd(period),
            fallback,
        }
    }

    /// A new period, from now: the next tick comes one `period` after this.
    pub fn set_period(&mut self, period: Duration) {
        #[cfg(target_os = "linux")]
        if let Some(timer) = &self.timer {
            use nix::sys::time::TimeSpec;
            use nix::sys::timerfd::{Expiration, TimerSetTimeFlags};
            let interval = Expiration::Interval(TimeSpec::from_duration(period));
            if timer.get_ref().0.set(interval, TimerSetTimeFlags::empty()).is_err() {
                self.timer = None;
            }
        }
        let start = tokio::time::Instant::now() + period;
        self.fallback = tokio::time::interval_at(start, period);
        self.fallback.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    }

    /// Whether the precise clock is running (not the fallback).
    pub fn precise(&self) -> bool {
        #[cfg(target_os = "linux")]
        return self.timer.is_some();
        #[cfg(not(target_os = "linux"))]
        false
    }

    /// The next period's start. Periods missed meanwhile are skipped, not
    /// caught up.
    pub async fn tick(&mut self) {
        #[cfg(target_os = "linux")]
        if let Some(timer) = &self.timer {
            loop {
                let Ok(mut ready) = timer.readable().await else { break };
                let mut expirations = [0u8; 8];
                use std::os::fd::AsFd;
                let read = nix::unistd::read(ready.get_inner().0.as_fd(), &mut expirations);
                // Drained either way: the next expiry is a new wake-up (a
                // timerfd wakes its waiters at every expiry), so no read is
                // wasted on finding it empty.
                ready.clear_ready();
                match read {
                    Ok(8) => return,
                    Err(nix::errno::Errno::EAGAIN) | Ok(_) => {}
                    Err(_) => break,
                }
            }
        }
        self.fallback.tick().await;
    }
}

#[cfg(target_os = "linux")]
fn timerfd(period: Duration) -> Option<tokio::io::unix::AsyncFd<Timer>> {
    use nix::sys::time::TimeSpec;
    use nix::sys::timerfd::{ClockId, Expiration, TimerFd, TimerFlags, TimerSetTimeFlags};
    let timer = TimerFd::new(ClockId::CLOCK_MONOTONIC, TimerFlags::TFD_NONBLOCK | TimerFlags::TFD_CLOEXEC).ok()?;
    timer.set(Expiration::Interval(TimeSpec::from_duration(period)), TimerSetTimeFlags::empty()).ok()?;
    // SAFETY: the timerfd is owned by the `Timer` the `AsyncFd` owns: it stays
    // open, and is the same descriptor, for as long as the registration lives.
    unsafe { tokio::io::unix::AsyncFd::register_with_interest(Timer(timer), tokio::io::Interest::READABLE) }.ok()
}
