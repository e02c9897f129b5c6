//! Why a profile was refused: the file, the line, the field, and what to do.

use std::fmt;

/// A profile that could not be used.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ProfileError {
    #[error("cannot read profile {path}: {reason}; check the path, or leave out --profile to use the built-in one")]
    Read { path: String, reason: String },
    /// TOML syntax, a misspelt or missing field, a value of the wrong type.
    #[error("{path}:{line}:{column}: {message}")]
    Syntax { path: String, line: usize, column: usize, message: String },
    /// Well-formed TOML describing a robot that cannot exist or cannot be driven.
    #[error("{}", Invalid::list(path, problems))]
    Invalid { path: String, problems: Vec<Invalid> },
}

impl ProfileError {
    /// The validation problems, empty for read and syntax errors.
    pub fn problems(&self) -> &[Invalid] {
        match self {
            ProfileError::Invalid { problems, .. } => problems,
            _ => &[],
        }
    }
}

/// One refused value.
#[derive(Debug, Clone, PartialEq)]
pub struct Invalid {
    pub line: usize,
    pub column: usize,
    /// Where the value sits, as a reader of the file finds it: `arm "left" / section 2 / length_mm`.
    pub field: String,
    pub problem: Problem,
}

impl Invalid {
    fn list(path: &str, problems: &[Invalid]) -> String {
        let lines: Vec<String> =
            problems.iter().map(|p| format!("{path}:{}:{}: {}: {}", p.line, p.column, p.field, p.problem)).collect();
        lines.join("\n")
    }
}

/// What is wrong with a value, with the numbers that show it.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub enum Problem {
    Empty,
    NotFinite,
    NotPositive {
        value: f64,
        unit: &'static str,
    },
    OutOfRange {
        value: f64,
        min: f64,
        max: f64,
        unit: &'static str,
    },
    WrongCount {
        expected: usize,
        found: usize,
        what: &'static str,
    },
    CablesNotEvenlySpaced {
        angles_deg: Vec<f64>,
    },
    DuplicateArm {
        name: String,
    },
    UnknownArm {
        name: String,
        known: Vec<String>,
    },
    WrongTool {
        arm: String,
        carries: String,
        needs: String,
    },
    DuplicateMotorId {
        motor: i64,
    },
    MotorIdBeyondPack {
        motor: i64,
        max: usize,
    },
    UnknownMotor {
        motor: i64,
    },
    MotorUsedTwice {
        motor: i64,
        first: String,
    },
    MotorUnused {
        motor: i64,
    },
    NotADirection {
        value: i64,
    },
    TravelExcludesStraight {
        min: f64,
        max: f64,
    },
    TravelBeyondCounts {
        counts: f64,
        max: f64,
    },
    HoleOutsideDisk {
        reach_mm: f64,
        disk_radius_mm: f64,
        section: usize,
    },
    HolesOverlap {
        other: String,
        section: usize,
        distance_mm: f64,
        minimum_mm: f64,
    },
    DisksTouch {
        per_segment_deg: f64,
        touch_deg: f64,
        segments: i64,
    },
    /// A warning level at or past the fault (or limit) it warns of.
    UnknownServoModel {
        name: String,
        known: Vec<String>,
    },
    DuplicateServoId {
        id: i64,
    },
    MotorWithoutServo {
        motor: i64,
    },
    CountsNotTheServos {
        counts: u32,
        servo: u32,
        model: &'static str,
    },
    ServoUnitsTooCoarse {
        model: &'static str,
        speed_units: u32,
        accel_units: u32,
    },
    ServoTooSlow {
        model: &'static str,
        rpm: f64,
        no_load_rpm: f64,
    },
    NotAMultiple {
        value: i64,
        step: i64,
        unit: &'static str,
    },
    WarningNotBelowFault {
        value: f64,
        fault: f64,
        unit: &'static str,
        fault_name: String,
    },
}

impl fmt::Display for Problem {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        use Problem::*;
        match self {
            Empty => write!(f, "is empty; give it a name"),
            UnknownServoModel { name, known } => write!(
                f,
                "names servo model \"{name}\", which this program does not know; use one of {}",
                known.join(", ")
            ),
            DuplicateServoId { id } => {
                write!(
                    f,
                    "servo id {id} is used twice on the bus; give each servo its own id (set it with DYNAMIXEL Wizard)"
                )
            }
            MotorWithoutServo { motor } => write!(
                f,
                "motor {motor} has no servo; add {{ motor = {motor}, id = ..., model = ... }} to the list, or take the motor out of the profile"
            ),
            CountsNotTheServos { counts, servo, model } => write!(
                f,
                "is {counts}, but its servo, a {model}, counts {servo} per revolution; set counts_per_rev = {servo} in this motor's entry of motors"
            ),
            ServoUnitsTooCoarse { model, speed_units, accel_units } => write!(
                f,
                "the motor's speed or acceleration limit is so low that a {model}'s whole units ({speed_units} of velocity, {accel_units} of acceleration) fall more than 3 % below it; raise speed_mm_s or accel_mm_s2, or use a larger drum"
            ),
            ServoTooSlow { model, rpm, no_load_rpm } => write!(
                f,
                "asks a {model} for {rpm:.1} rpm, beyond its no-load speed of {no_load_rpm} rpm; lower the speed limit, use a smaller drum or a faster model"
            ),
            NotAMultiple { value, step, unit } => {
                write!(f, "is {value} {unit}; the servos take it in steps of {step} {unit}: write a multiple of {step}")
            }
            NotFinite => write!(f, "is not a finite number; write a plain decimal value"),
            NotPositive { value, unit } => write!(f, "is {value} {unit}; it must be greater than zero"),
            OutOfRange { value, min, max, unit } => {
                write!(f, "is {value} {unit}; it must lie between {min} and {max} {unit}")
            }
            WrongCount { expected, found, what } => {
                write!(f, "has {found} {what}; it needs exactly {expected}")
            }
            CablesNotEvenlySpaced { angles_deg } => write!(
                f,
                "angles {angles_deg:?} degrees are not 120 degrees apart; the three cables of a section must be evenly spaced"
            ),
            DuplicateArm { name } => write!(f, "arm name \"{name}\" is used twice; give each arm its own name"),
            UnknownArm { name, known } => {
                write!(
                    f,
                    "names arm \"{name}\", but the profile's arms are {}; use one of those names",
                    known.join(", ")
                )
            }
            WrongTool { arm, carries, needs } => {
                write!(f, "arm \"{arm}\" carries {carries}, not {needs}; name the arm that carries the {needs}")
            }
            DuplicateMotorId { motor } => write!(f, "motor {motor} is listed twice; each id must appear once"),
            MotorIdBeyondPack { motor, max } => write!(
                f,
                "is {motor}; position motors are numbered 1 to {max}, their places in the pack's setpoint (docs/protocol.md); the spindle's motor goes under [spindle] only"
            ),
            UnknownMotor { motor } => {
                write!(f, "motor {motor} is not in the motor map; add it under [[motors]] or fix the id")
            }
            MotorUsedTwice { motor, first } => {
                write!(f, "motor {motor} already drives {first}; two cables cannot share one motor")
            }
            MotorUnused { motor } => {
                write!(f, "motor {motor} drives nothing; assign it to a cable or the gripper, or remove it")
            }
            NotADirection { value } => write!(f, "is {value}; the direction sign must be 1 or -1"),
            TravelExcludesStraight { min, max } => write!(
                f,
                "is [{min}, {max}] mm; it must run from a negative minimum to a positive maximum, because 0 is the zero pose (the straight arm)"
            ),
            TravelBeyondCounts { counts, max } => write!(
                f,
                "reaches {counts:.0} encoder counts, beyond the {max:.0} a motor position can hold; shorten the travel, or check counts_per_rev and drum_radius_mm"
            ),
            HoleOutsideDisk { reach_mm, disk_radius_mm, section } => write!(
                f,
                "cable holes reach {reach_mm:.2} mm from the centre, beyond the {disk_radius_mm} mm disk radius of section {section}; reduce the cable radius"
            ),
            HolesOverlap { other, section, distance_mm, minimum_mm } => write!(
                f,
                "a hole overlaps the hole of {other} in the disks of section {section} ({distance_mm:.2} mm apart, at least {minimum_mm} mm needed); change the cable angles or radii"
            ),
            DisksTouch { per_segment_deg, touch_deg, segments } => write!(
                f,
                "bending {per_segment_deg:.2} degrees per segment ({segments} segments) makes neighbouring disks touch at {touch_deg:.2} degrees; lower theta_max_deg, use more segments, or check the disk diameter and length"
            ),
            WarningNotBelowFault { value, fault, unit, fault_name } => write!(
                f,
                "is {value} {unit}, not below the {fault} {unit} {fault_name} it warns of; a warning must come first: set it lower"
            ),
        }
    }
}
