//! `tendon report FILE [--json] [--plot DIR]`: what a recorded session did; `tendon replay
//! FILE`: the console's screens driven by it.

use crate::record::report::plot::write_figures;
use crate::record::report::{report, report_with_series};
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
    /// Also write the figures (SVG) into DIR, created if missing.
    #[arg(long, value_name = "DIR")]
    pub plot: Option<PathBuf>,
}

#[derive(Debug, Args)]
pub struct ReplayArgs {
    /// A session recording (MCAP), as the console writes it.
    #[arg(value_name = "FILE")]
    pub file: PathBuf,
    /// Key map (TOML); default: the built-in keymaps/default.toml.
    #[arg(long, value_name = "FILE")]
    pub keymap: Option<PathBuf>,
    /// No colours (also when the NO_COLOR environment variable is set).
    #[arg(long)]
    pub no_color: bool,
    #[command(flatten)]
    pub foxglove: super::console::FoxgloveArgs,
}

pub fn run_replay(args: &ReplayArgs) -> anyhow::Result<ExitCode> {
    use std::io::IsTerminal;
    let keymap = match &args.keymap {
        Some(path) => crate::console::keymap::Keymap::load(path)?,
        None => crate::console::keymap::Keymap::builtin()?,
    };
    // Opened first: a file that is no recording is said so, terminal or not.
    let (replay, console) = crate::console::replay::Replay::open(&args.file)?;
    if !(std::io::stdin().is_terminal() && std::io::stdout().is_terminal()) {
        anyhow::bail!("replay needs a terminal; for a summary of the recording use `tendon report FILE`");
    }
    let live = args.foxglove.address()?;
    let viewer = match live {
        Some(address) => Some(crate::viewer::live::Viewer::start(console.profile.clone(), Some(address), None)?),
        None => None,
    };
    let theme = crate::console::view::Theme::from_env(args.no_color);
    crate::console::replay::run(replay, console, &keymap, &theme, viewer.as_ref())?;
    Ok(ExitCode::SUCCESS)
}

pub fn run_report(args: &ReportArgs) -> anyhow::Result<ExitCode> {
    let r = match &args.plot {
        Some(dir) => {
            let (mut r, series) = report_with_series(&args.file)?;
            r.figures = Some(write_figures(&r, &series, dir)?);
            r
        }
        None => report(&args.file)?,
    };
    if args.json {
        super::out(&(serde_json::to_string_pretty(&r)? + "\n"))?;
    } else {
        super::out(&r.text())?;
    }
    Ok(ExitCode::SUCCESS)
}
