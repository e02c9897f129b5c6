//! The profile as it is written in TOML, before validation. Every value that
//! validation can refuse keeps its span, so that the refusal can name the line.

use serde::Deserialize;
use toml::Spanned;

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawProfile {
    pub name: Spanned<String>,
    #[serde(default)]
    pub description: String,
    pub cable_hole_diameter_mm: Spanned<f64>,
    pub clearance_margin_mm: Spanned<f64>,
    pub arms: Spanned<Vec<Spanned<RawArm>>>,
    pub motors: Spanned<Vec<Spanned<RawMotor>>>,
    pub gripper: Option<Spanned<RawGripper>>,
    pub spindle: Option<Spanned<RawSpindle>>,
    pub drives: Spanned<RawDrives>,
    pub warnings: Spanned<RawWarnings>,
    pub dynamixel: Option<Spanned<RawDynamixel>>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawArm {
    pub name: Spanned<String>,
    pub tool: Spanned<RawTool>,
    pub base: RawFrame,
    pub tool_frame: RawFrame,
    pub tool_radius_mm: Spanned<f64>,
    pub home_deg: Option<Spanned<Vec<f64>>>,
    pub sections: Spanned<Vec<Spanned<RawSection>>>,
}

#[derive(Debug, Deserialize, Clone, Copy, PartialEq, Eq)]
#[serde(rename_all = "lowercase")]
pub enum RawTool {
    Grinder,
    Gripper,
    None,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawFrame {
    pub position_mm: Spanned<[f64; 3]>,
    #[serde(default = "zero_rpy")]
    pub rpy_deg: Spanned<[f64; 3]>,
}

fn zero_rpy() -> Spanned<[f64; 3]> {
    Spanned::new(0..0, [0.0; 3])
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawSection {
    pub length_mm: Spanned<f64>,
    pub segments: Spanned<i64>,
    pub disk_diameter_mm: Spanned<f64>,
    pub hinge_width_mm: Spanned<f64>,
    pub hinge_thickness_mm: Spanned<f64>,
    pub theta_max_deg: Spanned<f64>,
    pub cable_radius_mm: Spanned<f64>,
    pub cable_angles_deg: Spanned<Vec<f64>>,
    pub cable_motors: Spanned<Vec<i64>>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawMotor {
    pub id: Spanned<i64>,
    pub drum_radius_mm: Spanned<f64>,
    pub counts_per_rev: Spanned<i64>,
    pub direction: Spanned<i64>,
    pub travel_mm: Spanned<[f64; 2]>,
    pub speed_mm_s: Spanned<f64>,
    pub accel_mm_s2: Spanned<f64>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawGripper {
    pub arm: Spanned<String>,
    pub motor: Spanned<i64>,
    pub open_mm: Spanned<f64>,
    pub closed_mm: Spanned<f64>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawSpindle {
    pub arm: Spanned<String>,
    pub motor: Spanned<i64>,
    pub max_rpm: Spanned<f64>,
    pub accel_rpm_s: Spanned<f64>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawDrives {
    pub continuous_current_ma: Spanned<f64>,
    pub following_error_mm: Spanned<f64>,
    pub ambient_degc: Spanned<f64>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawWarnings {
    pub temperature_degc: Spanned<f64>,
    pub current_ma: Spanned<f64>,
    pub following_error_mm: Spanned<f64>,
    pub travel_percent: Spanned<f64>,
    pub bend_percent: Spanned<f64>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawDynamixel {
    pub return_delay_us: Spanned<i64>,
    pub bus_watchdog_ms: Spanned<i64>,
    pub servos: Spanned<Vec<Spanned<RawServo>>>,
    pub spindle: Option<Spanned<RawSpindleServo>>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawServo {
    pub motor: Spanned<i64>,
    pub id: Spanned<i64>,
    pub model: Spanned<String>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawSpindleServo {
    pub id: Spanned<i64>,
    pub model: Spanned<String>,
    pub gear_ratio: Spanned<f64>,
}
