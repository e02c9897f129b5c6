//! The console's arming, as one state machine: its states, the events that
//! move it, and for each transition what the console does on the way. The
//! table in docs/protocol.md ("What the console does", arming) is this file's
//! `next`, row by row.
//!
//! Pure: no time but what the events carry, no I/O; the console turns the
//! `Step` it returns into commands, goals and words.

use crate::link::protocol::PackState;

/// After the enable, the pack has this long to report ARMED, s.
pub const ARM_GRACE: f64 = 0.5;

#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Arming {
    /// The console commands no motion; the goals follow the measured arms.
    Disarmed,
    /// The enable is out (since stream time `since`): armed once the pack has
    /// accepted that very enable (matched by its frame's sequence) and then
    /// reports ARMED.
    Enabling { since: f64, accepted: bool },
    /// The pack accepted the enable and reports ARMED: the console may move it.
    Armed,
    /// The operator's stop, latched: nothing arms until it is reset, and the
    /// pack is quick-stopped whenever it reports ARMED.
    Stopped,
}

/// What moves the arming.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Event {
    /// The operator asks to arm, and the console's own checks passed.
    Arm {
        now: f64,
    },
    Disarm,
    /// The operator's stop (the stop key, quit, a terminal that hung up).
    Stop,
    /// The operator resets a latched stop.
    Reset,
    /// The pack answered the enable waited for.
    EnableAnswered {
        accepted: bool,
    },
    /// Telemetry: the state the pack reports.
    Pack {
        state: PackState,
    },
    /// The enable or another command went unanswered for its timeout, or the
    /// link counts as lost.
    LinkFault,
    /// The stream's tick.
    Tick {
        now: f64,
    },
    /// The console's own guard at the wire found a setpoint outside the limits.
    Guard,
    /// The pack reports its E-STOP latched (by this console before it
    /// restarted, or in an earlier session) while the console's is not.
    PackLatched,
}

/// Why a transition ends motion, for the words.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Ended {
    /// The operator's stop.
    Stopped,
    /// The operator disarmed.
    Disarmed,
    /// The pack refused the enable (the answer says why).
    Refused,
    /// The pack did not report ARMED within `ARM_GRACE`.
    ArmTimedOut,
    /// The pack left ARMED without the console asking.
    PackLeft(PackState),
    /// The link counts as lost, or a command went unanswered.
    Link,
    /// The console's guard at the wire tripped.
    Guard,
    /// The pack's E-STOP is latched: the console's is now too.
    PackLatched,
}

/// What a refused event was refused for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Refusal {
    /// Arm while the stop is latched.
    StopLatched,
    /// Arm while armed or arming: re-seating the goals on the measured arm,
    /// which lags a moving one, would be a jump.
    AlreadyArmed,
    /// Reset with no stop latched.
    NothingToReset,
}

/// What the console does on a transition.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Does {
    /// Every queued command is dropped (before anything below is sent).
    pub clear_commands: bool,
    /// The enable waited for is dropped: it is not sent again.
    pub cancel_enable: bool,
    pub send_enable: bool,
    pub send_disable: bool,
    pub send_quick_stop: bool,
    /// The pack's E-STOP latch is reset too.
    pub send_reset: bool,
    /// Moves, jobs and waiting jogs dropped; goals where the arms are.
    pub settle: bool,
    /// Motion ended, and why (a run is halted, the spindle stopped).
    pub ended: Option<Ended>,
    /// The console has just armed.
    pub armed: bool,
    pub refused: Option<Refusal>,
}

impl Arming {
    pub fn is_armed(self) -> bool {
        self == Arming::Armed
    }

    pub fn is_arming(self) -> bool {
        matches!(self, Arming::Enabling { .. })
    }

    /// Armed, or on the way: what quit and set zero ask about.
    pub fn wants_armed(self) -> bool {
        matches!(self, Arming::Armed | Arming::Enabling { .. })
    }

    pub fn is_stopped(self) -> bool {
        self == Arming::Stopped
    }

    /// The transition from `self` on `event`: the next state and what the
    /// console does on the way. The one table of arming.
    pub fn next(self, event: Event) -> (Arming, Does) {
        use Arming::{Armed, Disarmed, Enabling, Stopped};
        use Event as E;
        let ends = |why| Does { settle: true, ended: Some(why), ..Does::default() };
        match (self, event) {
            // A stop from any state: latched; every queued command, the enable
            // among them, is dropped before the quick-stop goes out.
            (_, E::Stop) => (
                Stopped,
                Does {
                    clear_commands: true,
                    send_quick_stop: true,
                    settle: true,
                    ended: Some(Ended::Stopped),
                    ..Does::default()
                },
            ),
            (Stopped, E::Reset) => (Disarmed, Does { settle: true, send_reset: true, ..Does::default() }),
            (s, E::Reset) => (s, Does { refused: Some(Refusal::NothingToReset), ..Does::default() }),
            (Stopped, E::Arm { .. }) => (Stopped, Does { refused: Some(Refusal::StopLatched), ..Does::default() }),
            (Disarmed, E::Arm { now }) => {
                (Enabling { since: now, accepted: false }, Does { send_enable: true, settle: true, ..Does::default() })
            }
            (s @ (Enabling { .. } | Armed), E::Arm { .. }) => {
                (s, Does { refused: Some(Refusal::AlreadyArmed), ..Does::default() })
            }
            // Disarm from anywhere: the pack is told; a latched stop stays latched.
            (Stopped, E::Disarm) => (Stopped, Does { send_disable: true, settle: true, ..Does::default() }),
            (_, E::Disarm) => (Disarmed, Does { send_disable: true, cancel_enable: true, ..ends(Ended::Disarmed) }),
            (Enabling { since, .. }, E::EnableAnswered { accepted: true }) => {
                (Enabling { since, accepted: true }, Does::default())
            }
            (Enabling { .. }, E::EnableAnswered { accepted: false }) => (Disarmed, ends(Ended::Refused)),
            // An answer to an enable no longer waited for changes nothing.
            (s, E::EnableAnswered { .. }) => (s, Does::default()),
            (Enabling { accepted: true, .. }, E::Pack { state: PackState::Armed }) => {
                (Armed, Does { settle: true, armed: true, ..Does::default() })
            }
            (Enabling { .. }, E::Pack { state: PackState::Fault }) => {
                (Disarmed, ends(Ended::PackLeft(PackState::Fault)))
            }
            (Armed, E::Pack { state }) if state != PackState::Armed => (Disarmed, ends(Ended::PackLeft(state))),
            (Enabling { since, .. }, E::Tick { now }) if now - since > ARM_GRACE => {
                // The enable may still be on its way: it is not sent again, and
                // a pack that arms after all is brought down (`unwanted`).
                (Disarmed, Does { cancel_enable: true, ..ends(Ended::ArmTimedOut) })
            }
            (Enabling { .. } | Armed, E::LinkFault) => (Disarmed, ends(Ended::Link)),
            (Stopped, E::PackLatched) => (Stopped, Does::default()),
            (_, E::PackLatched) => (
                Stopped,
                Does { clear_commands: true, settle: true, ended: Some(Ended::PackLatched), ..Does::default() },
            ),
            (Stopped, E::Guard) => (Stopped, Does { send_quick_stop: true, ..Does::default() }),
            (_, E::Guard) => (Disarmed, Does { send_quick_stop: true, cancel_enable: true, ..ends(Ended::Guard) }),
            (s, _) => (s, Does::default()),
        }
    }

    /// Whether a pack reporting `state` is armed without the console: then
    /// the console quick-stops it (at most once a second, see the console).
    pub fn unwanted(self, state: PackState) -> bool {
        state == PackState::Armed && matches!(self, Arming::Disarmed | Arming::Stopped)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use PackState::*;

    fn run(events: &[Event]) -> Arming {
        events.iter().fold(Arming::Disarmed, |s, &e| s.next(e).0)
    }

    #[test]
    fn armed_only_after_the_enable_is_accepted_and_the_pack_reports_armed() {
        let arming = Arming::Disarmed.next(Event::Arm { now: 0.0 }).0;
        assert!(arming.is_arming());
        // ARMED before the answer (the telemetry of another console's enable, or
        // of an old one): not yet.
        assert!(arming.next(Event::Pack { state: Armed }).0.is_arming());
        let accepted = arming.next(Event::EnableAnswered { accepted: true }).0;
        assert!(accepted.next(Event::Pack { state: Idle }).0.is_arming(), "IDLE telemetry from before the enable");
        let (armed, does) = accepted.next(Event::Pack { state: Armed });
        assert!(armed.is_armed() && does.armed && does.settle);
    }

    #[test]
    fn a_stop_latches_from_every_state_and_drops_every_queued_command() {
        for from in [Arming::Disarmed, Arming::Enabling { since: 0.0, accepted: true }, Arming::Armed, Arming::Stopped]
        {
            let (s, does) = from.next(Event::Stop);
            assert_eq!(s, Arming::Stopped);
            assert!(does.clear_commands && does.send_quick_stop && !does.send_enable);
        }
    }

    #[test]
    fn after_a_stop_nothing_arms_until_reset_and_a_new_arm() {
        let stopped = run(&[Event::Arm { now: 0.0 }, Event::Stop]);
        for e in [
            Event::EnableAnswered { accepted: true },
            Event::Pack { state: Armed },
            Event::Arm { now: 1.0 },
            Event::Disarm,
            Event::LinkFault,
            Event::Tick { now: 9.0 },
        ] {
            assert_eq!(stopped.next(e).0, Arming::Stopped, "{e:?}");
        }
        assert!(stopped.unwanted(Armed), "a pack armed while stopped is quick-stopped");
        let reset = stopped.next(Event::Reset).0;
        assert_eq!(reset, Arming::Disarmed);
        assert_eq!(reset.next(Event::Pack { state: Armed }).0, Arming::Disarmed, "a reset arms nothing");
        assert!(reset.next(Event::Arm { now: 2.0 }).0.is_arming());
    }

    #[test]
    fn the_pack_leaving_armed_or_silence_disarms() {
        for state in [Idle, Stopping, Fault] {
            let (s, does) = Arming::Armed.next(Event::Pack { state });
            assert_eq!(s, Arming::Disarmed);
            assert_eq!(does.ended, Some(Ended::PackLeft(state)));
        }
        assert_eq!(Arming::Armed.next(Event::LinkFault).0, Arming::Disarmed);
        let arming = Arming::Enabling { since: 1.0, accepted: true };
        assert!(arming.next(Event::Tick { now: 1.0 + ARM_GRACE }).0.is_arming());
        assert_eq!(arming.next(Event::Tick { now: 1.0 + ARM_GRACE + 1e-3 }).0, Arming::Disarmed);
    }

    #[test]
    fn a_refused_enable_disarms_and_a_late_answer_after_changes_nothing() {
        let s = run(&[Event::Arm { now: 0.0 }, Event::EnableAnswered { accepted: false }]);
        assert_eq!(s, Arming::Disarmed);
        assert_eq!(s.next(Event::EnableAnswered { accepted: true }).0, Arming::Disarmed);
        assert_eq!(s.next(Event::Pack { state: Armed }).0, Arming::Disarmed);
    }
}
