//! `tendon check FILE...`: validate files before they go near the robot. A file
//! with a `[bindings]` table is a key map; anything else is read as a profile.

use crate::console::keymap::Keymap;
use crate::profile::Profile;
use clap::Args;
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Debug, Args)]
pub struct CheckArgs {
    /// Files to check (robot profiles, key maps).
    #[arg(required = true, value_name = "FILE")]
    pub files: Vec<PathBuf>,
}

pub fn run(args: &CheckArgs) -> ExitCode {
    let mut refused = 0;
    for path in &args.files {
        if is_keymap(path) {
            match Keymap::load(path) {
                Ok(keymap) => {
                    println!("{}: ok: key map \"{}\", {} keys", path.display(), keymap.name, keymap.len())
                }
                Err(error) => {
                    refused += 1;
                    eprintln!("{error}");
                }
            }
            continue;
        }
        match Profile::load(path) {
            Ok(profile) => println!(
                "{}: ok: profile \"{}\", {} arms, {} position motors{}",
                path.display(),
                profile.name,
                profile.arms.len(),
                profile.motors.len(),
                if profile.spindle.is_some() { " and a spindle" } else { "" }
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

/// Whether the file reads as a key map (a top-level `bindings` table).
fn is_keymap(path: &std::path::Path) -> bool {
    std::fs::read_to_string(path)
        .ok()
        .and_then(|text| {
            toml::de::DeTable::parse(&text).ok().map(|t| t.get_ref().keys().any(|k| k.get_ref() == "bindings"))
        })
        .unwrap_or(false)
}
