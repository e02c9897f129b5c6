//! The command line: parse, dispatch, and turn every failure into one clear line.
//!
//! Exit codes: 0 success; 1 a refused input (bad profile, angles out of range,
//! unknown arm, a file that fails `check`); 2 a malformed command line (clap);
//! 3 `ik` stopped short of its target (the best shape and the reason are printed).

mod bus_sim;
mod check;
mod console;
mod fk;
mod ik;
mod keys;
mod pack;
mod plan;
mod recording;
mod report;

use clap::{Parser, Subcommand};
use std::path::PathBuf;
use std::process::ExitCode;

pub use report::FkReport;

#[derive(Debug, Parser)]
#[command(name = "tendon", version, about = "Teleoperation console for a dual-arm, cable-driven continuum robot")]
pub struct Cli {
    /// Write diagnostics (tracing) to this file; nothing is logged to the terminal.
    #[arg(long, global = true, value_name = "FILE")]
    pub log: Option<PathBuf>,

    /// With no command, the console's own flags (`tendon --link ...` is
    /// `tendon console --link ...`).
    #[command(flatten)]
    pub console: console::ConsoleArgs,

    #[command(subcommand)]
    pub command: Option<Command>,
}

#[derive(Debug, Subcommand)]
pub enum Command {
    /// The operator console (the default with no command): jog the arms, watch
    /// every motor and cable, stop with one key.
    Console(console::ConsoleArgs),
    /// Forward kinematics of one arm: tool frame, cable lengths and motor counts.
    Fk(fk::FkArgs),
    /// Inverse kinematics of one arm: the shape that puts its tool on a target,
    /// solved incrementally from a start shape. Exit code 3: not reached.
    Ik(ik::IkArgs),
    /// Write a new random key for the link (give the same file to the pack and
    /// the console with --key).
    Keygen(keys::KeygenArgs),
    /// Run the simulated actuation pack on UDP, a serial line or a pseudo-terminal,
    /// with optional loss, delay, corruption and motor faults (`tendon pack
    /// --bus sim`). Ctrl-C stops it.
    Mock(pack::PackArgs),
    /// Run the actuation pack on the robot's computer: serve the console's link
    /// (UDP or serial) and drive the motors on a bus: `--bus sim` (simulated) or
    /// `--bus dynamixel:PATH@BAUD`. Ctrl-C or SIGTERM stops it, torque off.
    Pack(pack::PackArgs),
    /// Simulated DYNAMIXEL servos on a pseudo-terminal, as the profile's
    /// [dynamixel] section names them: a bus for `tendon pack --bus
    /// dynamixel:...` without the robot. Ctrl-C stops it.
    BusSim(bus_sim::BusSimArgs),
    /// Plan a cut path or sequence and run its preflight (every waypoint
    /// reachable, every limit met, the arms clear). Exit code 4: it failed.
    Plan(plan::PlanArgs),
    /// Replay a recorded session on the console's screens (nothing is sent):
    /// space pauses, . steps a second, +/- change the speed, q quits.
    Replay(recording::ReplayArgs),
    /// Report on a recorded session: planned against measured tip path per
    /// stage, following errors, the link, faults and refusals.
    Report(recording::ReportArgs),
    /// Validate robot profiles, key maps and sequences (with their preflight);
    /// exits non-zero if any is refused.
    Check(check::CheckArgs),
    /// Print the robot's model at its home shape.
    State {
        /// Robot profile (TOML); default: the built-in profiles/ma2023.toml.
        #[arg(long, value_name = "FILE")]
        profile: Option<PathBuf>,
    },
}

pub fn run(cli: Cli) -> anyhow::Result<ExitCode> {
    let is_console = matches!(cli.command, None | Some(Command::Console(_)));
    // The console owns the terminal, so its diagnostics always go to a file.
    let log = cli.log.clone().or_else(|| if is_console { console::default_log() } else { None });
    // Kept to the end: dropping it flushes the log (and says what was dropped).
    let _diagnostics = log.as_deref().map(crate::diagnostics::to_file).transpose()?;
    // The defaults come from the flags' own declarations: the same parse with none given.
    let defaults = Cli::try_parse_from(["tendon"]).map(|d| d.console).ok();
    if cli.command.is_some() && defaults.as_ref() != Some(&cli.console) {
        anyhow::bail!("the console's flags (--link, --record, ...) go before no command, or after `tendon console`");
    }
    match cli.command {
        None => console::run(&cli.console, log.as_deref()),
        Some(Command::Console(args)) => console::run(&args, log.as_deref()),
        Some(Command::Fk(args)) => fk::run(&args),
        Some(Command::Ik(args)) => ik::run(&args),
        Some(Command::Keygen(args)) => keys::keygen(&args),
        Some(Command::Mock(args)) => pack::run(&args, "mock"),
        Some(Command::Pack(args)) => pack::run(&args, "pack"),
        Some(Command::BusSim(args)) => bus_sim::run(&args),
        Some(Command::Check(args)) => Ok(check::run(&args)),
        Some(Command::Plan(args)) => plan::run(&args),
        Some(Command::Report(args)) => recording::run_report(&args),
        Some(Command::Replay(args)) => recording::run_replay(&args),
        Some(Command::State { profile }) => report::print_state(profile.as_deref()),
    }
}

/// Write `text` to stdout. A reader that has gone (`tendon plan --json | head`)
/// ends the output quietly, as it does for any Unix tool, instead of panicking.
pub(crate) fn out(text: &str) -> std::io::Result<()> {
    use std::io::Write;
    let mut stdout = std::io::stdout().lock();
    match stdout.write_all(text.as_bytes()).and_then(|()| stdout.flush()) {
        Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => Ok(()),
        other => other,
    }
}
