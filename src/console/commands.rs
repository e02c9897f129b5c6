//! Commands that must arrive (enable, disable, quick-stop, clear fault, set
//! zero): each is sent again every `RESEND` as a new frame until the pack
//! answers it, matched to its answer by the frames' sequence numbers
//! (docs/protocol.md, "acknowledgement"), never by the command's code, so
//! that a late answer to an old enable cannot complete a new one. A stop
//! empties the queue.

use crate::link::protocol::{Command, Message, command};

/// A command not acknowledged is sent again this often, s ...
pub const RESEND: f64 = 0.05;
/// ... until this long has passed, which is a fault of the link, s.
pub const COMMAND_TIMEOUT: f64 = 0.5;
/// The copies of one command that can be out at once: one at first and one
/// every `RESEND` until `COMMAND_TIMEOUT`, and a few spare.
const COPIES: usize = 16;

/// A command sent and not yet acknowledged.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Pending {
    command: Command,
    argument: u16,
    /// Stream time of the first copy, and of the latest.
    first: f64,
    last: f64,
    /// The sequence numbers its copies went out with (the first `framed`).
    sequences: [u64; COPIES],
    framed: usize,
    /// Copies handed to the sender whose sequence number is not known yet.
    unframed: usize,
}

/// The commands waiting for their answers, oldest first.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Commands {
    pending: Vec<Pending>,
}

impl Commands {
    /// Send `command` and wait for its answer; one of the same command that
    /// waits already is replaced (its late answers are then taken for nothing).
    pub fn send(&mut self, command: Command, argument: u16, now: f64) -> Message {
        self.pending.retain(|p| p.command != command);
        self.pending.push(Pending {
            command,
            argument,
            first: now,
            last: now,
            sequences: [0; COPIES],
            framed: 0,
            unframed: 1,
        });
        Message::command(command, argument)
    }

    /// The sender framed a command with `sequence`: the oldest copy of that
    /// command whose number was not known yet went out with it. A command
    /// nobody waits for (a one-off quick-stop) is not kept.
    pub fn framed(&mut self, message: &Message, sequence: u64) {
        let Message::Command { code, .. } = message else { return };
        let Some(p) = self.pending.iter_mut().find(|p| p.command as u8 == *code && p.unframed > 0) else { return };
        p.unframed -= 1;
        if p.framed < COPIES {
            p.sequences[p.framed] = sequence;
            p.framed += 1;
        }
    }

    /// An acknowledgement of the frame `sequence`, carrying command `code`:
    /// the command it answers, no longer waited for; `None` for an answer
    /// to nothing waited for (a copy whose first answer was taken, a command
    /// replaced or cancelled since, or one never sent).
    pub fn answer(&mut self, sequence: u64, code: u8) -> Option<Command> {
        let command = command(code)?;
        let i =
            self.pending.iter().position(|p| p.command == command && p.sequences[..p.framed].contains(&sequence))?;
        Some(self.pending.remove(i).command)
    }

    /// Forget every command waited for: a stop (whose own quick-stop is sent
    /// after), a link lost.
    pub fn clear(&mut self) {
        self.pending.clear();
    }

    /// Forget `command`, if it is waited for.
    pub fn cancel(&mut self, command: Command) {
        self.pending.retain(|p| p.command != command);
    }

    pub fn is_empty(&self) -> bool {
        self.pending.is_empty()
    }

    pub fn awaits(&self, command: Command) -> bool {
        self.pending.iter().any(|p| p.command == command)
    }

    /// The oldest command unanswered for `COMMAND_TIMEOUT`, no longer waited for.
    pub fn expired(&mut self, now: f64) -> Option<Command> {
        let i = self.pending.iter().position(|p| now - p.first > COMMAND_TIMEOUT)?;
        Some(self.pending.remove(i).command)
    }

    /// Copies due again by `now`, appended to `out`.
    pub fn due(&mut self, now: f64, out: &mut Vec<Message>) {
        for p in &mut self.pending {
            if now - p.last >= RESEND - 1e-9 {
                p.last = now;
                p.unframed += 1;
                out.push(Message::command(p.command, p.argument));
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_answer_completes_only_the_command_whose_frame_it_names() {
        let mut c = Commands::default();
        let m = c.send(Command::Enable, 0, 0.0);
        c.framed(&m, 10);
        // The enable is replaced by a new one before its answer comes.
        let m = c.send(Command::Enable, 0, 0.1);
        c.framed(&m, 20);
        assert_eq!(c.answer(10, Command::Enable as u8), None, "the old enable's late answer");
        assert!(c.awaits(Command::Enable));
        assert_eq!(c.answer(20, Command::Disable as u8), None, "another command's code");
        assert_eq!(c.answer(20, Command::Enable as u8), Some(Command::Enable));
        assert!(!c.awaits(Command::Enable));
        assert_eq!(c.answer(20, Command::Enable as u8), None, "a second answer to the same frame");
    }

    #[test]
    fn copies_are_sent_every_resend_and_any_copy_answers() {
        let mut c = Commands::default();
        let m = c.send(Command::SetZero, 0, 0.0);
        c.framed(&m, 1);
        let mut out = Vec::new();
        c.due(0.02, &mut out);
        assert!(out.is_empty(), "not due before 50 ms");
        c.due(0.05, &mut out);
        assert_eq!(out, vec![Message::command(Command::SetZero, 0)]);
        c.framed(&out[0], 7);
        assert_eq!(c.answer(7, Command::SetZero as u8), Some(Command::SetZero));
        assert_eq!(c.answer(1, Command::SetZero as u8), None, "the first copy's answer, after the second's");
    }

    #[test]
    fn a_clear_leaves_nothing_to_send_again_and_nothing_to_complete() {
        let mut c = Commands::default();
        let m = c.send(Command::Enable, 0, 0.0);
        c.framed(&m, 3);
        c.clear();
        let mut out = Vec::new();
        c.due(1.0, &mut out);
        assert!(out.is_empty());
        assert_eq!(c.answer(3, Command::Enable as u8), None);
        assert_eq!(c.expired(1.0), None);
    }

    #[test]
    fn a_command_unanswered_for_the_timeout_expires_once() {
        let mut c = Commands::default();
        c.send(Command::ClearFault, 0, 0.0);
        assert_eq!(c.expired(COMMAND_TIMEOUT), None);
        assert_eq!(c.expired(COMMAND_TIMEOUT + 0.001), Some(Command::ClearFault));
        assert_eq!(c.expired(1.0), None);
    }
}
