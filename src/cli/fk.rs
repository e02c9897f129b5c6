//! `tendon fk`: forward kinematics of one arm from six angles in degrees.

use super::ik::shape_in_limits;
use super::report::FkReport;
use crate::profile::Profile;
use crate::shape::SECTIONS;
use anyhow::{Context, bail};
use clap::Args;
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Debug, Args)]
pub struct FkArgs {
    /// Which arm (as named in the profile: left, right).
    #[arg(long)]
    pub arm: String,
    /// theta and phi of each section in degrees, base section first: T1,P1,T2,P2,T3,P3.
    #[arg(long, allow_hyphen_values = true, value_name = "T1,P1,T2,P2,T3,P3")]
    pub angles: String,
    /// Robot profile (TOML); default: the built-in profiles/ma2023.toml.
    #[arg(long, value_name = "FILE")]
    pub profile: Option<PathBuf>,
    /// Print one JSON object instead of text.
    #[arg(long)]
    pub json: bool,
}

pub fn run(args: &FkArgs) -> anyhow::Result<ExitCode> {
    let profile = Profile::load_or_builtin(args.profile.as_deref())?;
    let Some(arm) = profile.arm(&args.arm) else {
        bail!("--arm: no arm named \"{}\"; this profile's arms are {}", args.arm, profile.arm_names().join(", "));
    };
    let shape = shape_in_limits(arm, &parse_angles(&args.angles).context("--angles")?).context("--angles")?;
    let report = FkReport::new(&profile, arm, &shape)?;
    if args.json {
        super::out(&(serde_json::to_string_pretty(&report)? + "\n"))?;
    } else {
        super::out(&report.text())?;
    }
    Ok(ExitCode::SUCCESS)
}

/// Six finite numbers separated by commas.
pub fn parse_angles(text: &str) -> anyhow::Result<[f64; 2 * SECTIONS]> {
    let parts: Vec<&str> = text.split(',').map(str::trim).collect();
    if parts.len() != 2 * SECTIONS {
        bail!("expected {} comma-separated angles in degrees (T1,P1,T2,P2,T3,P3), got {}", 2 * SECTIONS, parts.len());
    }
    let mut out = [0.0; 2 * SECTIONS];
    for (i, part) in parts.iter().enumerate() {
        let value: f64 = part.parse().map_err(|_| anyhow::anyhow!("angle {} (\"{part}\") is not a number", i + 1))?;
        if !value.is_finite() {
            bail!("angle {} (\"{part}\") is not a finite number", i + 1);
        }
        out[i] = value;
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::parse_angles;

    #[test]
    fn parses_six_angles_with_spaces_and_signs() {
        assert_eq!(parse_angles("10, -20,0,1.5,90,  -180").ok(), Some([10.0, -20.0, 0.0, 1.5, 90.0, -180.0]));
    }

    #[test]
    fn refuses_wrong_counts_and_non_numbers() {
        assert!(parse_angles("1,2,3").is_err());
        assert!(parse_angles("1,2,3,4,5,x").is_err());
        assert!(parse_angles("1,2,3,4,5,inf").is_err());
        assert!(parse_angles("1,2,3,4,5,NaN").is_err());
    }
}
