//! What the console says to the operator, with its severity: given once, where
//! the words are made, and read from there by the screen (its colour), the
//! recording (the log record's level), the report (faults and refusals) and
//! the viewers' log (its level). Nobody guesses it again from the words.

use serde::{Deserialize, Serialize};

/// How much a message matters.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Default, Serialize, Deserialize, schemars::JsonSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum Severity {
    /// An answer, a question, progress: nothing is wrong.
    #[default]
    Info,
    /// Something was refused or needs the operator's attention; nothing stopped.
    Warning,
    /// The robot was stopped, halted or disarmed by something other than the
    /// operator's own disarm, or a fault: what a safety review reads first.
    Fault,
}

impl Severity {
    /// The severity of a message in a recording made before severities were
    /// recorded, read from its words as those versions' report did: only
    /// for such recordings.
    pub fn of_old_words(text: &str) -> Severity {
        if text.contains("refused") || text.starts_with("cannot") || text.contains("FAILED") {
            Severity::Warning
        } else if text.contains("fault") || text.contains("STOP") || text.contains("halted") {
            Severity::Fault
        } else {
            Severity::Info
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Severity::Info => "info",
            Severity::Warning => "warning",
            Severity::Fault => "fault",
        }
    }
}

/// A message as it was said.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Said {
    pub severity: Severity,
    pub text: String,
}

impl Said {
    pub fn new(severity: Severity, text: impl Into<String>) -> Said {
        Said { severity, text: text.into() }
    }

    pub fn as_str(&self) -> &str {
        &self.text
    }
}

/// Read as its words, wherever only the words matter.
impl std::ops::Deref for Said {
    type Target = str;

    fn deref(&self) -> &str {
        &self.text
    }
}

impl std::fmt::Display for Said {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.text)
    }
}

impl PartialEq<str> for Said {
    fn eq(&self, other: &str) -> bool {
        self.text == other
    }
}

impl PartialEq<&str> for Said {
    fn eq(&self, other: &&str) -> bool {
        self.text == *other
    }
}
