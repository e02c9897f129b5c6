//! `tendon ik`: the incremental solver from a start shape to one target.

use super::fk::parse_angles;
use super::report::{FkReport, SectionShape};
use crate::ik::{Mode, Obstacle, Request, Settings, Target, solve};
use crate::kinematics::tool_pose;
use crate::math::{Rotation, Vec3, deg, rad};
use crate::motors::arm_motors;
use crate::profile::{Arm, Profile, Tool};
use crate::shape::{ArmShape, SECTION_NAMES, SECTIONS};
use anyhow::{Context, anyhow, bail};
use clap::Args;
use serde::Serialize;
use std::path::PathBuf;
use std::process::ExitCode;

/// Exit code when the solver stopped short of the target (the answer is still printed).
pub const NOT_REACHED: u8 = 3;

/// A target farther than this from the origin in any axis is a typing mistake.
const MAX_REACH_MM: f64 = 10_000.0;

#[derive(Debug, Args)]
pub struct IkArgs {
    /// Which arm (as named in the profile: left, right).
    #[arg(long)]
    pub arm: String,
    /// Target in the robot frame: X,Y,Z in mm, then optionally RX,RY,RZ: the
    /// orientation as a rotation vector in degrees, or in axis mode the tool axis
    /// direction. Without them the start's orientation (or axis) is kept.
    #[arg(long, allow_hyphen_values = true, value_name = "X,Y,Z[,RX,RY,RZ]")]
    pub target: String,
    /// pose (6 constraints), axis (position + tool axis, roll free), position, or
    /// planar (every phi at 0 or 180 degrees). Default: axis for a grinder, pose otherwise.
    #[arg(long)]
    pub mode: Option<String>,
    /// Start shape in degrees, base section first: T1,P1,T2,P2,T3,P3 (default: the profile's home shape).
    #[arg(long, allow_hyphen_values = true, value_name = "T1,P1,T2,P2,T3,P3")]
    pub from: Option<String>,
    /// Robot profile (TOML); default: the built-in profiles/ma2023.toml.
    #[arg(long, value_name = "FILE")]
    pub profile: Option<PathBuf>,
    /// Print one JSON object instead of text.
    #[arg(long)]
    pub json: bool,
}

#[derive(Debug, Serialize)]
pub struct IkReport {
    pub mode: &'static str,
    pub reached: bool,
    /// Why the target was not reached ("tip section at bending limit"), or null.
    pub reason: Option<String>,
    pub iterations: usize,
    pub convex_steps: usize,
    pub time_us: f64,
    pub position_error_mm: f64,
    pub rotation_error_deg: f64,
    pub target: TargetOut,
    /// The start shape.
    pub from: Vec<SectionShape>,
    /// The answer: shape, tip, cables, geometry, as `tendon fk` prints them.
    #[serde(flatten)]
    pub result: FkReport,
}

#[derive(Debug, Serialize)]
pub struct TargetOut {
    pub position_mm: [f64; 3],
    /// Pose and planar modes: the orientation as a rotation vector, degrees.
    pub rotation_vector_deg: [f64; 3],
    /// The tool axis asked for (unit vector).
    pub axis: [f64; 3],
}

pub fn run(args: &IkArgs) -> anyhow::Result<ExitCode> {
    let profile = Profile::load_or_builtin(args.profile.as_deref())?;
    let Some(arm) = profile.arm(&args.arm) else {
        bail!("--arm: no arm named \"{}\"; this profile's arms are {}", args.arm, profile.arm_names().join(", "));
    };
    let mode = match &args.mode {
        Some(m) => m.parse::<Mode>().map_err(|e| anyhow!("--mode: {e}"))?,
        None if arm.tool == Tool::Grinder => Mode::Axis,
        None => Mode::Pose,
    };
    let start = match &args.from {
        Some(text) => shape_in_limits(arm, &parse_angles(text).context("--from")?).context("--from")?,
        None => arm.home,
    };
    let target = parse_target(&args.target, mode, &tool_pose(arm, &start)).context("--target")?;
    let motors =
        arm_motors(&profile, arm).ok_or_else(|| anyhow!("arm \"{}\" has a cable without a motor", arm.name))?;
    // The other arm stands at its home shape, and the solver keeps clear of it.
    let other = profile.arms.iter().find(|a| a.name != arm.name).map(|a| Obstacle { arm: a, shape: a.home });
    let solution = solve(&Request { arm, motors, start, target, mode }, other.as_ref(), &Settings::new(&profile));
    let result = FkReport::new(&profile, arm, &solution.shape)?;
    let report = IkReport {
        mode: mode.name(),
        reached: solution.reached,
        reason: solution.limit.as_ref().map(ToString::to_string),
        iterations: solution.iterations,
        convex_steps: solution.convex_steps,
        time_us: solution.elapsed.as_secs_f64() * 1e6,
        position_error_mm: solution.position_error,
        rotation_error_deg: deg(solution.rotation_error),
        target: TargetOut {
            position_mm: target.position.into(),
            rotation_vector_deg: (target.rotation.scaled_axis() * deg(1.0)).into(),
            axis: target.axis().into(),
        },
        from: FkReport::shape_rows(&start),
        result,
    };
    if args.json {
        super::out(&(serde_json::to_string_pretty(&report)? + "\n"))?;
    } else {
        super::out(&text(&report))?;
    }
    Ok(if solution.reached { ExitCode::SUCCESS } else { ExitCode::from(NOT_REACHED) })
}

fn text(r: &IkReport) -> String {
    let steps = format!("{} iteration{}, {:.0} us", r.iterations, if r.iterations == 1 { "" } else { "s" }, r.time_us);
    let verdict = match &r.reason {
        None => format!("reached ({steps})"),
        Some(reason) => format!("NOT reached: {reason}; the best feasible shape is below ({steps})"),
    };
    let p = r.target.position_mm;
    let a = r.target.axis;
    let v = r.target.rotation_vector_deg;
    let orientation = match r.mode {
        "axis" => format!(", tool axis ({:.4}, {:.4}, {:.4})", a[0], a[1], a[2]),
        "position" => String::new(),
        _ => format!(", rotation vector ({:.3}, {:.3}, {:.3}) degrees", v[0], v[1], v[2]),
    };
    format!(
        "ik ({} mode) to x {:.3} y {:.3} z {:.3} mm{orientation}: {verdict}\n  tip error {} mm, {} degrees\n{}",
        r.mode,
        p[0],
        p[1],
        p[2],
        small(r.position_error_mm),
        small(r.rotation_error_deg),
        r.result.text()
    )
}

/// A plain decimal, or scientific notation once it would read as zero.
fn small(x: f64) -> String {
    if x == 0.0 || x.abs() >= 1e-3 { format!("{x:.4}") } else { format!("{x:.2e}") }
}

/// Degrees to a shape, refusing bends beyond a section's limit.
pub fn shape_in_limits(arm: &Arm, degrees: &[f64; 2 * SECTIONS]) -> anyhow::Result<ArmShape> {
    let mut angles = [(0.0, 0.0); SECTIONS];
    for (i, section) in arm.sections.iter().enumerate() {
        let (theta, phi) = (degrees[2 * i], degrees[2 * i + 1]);
        let max = section.theta_max.to_degrees();
        if !(0.0..=max).contains(&theta) {
            let hint = if theta < 0.0 { " (to bend the other way, add 180 to its phi)" } else { "" };
            bail!(
                "theta of section {} ({}) is {theta} degrees; it must lie between 0 and {max} degrees{hint}",
                i + 1,
                SECTION_NAMES[i]
            );
        }
        angles[i] = (rad(theta), rad(phi));
    }
    Ok(ArmShape::from_theta_phi(angles))
}

/// X,Y,Z[,RX,RY,RZ]; the missing orientation is the start's.
fn parse_target(text: &str, mode: Mode, start: &crate::math::Pose) -> anyhow::Result<Target> {
    let values: Vec<f64> = text
        .split(',')
        .map(str::trim)
        .enumerate()
        .map(|(i, v)| match v.parse::<f64>() {
            Ok(x) if x.is_finite() => Ok(x),
            _ => Err(anyhow!("value {} (\"{v}\") is not a finite number", i + 1)),
        })
        .collect::<anyhow::Result<_>>()?;
    if values.len() != 3 && values.len() != 6 {
        bail!("expected X,Y,Z or X,Y,Z,RX,RY,RZ (3 or 6 comma-separated numbers), got {}", values.len());
    }
    let position = Vec3::new(values[0], values[1], values[2]);
    if position.amax() > MAX_REACH_MM {
        bail!("the position is more than {MAX_REACH_MM} mm from the robot's origin in some axis; give it in mm");
    }
    if values.len() == 3 {
        return Ok(Target { position, rotation: start.rotation });
    }
    let r = Vec3::new(values[3], values[4], values[5]);
    if mode == Mode::Axis {
        Target::with_axis(position, r).ok_or_else(|| anyhow!("the tool axis RX,RY,RZ must not be zero"))
    } else if r.norm().is_nan() || r.norm() > 360.0 {
        bail!("the rotation vector RX,RY,RZ turns more than 360 degrees; give it in degrees, at most 360")
    } else {
        Ok(Target { position, rotation: Rotation::from_scaled_axis(r * rad(1.0)) })
    }
}
