//! `tendon console` (and `tendon` with no command): the operator console.

use crate::console::keymap::Keymap;
use crate::console::run::{Options, run as run_console};
use crate::console::view::Theme;
use crate::link::transport::Address;
use crate::profile::Profile;
use anyhow::Context;
use clap::Args;
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Duration;

#[derive(Debug, Clone, PartialEq, Args)]
pub struct ConsoleArgs {
    /// The actuation pack: udp://HOST:PORT, serial:PATH@BAUD, or mock (the
    /// built-in simulated pack).
    #[arg(long, value_name = "ADDRESS", default_value = "mock")]
    pub link: Option<String>,
    /// Robot profile (TOML); default: the built-in profiles/ma2023.toml.
    #[arg(long, value_name = "FILE")]
    pub profile: Option<PathBuf>,
    /// Key map (TOML); default: the built-in keymaps/default.toml.
    #[arg(long, value_name = "FILE")]
    pub keymap: Option<PathBuf>,
    /// A cut path or sequence to load (TOML, CSV or G-code); `p` in the console loads one too.
    #[arg(long, value_name = "FILE")]
    pub path: Option<PathBuf>,
    /// Record the session to this MCAP file (default: a new file in the user's
    /// data directory, tendon/recordings/).
    #[arg(long, value_name = "FILE", conflicts_with = "no_record")]
    pub record: Option<PathBuf>,
    /// Do not record the session.
    #[arg(long)]
    pub no_record: bool,
    /// No colours (also when the NO_COLOR environment variable is set).
    #[arg(long)]
    pub no_color: bool,
    /// Setpoints per second.
    #[arg(long, value_name = "HZ", default_value_t = 1000.0)]
    pub rate: f64,
    /// Milliseconds without telemetry before the link counts as lost.
    #[arg(long, value_name = "MS", default_value_t = 250)]
    pub timeout_ms: u64,
}

/// Where diagnostics go by default: the user's state directory.
pub fn default_log() -> Option<PathBuf> {
    let dir = dirs::state_dir().or_else(dirs::data_local_dir)?.join("tendon");
    std::fs::create_dir_all(&dir).ok()?;
    Some(dir.join("console.log"))
}

/// A recording is never overwritten (it may hold the last session's crash):
/// an existing `--record FILE` is refused while the terminal is still plain.
fn refuse_existing_recording(path: &Path) -> anyhow::Result<()> {
    if std::fs::symlink_metadata(path).is_ok() {
        anyhow::bail!(
            "--record {}: the file exists already, and a recording is never overwritten; \
             choose another name, or remove that file first",
            path.display()
        );
    }
    Ok(())
}

/// Check everything the console reads before the terminal is taken over, so
/// that a mistake prints as a plain message.
pub fn run(args: &ConsoleArgs, log: Option<&Path>) -> anyhow::Result<ExitCode> {
    let address: Address =
        args.link.as_deref().unwrap_or("mock").parse().map_err(|e: String| anyhow::anyhow!("--link: {e}"))?;
    if !(args.rate.is_finite() && (10.0..=2000.0).contains(&args.rate)) {
        anyhow::bail!("--rate {}: give a setpoint rate from 10 to 2000 per second", args.rate);
    }
    if !(20..=10_000).contains(&args.timeout_ms) {
        anyhow::bail!("--timeout-ms {}: give a link timeout from 20 to 10000 ms", args.timeout_ms);
    }
    // The recording keeps the profile's text, whole: the very text validated.
    let (profile, profile_text) = Profile::load_or_builtin_with_text(args.profile.as_deref())?;
    let record = if args.no_record { None } else { args.record.clone().or_else(crate::record::default_path) };
    if let Some(path) = &args.record {
        refuse_existing_recording(path)?;
    }
    let keymap = match &args.keymap {
        Some(path) => Keymap::load(path)?,
        None => Keymap::builtin().context("the built-in key map")?,
    };
    if let Some(path) = &args.path {
        // Read it now, so that a mistake prints before the terminal is taken over.
        crate::path::Sequence::load(path, &crate::path::ListOptions::default())?;
    }
    if !(std::io::stdin().is_terminal() && std::io::stdout().is_terminal()) {
        anyhow::bail!(
            "the console needs a terminal; run it in one (over SSH: ssh -t HOST tendon), \
             or use `tendon state` to print the robot's model"
        );
    }
    run_console(Options {
        address,
        profile,
        keymap,
        theme: Theme::from_env(args.no_color),
        log_path: log.map(Path::to_path_buf),
        rate_hz: args.rate,
        link_timeout: Duration::from_millis(args.timeout_ms),
        sequence: args.path.clone(),
        record,
        profile_text,
    })?;
    Ok(ExitCode::SUCCESS)
}
