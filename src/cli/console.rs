//! `tendon console` (and `tendon` with no command): the operator console.

use crate::console::keymap::Keymap;
use crate::console::run::{Options, run as run_console};
use crate::console::view::Theme;
use crate::link::line::Lowered;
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
    /// Setpoints per second. On a serial line, at most what 80 % of the line
    /// carries (567 at 921600 baud): a higher rate is lowered, and said.
    #[arg(long, value_name = "HZ", default_value_t = 1000.0)]
    pub rate: f64,
    /// The link's key (from `tendon keygen`); the pack must have the same.
    /// Without one only a pack on this machine or a serial line is allowed.
    #[arg(long, value_name = "FILE")]
    pub key: Option<PathBuf>,
    /// Milliseconds without telemetry before the link counts as lost (20 to
    /// 500: at most five times the pack's 100 ms watchdog). Motion holds
    /// already when the telemetry is 100 ms old.
    #[arg(long, value_name = "MS", default_value_t = 250)]
    pub timeout_ms: u64,
    #[command(flatten)]
    pub foxglove: FoxgloveArgs,
}

/// The live view for Foxglove, on `console` and `replay`.
#[derive(Debug, Clone, PartialEq, Args)]
pub struct FoxgloveArgs {
    /// Serve a live 3D view to Foxglove (read-only) on this address; default
    /// 127.0.0.1:8765, this machine only (watch from elsewhere over SSH:
    /// ssh -L 8765:127.0.0.1:8765 HOST).
    #[arg(long, value_name = "ADDR", num_args = 0..=1, default_missing_value = crate::viewer::live::DEFAULT_ADDRESS)]
    pub foxglove: Option<String>,
    /// Let --foxglove listen on an address other machines reach: anyone on
    /// that network can then watch the robot.
    #[arg(long, requires = "foxglove")]
    pub foxglove_remote: bool,
}

impl FoxgloveArgs {
    /// The live view's address, checked: one other machines reach only with
    /// --foxglove-remote (and a warning).
    pub fn address(&self) -> anyhow::Result<Option<std::net::SocketAddr>> {
        use std::net::ToSocketAddrs;
        let Some(text) = &self.foxglove else { return Ok(None) };
        let address = text
            .to_socket_addrs()
            .ok()
            .and_then(|mut a| a.next())
            .ok_or_else(|| anyhow::anyhow!("--foxglove {text}: give HOST:PORT, e.g. --foxglove 127.0.0.1:8765"))?;
        if !address.ip().is_loopback() {
            if !self.foxglove_remote {
                anyhow::bail!(
                    "--foxglove {text}: other machines could watch the robot there; to mean it add                      --foxglove-remote, or keep 127.0.0.1 and forward the port over SSH                      (ssh -L 8765:127.0.0.1:8765 HOST)"
                );
            }
            eprintln!(
                "warning: the live view listens on {address}: anyone who reaches it can watch the robot                  (nothing it sends can move it)"
            );
        }
        Ok(Some(address))
    }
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

/// The setpoint rate on `address`. A serial line carries only so many
/// setpoints: a higher rate is lowered (and the note says so), and a line too
/// slow for the pack's telemetry is refused, before the terminal is taken
/// over. UDP and the in-process mock keep the rate asked for.
fn setpoint_rate(address: &Address, asked: f64) -> anyhow::Result<(f64, Option<Lowered>)> {
    match address {
        Address::Serial { baud, .. } => {
            crate::link::line::setpoint_rate(*baud, asked).map_err(|e| anyhow::anyhow!("--link {address}: {e}"))
        }
        Address::Udp(_) | Address::Mock => Ok((asked, None)),
    }
}

/// Check everything the console reads before the terminal is taken over, so
/// that a mistake prints as a plain message.
pub fn run(args: &ConsoleArgs, log: Option<&Path>) -> anyhow::Result<ExitCode> {
    let address: Address =
        args.link.as_deref().unwrap_or("mock").parse().map_err(|e: String| anyhow::anyhow!("--link: {e}"))?;
    if !(args.rate.is_finite() && (10.0..=2000.0).contains(&args.rate)) {
        anyhow::bail!("--rate {}: give a setpoint rate from 10 to 2000 per second", args.rate);
    }
    let (rate_hz, lowered) = setpoint_rate(&address, args.rate)?;
    let most = crate::console::state::freshness::MAX_LINK_TIMEOUT_MS;
    if !(20..=most).contains(&args.timeout_ms) {
        anyhow::bail!(
            "--timeout-ms {}: give a link timeout from 20 to {most} ms (at most five times the pack's 100 ms \
             watchdog: with only the way back lost the pack runs on until then)",
            args.timeout_ms
        );
    }
    let udp = match &address {
        Address::Udp(host) => Some(host.as_str()),
        _ => None,
    };
    let key = super::keys::link_key(args.key.as_deref(), udp, "--link")?;
    let foxglove = args.foxglove.address()?;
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
        rate_hz,
        lowered,
        link_timeout: Duration::from_millis(args.timeout_ms),
        sequence: args.path.clone(),
        record: record.clone(),
        profile_text,
        key,
        foxglove,
    })?;
    // The terminal is plain again: say where the session went. Not println:
    // a terminal that hung up has no stdout, and the robot is stopped already.
    let said = match record.as_deref().map(|p| (p, std::fs::metadata(p))) {
        Some((path, Ok(meta))) => format!(
            "recorded to {} ({:.1} MB): `tendon replay {0}` shows it again, `tendon report {0}` sums it up",
            path.display(),
            meta.len() as f64 / 1e6
        ),
        Some((path, Err(e))) => format!("not recorded: {} cannot be read ({e})", path.display()),
        None => "not recorded (--no-record)".into(),
    };
    let dropped = crate::diagnostics::dropped();
    let dropped = if dropped > 0 { format!("\n{}", crate::diagnostics::dropped_words(dropped)) } else { String::new() };
    if super::out(&format!("{said}{dropped}\n")).is_err() {
        tracing::info!("the terminal has gone: {said}");
    }
    Ok(ExitCode::SUCCESS)
}

#[cfg(test)]
mod tests {
    use super::{FoxgloveArgs, setpoint_rate};

    #[test]
    fn the_live_view_listens_on_this_machine_unless_told_otherwise_in_so_many_words() {
        let args = |a: &str, remote: bool| FoxgloveArgs { foxglove: Some(a.into()), foxglove_remote: remote };
        let local = args("127.0.0.1:8765", false).address().expect("loopback");
        assert_eq!(local.map(|a| a.to_string()).as_deref(), Some("127.0.0.1:8765"));
        let refused = args("0.0.0.0:8765", false).address().expect_err("other machines reach it").to_string();
        assert!(refused.contains("--foxglove-remote") && refused.contains("ssh -L 8765:127.0.0.1:8765"), "{refused}");
        assert!(args("0.0.0.0:8765", true).address().is_ok_and(|a| a.is_some()));
        let bad = args("eight thousand", false).address().expect_err("not an address").to_string();
        assert!(bad.contains("give HOST:PORT"), "{bad}");
        assert!(FoxgloveArgs { foxglove: None, foxglove_remote: false }.address().is_ok_and(|a| a.is_none()));
    }
    use crate::link::transport::Address;

    fn address(text: &str) -> Address {
        text.parse().unwrap_or_else(|e| panic!("{text}: {e}"))
    }

    #[test]
    fn a_serial_line_lowers_the_rate_and_udp_and_the_mock_keep_it() {
        // 0.8 x 921600 / 10 / 130 = 567.1 setpoints a second.
        let (rate, lowered) = setpoint_rate(&address("serial:/dev/ttyUSB0@921600"), 1000.0).expect("fits");
        assert_eq!((rate, lowered.map(|l| (l.rate, l.asked))), (567.0, Some((567, 1000.0))));
        assert!(matches!(setpoint_rate(&address("serial:/dev/ttyUSB0@921600"), 500.0), Ok((500.0, None))));
        assert!(matches!(setpoint_rate(&address("udp://127.0.0.1:9000"), 2000.0), Ok((2000.0, None))));
        assert!(matches!(setpoint_rate(&address("mock"), 1000.0), Ok((1000.0, None))));
    }

    #[test]
    fn a_line_too_slow_for_telemetry_is_refused_naming_the_baud_to_use() {
        let refused = setpoint_rate(&address("serial:/dev/ttyUSB0@115200"), 1000.0).unwrap_err().to_string();
        assert!(
            refused.starts_with("--link serial:/dev/ttyUSB0@115200: serial at 115200 baud is too slow"),
            "{refused}"
        );
        assert!(refused.contains("every 10 ms") && refused.contains("463750 baud or more"), "{refused}");
        assert!(refused.contains("500000 baud or faster"), "{refused}");
    }
}
