//! `tendon mock`: the simulated actuation pack as its own process, for
//! rehearsals and for testing a console over a real network or serial line.

use crate::link::protocol::errors;
use crate::pack::serve::{Impairments, PackWire, spawn};
use crate::pack::{Pack, PackConfig};
use crate::profile::Profile;
use anyhow::{Context, anyhow, bail};
use clap::Args;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;
use tokio_serial::{SerialPort, SerialPortBuilderExt};

#[derive(Debug, Args)]
pub struct MockArgs {
    /// Listen for the console on this UDP address, e.g. 127.0.0.1:9000.
    #[arg(long, value_name = "HOST:PORT", conflicts_with_all = ["serial", "pty"])]
    pub udp: Option<String>,
    /// Serve on this serial device.
    #[arg(long, value_name = "PATH", conflicts_with = "pty")]
    pub serial: Option<String>,
    /// Baud rate of --serial or --pty (8N1): the pack sends telemetry as often
    /// as 80 % of the line allows (every 6 ms at 921600). A pseudo-terminal
    /// enforces no rate; the pack keeps to this one regardless.
    #[arg(long, default_value_t = 921_600)]
    pub baud: u32,
    /// Open a pseudo-terminal pair and print the device the console should open.
    #[arg(long)]
    pub pty: bool,
    /// Fraction of frames lost, each way (0 to 1).
    #[arg(long, default_value_t = 0.0)]
    pub drop: f64,
    /// Added latency each way, ms.
    #[arg(long, default_value_t = 0)]
    pub delay_ms: u64,
    /// Fraction of frames with one byte corrupted, each way (0 to 1).
    #[arg(long, default_value_t = 0.0)]
    pub corrupt: f64,
    /// Inject a motor fault: MOTOR:KIND@SECONDS, KIND one of following,
    /// over-current, over-temperature, encoder, travel, stuck-encoder; e.g.
    /// 5:over-temperature@30. Repeat for more.
    #[arg(long, value_name = "MOTOR:KIND@SECONDS")]
    pub fault: Vec<String>,
    /// Robot profile (TOML); default: the built-in profiles/ma2023.toml.
    #[arg(long, value_name = "FILE")]
    pub profile: Option<PathBuf>,
    /// The link's key (from `tendon keygen`); the console must have the same.
    /// Without one the pack listens on this machine only and refuses frames
    /// from anywhere else.
    #[arg(long, value_name = "FILE")]
    pub key: Option<PathBuf>,
}

/// Print a line; a closed stdout (a pipe whose reader went away) is no reason
/// for the pack to stop.
macro_rules! say {
    ($($arg:tt)*) => {{
        use std::io::Write;
        let mut out = std::io::stdout().lock();
        let _ = writeln!(out, $($arg)*);
        let _ = out.flush();
    }};
}

/// Not an error bit: the encoder stops counting (and the drive then flags it).
const STUCK_ENCODER: u16 = 0;

/// A fault to inject: motor index (0-based), error bits, seconds after start.
fn parse_fault(text: &str) -> anyhow::Result<(usize, u16, f64)> {
    let (what, at) = text.split_once('@').ok_or_else(|| anyhow!("\"{text}\": write MOTOR:KIND@SECONDS"))?;
    let (motor, kind) = what.split_once(':').ok_or_else(|| anyhow!("\"{text}\": write MOTOR:KIND@SECONDS"))?;
    let motor: usize = motor.trim().parse().map_err(|_| anyhow!("\"{text}\": motor \"{motor}\" is not a number"))?;
    if !(1..=crate::link::protocol::MOTORS).contains(&motor) {
        bail!("\"{text}\": motor {motor} is not one of 1 to {}", crate::link::protocol::MOTORS);
    }
    let bits = match kind.trim() {
        "following" => errors::FOLLOWING,
        "over-current" => errors::OVER_CURRENT,
        "over-temperature" => errors::OVER_TEMPERATURE,
        "encoder" => errors::ENCODER,
        "travel" => errors::TRAVEL_LIMIT,
        "stuck-encoder" => STUCK_ENCODER,
        other => bail!(
            "\"{text}\": unknown fault \"{other}\"; use following, over-current, over-temperature, encoder, travel or stuck-encoder"
        ),
    };
    let at: f64 = at.trim().parse().map_err(|_| anyhow!("\"{text}\": time \"{at}\" is not a number of seconds"))?;
    if !(at.is_finite() && at >= 0.0) {
        bail!("\"{text}\": the time must be zero or more seconds");
    }
    Ok((motor - 1, bits, at))
}

fn fraction(name: &str, value: f64) -> anyhow::Result<f64> {
    if !(0.0..=1.0).contains(&value) {
        bail!("--{name} {value}: give a fraction between 0 and 1 (0.05 is 5%)");
    }
    Ok(value)
}

pub fn run(args: &MockArgs) -> anyhow::Result<ExitCode> {
    let profile = Profile::load_or_builtin(args.profile.as_deref())?;
    let key = super::keys::link_key(args.key.as_deref(), args.udp.as_deref(), "--udp")?;
    let faults: Vec<(usize, u16, f64)> = args.fault.iter().map(|f| parse_fault(f)).collect::<Result<_, _>>()?;
    let impairments = Impairments {
        drop: fraction("drop", args.drop)?,
        corrupt: fraction("corrupt", args.corrupt)?,
        delay: Duration::from_millis(args.delay_ms),
        seed: 0x7E4D_0A11,
    };
    if args.serial.is_some() || args.pty {
        crate::link::line::check(args.baud).map_err(|e| anyhow!("--baud {}: {e}", args.baud))?;
    }
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .context("cannot start the runtime")?;
    runtime.block_on(async {
        let wire = if let Some(address) = &args.udp {
            let socket = tokio::net::UdpSocket::bind(address)
                .await
                .with_context(|| format!("cannot listen on udp {address}"))?;
            say!("mock pack listening on udp://{}", socket.local_addr()?);
            PackWire::Udp(socket)
        } else if let Some(path) = &args.serial {
            let stream = tokio_serial::new(path, args.baud)
                .open_native_async()
                .with_context(|| format!("cannot open serial device {path}"))?;
            say!("mock pack on serial:{path}@{}", args.baud);
            PackWire::SerialAt { stream, baud: args.baud }
        } else if args.pty {
            let (pack_end, console_end) =
                tokio_serial::SerialStream::pair().context("cannot open a pseudo-terminal pair")?;
            let name = console_end.name().unwrap_or_else(|| "(unnamed)".into());
            say!("mock pack on a pseudo-terminal: start the console with --link serial:{name}@{}", args.baud);
            // The console end must stay open for the pair to live.
            std::mem::forget(console_end);
            PackWire::SerialAt { stream: pack_end, baud: args.baud }
        } else {
            bail!("say where to serve: --udp HOST:PORT, --serial PATH or --pty");
        };
        if let PackWire::SerialAt { baud, .. } = &wire {
            say!(
                "telemetry every {} ms: what {} % of the line carries at {baud} baud",
                crate::link::line::telemetry_period_ms(*baud),
                crate::link::line::SHARE_PERCENT
            );
        }
        if key.is_unauthenticated() {
            say!("no --key: the link is unauthenticated (frames from this machine only)");
        }
        let running = spawn(Pack::new(PackConfig::from_profile(&profile)).with_key(&key), wire, impairments);
        for (motor, bits, at) in faults {
            let pack = running.pack.clone();
            tokio::spawn(async move {
                tokio::time::sleep(Duration::from_secs_f64(at)).await;
                if let Ok(mut p) = pack.lock() {
                    if bits == STUCK_ENCODER {
                        p.stick_encoder(motor);
                    } else {
                        p.inject(motor, bits);
                    }
                    tracing::info!(motor = motor + 1, bits, "mock pack: fault injected");
                }
            });
        }
        say!("press Ctrl-C to stop");
        tokio::signal::ctrl_c().await.context("cannot wait for Ctrl-C")?;
        Ok(ExitCode::SUCCESS)
    })
}

#[cfg(test)]
mod tests {
    use super::parse_fault;
    use crate::link::protocol::errors;

    #[test]
    fn faults_parse_and_mistakes_say_how_to_write_them() {
        assert_eq!(parse_fault("5:over-temperature@30").ok(), Some((4, errors::OVER_TEMPERATURE, 30.0)));
        assert!(parse_fault("5:melted@30").unwrap_err().to_string().contains("unknown fault"));
        assert!(parse_fault("25:encoder@1").unwrap_err().to_string().contains("1 to 19"));
        assert!(parse_fault("5@1").unwrap_err().to_string().contains("MOTOR:KIND@SECONDS"));
        assert!(parse_fault("5:encoder@soon").unwrap_err().to_string().contains("not a number of seconds"));
    }

    #[test]
    fn an_over_temperature_from_the_command_line_heats_the_winding() {
        let (motor, bits, _) = parse_fault("5:over-temperature@0").expect("parses");
        let profile = crate::profile::Profile::builtin().expect("valid");
        let mut pack = crate::pack::Pack::new(crate::pack::PackConfig::from_profile(&profile));
        pack.inject(motor, bits);
        pack.step(0.001);
        let axis = &pack.bus.axes[4];
        assert!(axis.temperature() > crate::pack::TEMPERATURE_LIMIT);
        assert_eq!(axis.errors, errors::OVER_TEMPERATURE);
        assert_eq!(pack.state, crate::link::protocol::PackState::Fault);
    }
}
