//! Cut paths and operation sequences: what the arms are to do, in order, read
//! from a sequence file (TOML), a plain waypoint list (CSV) or a subset of
//! G-code, and planned (`plan`) before anything moves.

mod csv;
mod file;
mod gcode;
pub mod plan;
pub mod timing;

use crate::math::Vec3;
use std::path::Path;

pub use plan::{Failure, Plan, PlanPoint, Planner};

/// A sequence, whatever file it came from.
#[derive(Debug, Clone, PartialEq)]
pub struct Sequence {
    pub name: String,
    /// The file it was read from, for messages.
    pub source: String,
    /// The direction the spindle axis must keep during cuts (unit), if given.
    pub tool_axis: Option<Vec3>,
    pub cut_depth: f64,
    /// Largest tip deviation from the drawn path between waypoints, mm: during
    /// cuts, and elsewhere.
    pub cut_tolerance: f64,
    pub tolerance: f64,
    pub stages: Vec<Stage>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Motion {
    Approach,
    Cut,
    Exit,
    Return,
    Move,
}

impl Motion {
    pub fn name(self) -> &'static str {
        match self {
            Motion::Approach => "approach",
            Motion::Cut => "cut",
            Motion::Exit => "exit",
            Motion::Return => "return",
            Motion::Move => "move",
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Act {
    GripperOpen,
    GripperClose,
    SpindleOn { rpm: f64 },
    SpindleOff,
    Dwell { seconds: f64 },
}

impl Act {
    pub fn describe(self) -> String {
        match self {
            Act::GripperOpen => "open the gripper".into(),
            Act::GripperClose => "close the gripper".into(),
            Act::SpindleOn { rpm } => format!("spindle on at {rpm:.0} rpm"),
            Act::SpindleOff => "spindle off".into(),
            Act::Dwell { seconds } => format!("dwell {seconds} s"),
        }
    }
}

#[derive(Debug, Clone, PartialEq)]
pub enum StageKind {
    Motion {
        motion: Motion,
        arm: String,
        /// mm/s along the path.
        feed: f64,
        waypoints: Vec<Waypoint>,
        /// End at the arm's home shape (after any waypoints).
        home: bool,
    },
    Action(Act),
}

#[derive(Debug, Clone, PartialEq)]
pub struct Stage {
    pub kind: StageKind,
    /// The line the stage starts at in its file.
    pub line: usize,
}

impl Stage {
    pub fn name(&self) -> String {
        match &self.kind {
            StageKind::Motion { motion, arm, .. } => format!("{} ({arm} arm)", motion.name()),
            StageKind::Action(act) => act.describe(),
        }
    }
}

/// A point to pass through: the tool point, mm, robot frame, and optionally
/// the tool axis there (else the one before is kept).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Waypoint {
    pub position: Vec3,
    pub axis: Option<Vec3>,
    pub line: usize,
}

/// A sequence file that could not be used: every problem, each with its file,
/// line and what to do.
#[derive(Debug, thiserror::Error)]
pub enum SequenceError {
    #[error("cannot read {path}: {reason}; check the path")]
    Read { path: String, reason: String },
    #[error("{}", .problems.join("\n"))]
    Invalid { problems: Vec<String> },
}

/// Defaults for the files that carry no such settings (CSV, G-code).
#[derive(Debug, Clone)]
pub struct ListOptions {
    pub arm: String,
    /// mm/s: CSV moves, G-code G0 moves.
    pub feed: f64,
    pub rapid: f64,
}

impl Default for ListOptions {
    fn default() -> Self {
        ListOptions { arm: "left".into(), feed: 5.0, rapid: 20.0 }
    }
}

/// The largest sequence file read, bytes: a 10,000-waypoint cut is well under 1 MiB.
pub const MAX_FILE_BYTES: u64 = 64 << 20;

/// A regular file's text, up to `MAX_FILE_BYTES` (a device, a pipe or a huge
/// file is refused rather than read until memory runs out or forever).
fn read_limited(path: &Path) -> Result<String, String> {
    use std::io::Read;
    let file = std::fs::File::open(path).map_err(|e| e.to_string())?;
    let meta = file.metadata().map_err(|e| e.to_string())?;
    if !meta.is_file() {
        return Err("it is not a regular file; give the path of a sequence file".into());
    }
    if meta.len() > MAX_FILE_BYTES {
        return Err(format!(
            "it is {} MiB, more than the {} MiB a sequence may be",
            meta.len() >> 20,
            MAX_FILE_BYTES >> 20
        ));
    }
    let mut text = String::new();
    file.take(MAX_FILE_BYTES + 1).read_to_string(&mut text).map_err(|e| e.to_string())?;
    Ok(text)
}

impl Sequence {
    /// Read a sequence file; the kind follows the extension (`.csv`; `.gcode`,
    /// `.nc`, `.ngc`; anything else is TOML).
    pub fn load(path: &Path, options: &ListOptions) -> Result<Sequence, SequenceError> {
        let shown = path.display().to_string();
        let text = read_limited(path).map_err(|reason| SequenceError::Read { path: shown.clone(), reason })?;
        let extension = path.extension().and_then(|e| e.to_str()).unwrap_or("").to_ascii_lowercase();
        match extension.as_str() {
            "csv" => csv::read(&text, &shown, options),
            "gcode" | "nc" | "ngc" | "g" => gcode::read(&text, &shown, options),
            _ => file::read(&text, &shown),
        }
    }

    pub fn from_toml(text: &str, source: &str) -> Result<Sequence, SequenceError> {
        file::read(text, source)
    }

    pub fn from_csv(text: &str, source: &str, options: &ListOptions) -> Result<Sequence, SequenceError> {
        csv::read(text, source, options)
    }

    pub fn from_gcode(text: &str, source: &str, options: &ListOptions) -> Result<Sequence, SequenceError> {
        gcode::read(text, source, options)
    }

    /// Whether a file looks like a sequence (for `tendon check`).
    pub fn is_sequence_file(path: &Path, text: &str) -> bool {
        let extension = path.extension().and_then(|e| e.to_str()).unwrap_or("").to_ascii_lowercase();
        matches!(extension.as_str(), "csv" | "gcode" | "nc" | "ngc" | "g")
            || text.lines().any(|l| l.trim_start().starts_with("[[stages]]"))
    }

    /// A list read from CSV or G-code: no tool axis or cut depth of its own.
    fn list(source: &str, stages: Vec<Stage>) -> Sequence {
        Sequence {
            name: source.to_string(),
            source: source.to_string(),
            tool_axis: None,
            cut_depth: 0.0,
            cut_tolerance: DEFAULT_CUT_TOLERANCE,
            tolerance: DEFAULT_TOLERANCE,
            stages,
        }
    }
}

pub const DEFAULT_CUT_TOLERANCE: f64 = 0.05;
pub const DEFAULT_TOLERANCE: f64 = 1.0;

/// A finite, non-zero direction, made unit; `None` otherwise.
fn unit(v: Vec3) -> Option<Vec3> {
    let n = v.norm();
    (n.is_finite() && n > 1e-9).then(|| v / n)
}
