//! `tendon check FILE...`: validate files before they go near the robot.

use crate::profile::Profile;
use clap::Args;
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Debug, Args)]
pub struct CheckArgs {
    /// Files to check (robot profiles).
    #[arg(required = true, value_name = "FILE")]
    pub files: Vec<PathBuf>,
}

pub fn run(args: &CheckArgs) -> ExitCode {
    let mut refused = 0;
    for path in &args.files {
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
