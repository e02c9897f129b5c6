//! `tendon report FILE [--json]`: what a recorded session did. (`tendon replay`
//! drives the console's screens from one.)

use crate::record::report::report;
use clap::Args;
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Debug, Args)]
pub struct ReportArgs {
    /// A session recording (MCAP), as the console writes it.
    #[arg(value_name = "FILE")]
    pub file: PathBuf,
    /// One JSON object on stdout.
    #[arg(long)]
    pub json: bool,
}

pub fn run_report(args: &ReportArgs) -> anyhow::Result<ExitCode> {
    let r = report(&args.file)?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&r)?);
    } else {
        print!("{}", r.text());
    }
    Ok(ExitCode::SUCCESS)
}
