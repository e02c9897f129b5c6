//! `tendon check FILE...`: validate files before they go near the robot. A file
//! with a `[bindings]` table is a key map; a `.csv`, G-code or TOML file with
//! `[[stages]]` is a sequence (read, and its preflight run on the built-in
//! profile); anything else is read as a profile.

use crate::console::keymap::Keymap;
use crate::path::{ListOptions, Planner, Sequence};
use crate::profile::Profile;
use clap::Args;
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Debug, Args)]
pub struct CheckArgs {
    /// Files to check (robot profiles, key maps, cut paths and sequences).
    #[arg(required = true, value_name = "FILE")]
    pub files: Vec<PathBuf>,
}

pub fn run(args: &CheckArgs) -> ExitCode {
    let mut refused = 0;
    for path in &args.files {
        if is_keymap(path) {
            match Keymap::load(path) {
                Ok(keymap) => {
                    println!("{}: ok: key map \"{}\", {} keys", path.display(), keymap.name, keymap.len());
                    for warning in keymap.warnings() {
                        eprintln!("{warning}");
                    }
                }
                Err(error) => {
                    refused += 1;
                    eprintln!("{error}");
                }
            }
            continue;
        }
        if is_sequence(path) {
            match check_sequence(path) {
                Ok(line) => println!("{line}"),
                Err(problems) => {
                    refused += 1;
                    eprintln!("{problems}");
                }
            }
            continue;
        }
        match Profile::load(path) {
            Ok(profile) => println!(
                "{}: ok: profile \"{}\", {} arms, {} position motors{}{}",
                path.display(),
                profile.name,
                profile.arms.len(),
                profile.motors.len(),
                if profile.spindle.is_some() { " and a spindle" } else { "" },
                profile.dynamixel.as_ref().map_or(String::new(), |d| format!(
                    "; on a DYNAMIXEL bus: {} servos{}",
                    d.servos.len() + usize::from(d.spindle.is_some()),
                    if d.spindle.is_some() { ", the spindle's included" } else { ", the spindle not on the bus" }
                ))
            ),
            Err(error) => {
                refused += 1;
                eprintln!("{error}");
            }
        }
    }
    if refused == 0 {
        ExitCode::SUCCESS
    } else {
        eprintln!("tendon: {refused} of {} files refused", args.files.len());
        ExitCode::from(1)
    }
}

/// Whether the file is a cut path or sequence (by extension, or `[[stages]]`).
fn is_sequence(path: &std::path::Path) -> bool {
    let text = std::fs::read_to_string(path).unwrap_or_default();
    Sequence::is_sequence_file(path, &text)
}

/// Read a sequence and run its preflight on the built-in profile.
fn check_sequence(path: &std::path::Path) -> Result<String, String> {
    let sequence = Sequence::load(path, &ListOptions::default()).map_err(|e| e.to_string())?;
    let profile = Profile::builtin().map_err(|e| e.to_string())?;
    let plan = Planner::new(&profile).plan(&sequence);
    match plan.failures.first() {
        Some(f) => {
            Err(format!("{f}\n{}: the preflight failed on the built-in profile; see `tendon plan`", path.display()))
        }
        None => Ok(format!(
            "{}: ok: sequence \"{}\", {} stages, {} waypoints, preflight passed on the built-in profile ({:.1} s)",
            path.display(),
            sequence.name,
            sequence.stages.len(),
            plan.waypoints,
            plan.total_time
        )),
    }
}

/// Whether the file reads as a key map (a top-level `bindings` table).
fn is_keymap(path: &std::path::Path) -> bool {
    std::fs::read_to_string(path)
        .ok()
        .and_then(|text| {
            toml::de::DeTable::parse(&text).ok().map(|t| t.get_ref().keys().any(|k| k.get_ref() == "bindings"))
        })
        .unwrap_or(false)
}
