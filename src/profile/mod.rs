//! A robot profile: the arms, their sections and cables, and the motor map.
//!
//! Read in two steps: `raw` is the TOML as written (with spans), `validate`
//! turns it into the types below or refuses it with the line and the field.
//! Files hold degrees and millimetres; these types hold radians and millimetres.

mod error;
mod raw;
mod validate;

pub use error::{Invalid, Problem, ProfileError};

use crate::math::Pose;
use crate::shape::{ArmShape, CABLES, SECTIONS};
use nalgebra::Vector2;
use std::path::Path;

/// The default profile, the reference prototype, built into the binary so that
/// `tendon` runs from any directory.
pub const BUILTIN_NAME: &str = "built-in copy of profiles/ma2023.toml";
pub const BUILTIN_TEXT: &str = include_str!("../../profiles/ma2023.toml");

/// A motor's number in the motor map (the pack's numbering, from 1).
pub type MotorId = u8;

#[derive(Debug, Clone)]
pub struct Profile {
    pub name: String,
    pub description: String,
    /// Where it was read from, for messages.
    pub source: String,
    /// Diameter of every cable hole, for the overlap check.
    pub cable_hole_diameter: f64,
    /// Least gap kept between the disks of the two arms, mm.
    pub clearance_margin: f64,
    pub arms: Vec<Arm>,
    /// Position-controlled motors (cables and gripper), by ascending id.
    pub motors: Vec<Motor>,
    pub gripper: Option<Gripper>,
    pub spindle: Option<Spindle>,
    pub drives: Drives,
    pub warnings: Warnings,
    /// How the motors are wired to a DYNAMIXEL bus, if they are.
    pub dynamixel: Option<Dynamixel>,
}

/// The motors as DYNAMIXEL servos on one Protocol 2.0 bus (`tendon pack
/// --bus dynamixel:...`).
#[derive(Debug, Clone, PartialEq)]
pub struct Dynamixel {
    /// Every position motor's servo, by ascending motor id.
    pub servos: Vec<Servo>,
    /// The spindle as a servo in velocity mode, or not on the bus.
    pub spindle: Option<SpindleServo>,
    /// Each servo's Return Delay Time, us (2 us units, 0 to 508).
    pub return_delay_us: u32,
    /// Each servo's Bus Watchdog, ms (20 ms units, 20 to 2540): a servo that
    /// hears nothing for this long stops by itself.
    pub bus_watchdog_ms: u32,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Servo {
    pub motor: MotorId,
    /// Its id on the bus, 0 to 252.
    pub id: u8,
    pub model: &'static crate::dynamixel::models::Model,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SpindleServo {
    pub id: u8,
    pub model: &'static crate::dynamixel::models::Model,
    /// Spindle rpm per servo rpm (a step-up belt or gear).
    pub gear_ratio: f64,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Tool {
    Grinder,
    Gripper,
    None,
}

impl Tool {
    pub fn name(self) -> &'static str {
        match self {
            Tool::Grinder => "grinder",
            Tool::Gripper => "gripper",
            Tool::None => "no tool",
        }
    }
}

#[derive(Debug, Clone)]
pub struct Arm {
    pub name: String,
    pub tool: Tool,
    /// The arm's base in the robot frame (seed eq. 4, T0).
    pub t_robot_base: Pose,
    /// The tool point in the frame of the tip section's last disk.
    pub t_tip_tool: Pose,
    /// Radius of the tool's body, from the last disk to the tool point, for the
    /// clearance between the arms.
    pub tool_radius: f64,
    /// Base to tip.
    pub sections: [Section; SECTIONS],
    /// The nine cables: the base section's three, then the middle's, then the tip's.
    pub cables: [Cable; CABLES],
    pub home: ArmShape,
}

#[derive(Debug, Clone, Copy)]
pub struct Section {
    /// Length along the backbone when straight, mm.
    pub length: f64,
    /// Number of identical disk segments (seed eq. 1: each bends theta / n).
    pub segments: u32,
    pub disk_radius: f64,
    pub hinge_width: f64,
    pub hinge_thickness: f64,
    /// Bending limit, rad: theta in [0, theta_max].
    pub theta_max: f64,
}

impl Section {
    /// Disk pitch d = L / n.
    pub fn pitch(&self) -> f64 {
        self.length / f64::from(self.segments)
    }
}

#[derive(Debug, Clone, Copy)]
pub struct Cable {
    /// The section this cable ends at (0 = base); it runs through all sections below too.
    pub section: usize,
    /// Pitch radius of its hole, mm.
    pub radius: f64,
    /// Angle of its hole in the disk's xy plane, rad.
    pub angle: f64,
    /// (cos angle, sin angle), kept because every cable length needs it.
    pub direction: Vector2<f64>,
    pub motor: MotorId,
}

impl Cable {
    pub fn new(section: usize, radius: f64, angle: f64, motor: MotorId) -> Self {
        Cable { section, radius, angle, direction: Vector2::new(angle.cos(), angle.sin()), motor }
    }
}

#[derive(Debug, Clone, Copy)]
pub struct Motor {
    pub id: MotorId,
    pub drum_radius: f64,
    pub counts_per_rev: u32,
    /// +1 or -1: the sign of the encoder count when the drum pays cable out.
    pub direction: f64,
    /// Allowed change of cable length from straight, mm: [min, max], min < 0 < max.
    pub travel: [f64; 2],
    /// Largest cable speed, mm/s.
    pub speed_limit: f64,
    /// Largest cable acceleration, mm/s^2: what the console plans every move
    /// within, and no more than the pack's own ramp.
    pub accel_limit: f64,
}

#[derive(Debug, Clone)]
pub struct Gripper {
    pub arm: String,
    pub motor: MotorId,
    /// Cable travel of the gripper motor, mm, at open and closed.
    pub open: f64,
    pub closed: f64,
}

#[derive(Debug, Clone)]
pub struct Spindle {
    pub arm: String,
    pub motor: MotorId,
    pub max_rpm: f64,
    /// The drive's spin-up and spin-down ramp, rpm/s.
    pub accel_rpm_s: f64,
}

/// What the drives are set to that the wire does not carry: the fault levels
/// the console measures a motor's current and following error against, and
/// the temperature its windings start from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Drives {
    /// The motors' rated continuous current, mA: the drives fault
    /// (over-current) when the current's RMS stays above it, and a winding
    /// carrying it settles at the over-temperature limit.
    pub continuous_current_ma: f64,
    /// A following error beyond this faults the motor, mm of cable.
    pub following_error_mm: f64,
    /// The windings' temperature when cold, degrees C.
    pub ambient_degc: f64,
}

/// Where the console starts to warn, each below the fault or limit it warns of.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Warnings {
    pub temperature_degc: f64,
    /// Of the current's RMS, mA.
    pub current_ma: f64,
    pub following_error_mm: f64,
    /// Fractions (0 to 1) of each motor's travel and each section's bending limit.
    pub travel: f64,
    pub bend: f64,
}

impl Profile {
    /// Read and validate a profile file.
    pub fn load(path: &Path) -> Result<Self, ProfileError> {
        Self::load_with_text(path).map(|(profile, _)| profile)
    }

    /// `load`, keeping the text that was validated (read once: a recording
    /// holds exactly the profile the session ran with).
    pub fn load_with_text(path: &Path) -> Result<(Self, String), ProfileError> {
        let shown = path.display().to_string();
        let text = std::fs::read_to_string(path)
            .map_err(|e| ProfileError::Read { path: shown.clone(), reason: read_failure(&e) })?;
        Ok((Self::from_toml(&text, &shown)?, text))
    }

    /// The built-in reference profile.
    pub fn builtin() -> Result<Self, ProfileError> {
        Self::from_toml(BUILTIN_TEXT, BUILTIN_NAME)
    }

    /// `load` for a path given, `builtin` otherwise.
    pub fn load_or_builtin(path: Option<&Path>) -> Result<Self, ProfileError> {
        Self::load_or_builtin_with_text(path).map(|(profile, _)| profile)
    }

    /// `load_or_builtin` with the text that was validated.
    pub fn load_or_builtin_with_text(path: Option<&Path>) -> Result<(Self, String), ProfileError> {
        match path {
            Some(path) => Self::load_with_text(path),
            None => Ok((Self::builtin()?, BUILTIN_TEXT.to_string())),
        }
    }

    /// Validate profile text; `source` names it in messages.
    pub fn from_toml(text: &str, source: &str) -> Result<Self, ProfileError> {
        let raw: raw::RawProfile = toml::from_str(text).map_err(|e| {
            let (line, column) = e.span().map(|s| line_column(text, s.start)).unwrap_or((0, 0));
            ProfileError::Syntax {
                path: source.to_string(),
                line,
                column,
                message: syntax_message(e.message(), text, line),
            }
        })?;
        let profile = validate::validate(raw, text, source)?;
        tracing::debug!(profile = %profile.name, source, "profile loaded");
        Ok(profile)
    }

    pub fn arm(&self, name: &str) -> Option<&Arm> {
        self.arms.iter().find(|a| a.name == name)
    }

    pub fn arm_names(&self) -> Vec<String> {
        self.arms.iter().map(|a| a.name.clone()).collect()
    }

    pub fn motor(&self, id: MotorId) -> Option<&Motor> {
        self.motors.iter().find(|m| m.id == id)
    }
}

/// Why a file could not be read, in words rather than an OS error number.
fn read_failure(e: &std::io::Error) -> String {
    use std::io::ErrorKind::*;
    match e.kind() {
        NotFound => "there is no such file".into(),
        PermissionDenied => "permission denied".into(),
        IsADirectory => "it is a directory, not a file".into(),
        InvalidData => "it is not UTF-8 text".into(),
        _ => e.to_string(),
    }
}

/// The TOML parser's message in an engineer's words, with the offending line.
fn syntax_message(message: &str, text: &str, line: usize) -> String {
    let message = message
        .trim()
        .replace("expected f64", "expected a number")
        .replace("expected i64", "expected a whole number")
        .replace("expected u8", "expected a whole number");
    let message = if message.starts_with("unknown field") { format!("{message}; check the spelling") } else { message };
    let message = match message.strip_prefix("missing field `").and_then(|rest| rest.split('`').next()) {
        Some(field) => match what_to_write(field) {
            Some(hint) => format!("{message}; {hint}"),
            None => message,
        },
        None => message,
    };
    match text.lines().nth(line.saturating_sub(1)).map(str::trim) {
        Some(source) if !source.is_empty() => format!("{message} (in `{source}`)"),
        _ => message,
    }
}

/// For a field that older profiles lack, what it is and what to write.
fn what_to_write(field: &str) -> Option<&'static str> {
    match field {
        "accel_mm_s2" => Some(
            "add each motor's largest cable acceleration in mm/s^2, no more than the pack's own ramp (e.g. 10 x speed_mm_s: full speed in 0.1 s)",
        ),
        "drives" => Some(
            "add a [drives] table with the drives' continuous_current_ma, following_error_mm (their fault levels) and the windings' cold ambient_degc (see profiles/ma2023.toml)",
        ),
        "warnings" => Some(
            "add a [warnings] table with temperature_degc, current_ma, following_error_mm, travel_percent and bend_percent, each below the fault it warns of (see profiles/ma2023.toml)",
        ),
        "accel_rpm_s" => Some(
            "add the spindle drive's spin-up and spin-down ramp in rpm/s under [spindle], as set in the drive (e.g. max_rpm / 4: full speed in 4 s)",
        ),
        _ => None,
    }
}

/// 1-based line and column of a byte offset.
pub(crate) fn line_column(text: &str, offset: usize) -> (usize, usize) {
    let offset = offset.min(text.len());
    let before = &text.as_bytes()[..offset];
    let line = before.iter().filter(|&&b| b == b'\n').count() + 1;
    let line_start = before.iter().rposition(|&b| b == b'\n').map_or(0, |i| i + 1);
    let column = String::from_utf8_lossy(&before[line_start..]).chars().count() + 1;
    (line, column)
}
