//! What stands between the terminal's keys and the console's actions, so that
//! "dangerous actions only on capitals" holds against what is not a hand on
//! the keys:
//! - a **burst**: a key that arrives less than `BURST_GAP` after the one
//!   before came faster than anyone types (text pasted into a terminal without
//!   bracketed paste, or a stuck key). Outside the file prompt it is dropped
//!   and counted, stop apart; a burst never answers a question. A key that
//!   arms, zeroes, homes or resets, or that answers a question, waits
//!   `BURST_GAP` before it acts: a key right behind it makes it a burst's first.
//! - **Caps Lock**: a capital whose action is dangerous while the same
//!   lowercase letter does something else may be that letter with Caps Lock
//!   on; it asks first. A capital that is unbound while its lowercase is bound
//!   says Caps Lock is on, and until a lowercase letter comes the ambiguous
//!   capitals are refused.
//!
//! Times are the keys' arrival times, read by the terminal's thread, not the
//! stream's clock (which does not move while the controller takes a burst).

use super::action::Action;
use super::keymap::{Key, Keymap};
use super::state::Confirm;
use crossterm::event::{KeyEvent, KeyEventState};
use std::time::{Duration, Instant};

/// Keys closer together than this are a burst. A terminal's auto-repeat is
/// 30 ms or more apart (a held arrow key still jogs); a hand's two presses
/// of one key, over 50 ms.
pub const BURST_GAP: Duration = Duration::from_millis(15);

/// A held key acts this long after its arrival, with no key behind it: the
/// gap, and a little for the terminal's thread to have handed over the key
/// that arrived just behind it.
pub const HOLD: Duration = Duration::from_millis(20);

/// What the gate makes of a key's arrival.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Arrival {
    /// Less than `BURST_GAP` after the key before.
    pub burst: bool,
    /// The first key seen to be part of this burst.
    pub started: bool,
}

/// The gate's state: the last key's arrival, the burst under way, a key held
/// back, Caps Lock, and the question the console is asking.
#[derive(Debug, Default)]
pub struct Gate {
    last: Option<Instant>,
    in_burst: bool,
    /// Keys of the present burst dropped so far.
    dropped: usize,
    /// An enter in the file prompt among them (it did not submit).
    enter_dropped: bool,
    /// The question the burst let go, as the operator was told it.
    let_go: Option<String>,
    /// A key that acts only if no key follows it within `BURST_GAP`.
    held: Option<(KeyEvent, Instant)>,
    /// Caps Lock seems on: the capital that came and the letter it stands for.
    caps: Option<(char, char)>,
    /// The console's open question, and when the key that asked arrived.
    question: Option<(Confirm, Instant)>,
}

impl Gate {
    /// A key arrived at `at`: whether it is part of a burst, and whether it
    /// is the first key seen to be (the burst then lets an open question
    /// go). A burst's start drops the key held back, if any (counted).
    pub fn arrive(&mut self, at: Instant) -> Arrival {
        let burst = self.last.is_some_and(|last| at.saturating_duration_since(last) < BURST_GAP);
        self.last = Some(at.max(self.last.unwrap_or(at)));
        let started = burst && !self.in_burst;
        if started {
            self.in_burst = true;
            if self.held.take().is_some() {
                self.dropped += 1;
            }
        }
        Arrival { burst, started }
    }

    pub fn drop_key(&mut self, enter_in_prompt: bool) {
        self.dropped += 1;
        self.enter_dropped |= enter_in_prompt;
    }

    pub fn let_question_go(&mut self, what: String) {
        self.let_go = Some(what);
    }

    /// Hold `key` until `HOLD` has passed with no key behind it.
    pub fn hold(&mut self, key: KeyEvent, at: Instant) {
        self.held = Some((key, at));
    }

    pub fn holding(&self) -> bool {
        self.held.is_some()
    }

    /// The held key, once `HOLD` has passed by `now` (a key's arrival, or
    /// the clock at a tick).
    pub fn due(&mut self, now: Instant) -> Option<(KeyEvent, Instant)> {
        self.held.take_if(|(_, at)| now.saturating_duration_since(*at) >= HOLD)
    }

    /// The burst has ended by `now`: what to tell the operator, once.
    pub fn burst_over(&mut self, now: Instant, prompt_key: &str) -> Option<String> {
        let last = self.last?;
        if !self.in_burst || now.saturating_duration_since(last) < BURST_GAP {
            return None;
        }
        self.in_burst = false;
        let (n, enter, let_go) = (self.dropped, self.enter_dropped, self.let_go.take());
        self.dropped = 0;
        self.enter_dropped = false;
        if n == 0 && let_go.is_none() {
            return None;
        }
        let keys = if n == 1 { "1 key that" } else { &format!("{n} keys that") };
        let mut text = format!("ignored {keys} came faster than anyone types (a paste?)");
        if let Some(what) = let_go {
            text.push_str(&format!(", and the question before them (not done: {what})"));
        }
        if enter {
            text.push_str(": the path was not loaded; check it and press enter to load it");
        } else {
            text.push_str(&format!(": paste only into the file prompt ({prompt_key})"));
        }
        Some(text)
    }

    /// What a key says of Caps Lock: `Some` when it shows Caps Lock on (a
    /// capital unbound while its lowercase letter is bound, or the terminal
    /// reporting it), with the words to say the first time. A lowercase
    /// letter shows it off.
    pub fn caps_evidence(&mut self, keymap: &Keymap, event: &KeyEvent) -> Option<String> {
        let key = Key::from_event(event)?;
        if key.is_plain_lowercase() {
            self.caps = None;
            return None;
        }
        let letter = key.shifted_letter()?;
        let reported = event.state.contains(KeyEventState::CAPS_LOCK);
        let unbound_capital = keymap.binding(&key).is_none() && keymap.binding(&Key::letter(letter)).is_some();
        if !(reported || unbound_capital) {
            return None;
        }
        let first = self.caps.is_none();
        let capital = letter.to_ascii_uppercase();
        self.caps = Some((capital, letter));
        (first || unbound_capital)
            .then(|| format!("Caps Lock seems to be on ({capital} came for {letter}): turn it off"))
    }

    /// Caps Lock seems on: the capital that showed it and its letter.
    pub fn caps(&self) -> Option<(char, char)> {
        self.caps
    }

    /// The console's open question after a key that arrived at `at`.
    pub fn note_question(&mut self, confirm: Option<&Confirm>, at: Instant) {
        match (confirm, &self.question) {
            (None, _) => self.question = None,
            (Some(c), Some((q, _))) if q == c => {}
            (Some(c), _) => self.question = Some((c.clone(), at)),
        }
    }

    /// Whether the open question, `confirm`, has had its time by `now`
    /// (counted from the arrival of the key that asked).
    pub fn question_expired(&self, confirm: Option<&Confirm>, now: Instant, within: Duration) -> bool {
        match (confirm, &self.question) {
            (Some(c), Some((q, asked))) => q == c && now.saturating_duration_since(*asked) > within,
            _ => false,
        }
    }
}

/// A capital whose action arms, zeroes, homes or resets while its lowercase
/// letter is bound to another action: with Caps Lock on, the operator may
/// have meant the letter. The letter's key and action.
pub fn ambiguous(keymap: &Keymap, event: &KeyEvent) -> Option<(Key, Action, Action)> {
    let key = Key::from_event(event)?;
    let action = keymap.binding(&key).filter(|a| a.is_dangerous())?;
    let lower = Key::letter(key.shifted_letter()?);
    let meant = keymap.binding(&lower).filter(|a| *a != action)?;
    Some((lower, action, meant))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crossterm::event::{KeyCode, KeyModifiers};

    fn key(c: char) -> KeyEvent {
        let m = if c.is_ascii_uppercase() { KeyModifiers::SHIFT } else { KeyModifiers::NONE };
        KeyEvent::new(KeyCode::Char(c), m)
    }

    #[test]
    fn keys_closer_than_the_gap_are_a_burst_and_a_keyboards_repeat_is_not() {
        let t0 = Instant::now();
        let mut gate = Gate::default();
        assert!(!gate.arrive(t0).burst);
        // Auto-repeat: 30 ms apart.
        assert!(!gate.arrive(t0 + Duration::from_millis(30)).burst);
        assert!(!gate.arrive(t0 + Duration::from_millis(60)).burst);
        // A paste: all within a millisecond.
        assert_eq!(gate.arrive(t0 + Duration::from_micros(60_100)), Arrival { burst: true, started: true });
        gate.drop_key(false);
        assert_eq!(gate.arrive(t0 + Duration::from_micros(60_200)), Arrival { burst: true, started: false });
        gate.drop_key(false);
        assert_eq!(gate.burst_over(t0 + Duration::from_millis(61), "p"), None, "not over yet");
        let said = gate.burst_over(t0 + Duration::from_millis(80), "p").expect("told once");
        assert!(said.starts_with("ignored 2 keys that came faster than anyone types"), "{said}");
        assert!(said.ends_with("paste only into the file prompt (p)"), "{said}");
        assert_eq!(gate.burst_over(t0 + Duration::from_millis(90), "p"), None, "only once");
    }

    #[test]
    fn a_held_key_acts_only_after_the_hold_with_nothing_behind_it() {
        let t0 = Instant::now();
        let mut gate = Gate::default();
        gate.arrive(t0);
        gate.hold(key('A'), t0);
        assert!(gate.due(t0 + Duration::from_millis(5)).is_none());
        assert!(gate.due(t0 + HOLD).is_some());
        // A key right behind it: the held one is a burst's first, dropped.
        gate.arrive(t0 + Duration::from_secs(1));
        gate.hold(key('Z'), t0 + Duration::from_secs(1));
        assert!(gate.arrive(t0 + Duration::from_millis(1003)).started);
        assert!(!gate.holding());
        let said = gate.burst_over(t0 + Duration::from_secs(2), "p").expect("told");
        assert!(said.starts_with("ignored 1 key that came"), "{said}");
    }

    #[test]
    fn caps_lock_is_inferred_from_an_unbound_capital_and_ends_with_a_lowercase_letter() {
        let keymap = Keymap::builtin().expect("valid");
        let mut gate = Gate::default();
        // O is unbound, o opens the gripper.
        let said = gate.caps_evidence(&keymap, &key('O')).expect("said");
        assert_eq!(said, "Caps Lock seems to be on (O came for o): turn it off");
        assert_eq!(gate.caps(), Some(('O', 'o')));
        // A bound capital is no evidence; a lowercase letter ends it.
        assert_eq!(gate.caps_evidence(&keymap, &key('A')), None);
        assert_eq!(gate.caps(), Some(('O', 'o')));
        assert_eq!(gate.caps_evidence(&keymap, &key('g')), None);
        assert_eq!(gate.caps(), None);
    }

    #[test]
    fn a_dangerous_capital_is_ambiguous_where_its_letter_does_something_else() {
        let keymap = Keymap::builtin().expect("valid");
        // shift-g homes, g closes the gripper; shift-r resets, r runs.
        let (lower, action, meant) = ambiguous(&keymap, &key('G')).expect("ambiguous");
        assert_eq!((lower.to_string().as_str(), action, meant), ("g", Action::Home, Action::GripperClose));
        assert!(ambiguous(&keymap, &key('R')).is_some_and(|(_, a, m)| a == Action::ResetStop && m == Action::RunPause));
        // a and z are unbound: shift-a and shift-z cannot be a slip of Caps Lock.
        assert!(ambiguous(&keymap, &key('A')).is_none());
        assert!(ambiguous(&keymap, &key('Z')).is_none());
        // shift-d (disarm) is not dangerous.
        assert!(ambiguous(&keymap, &key('D')).is_none());
    }
}
