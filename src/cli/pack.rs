//! `tendon pack`: the actuation pack as its own process, on the robot's
//! computer, driving a bus of motors: simulated (`--bus sim`, and `tendon
//! mock` for short), for rehearsals and for testing a console over a real
//! network or serial line, or DYNAMIXEL servos.

use crate::link::limits::Limits;
use crate::link::protocol::errors;
use crate::pack::dynamixel::DynamixelBus;
use crate::pack::serve::{Impairments, PackWire, Running, spawn};
use crate::pack::{Bus, Pack, PackConfig};
use crate::profile::Profile;
use anyhow::{Context, anyhow, bail};
use clap::Args;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;
use tokio_serial::{SerialPort, SerialPortBuilderExt};

#[derive(Debug, Args)]
pub struct PackArgs {
    /// The motors: `sim` (simulated), or `dynamixel:PATH@BAUD` for DYNAMIXEL
    /// X-series servos on a Protocol 2.0 bus, e.g. dynamixel:/dev/ttyUSB0@4000000
    /// (the profile's [dynamixel] section names each motor's servo).
    #[arg(long, value_name = "sim|dynamixel:PATH@BAUD", default_value = "sim")]
    pub bus: String,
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
    /// Robot profile (TOML); default: the built-in profiles/ma2023.toml (for a
    /// DYNAMIXEL bus, e.g. profiles/ma2023-dynamixel.toml).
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

/// Which motors the pack drives.
#[derive(Debug, Clone, PartialEq, Eq)]
enum BusChoice {
    Sim,
    Dynamixel { path: String, baud: u32 },
}

fn parse_bus(text: &str) -> anyhow::Result<BusChoice> {
    if text == "sim" {
        return Ok(BusChoice::Sim);
    }
    let how = "write --bus sim or --bus dynamixel:PATH@BAUD, e.g. dynamixel:/dev/ttyUSB0@1000000";
    let Some(rest) = text.strip_prefix("dynamixel:") else { bail!("--bus {text}: unknown bus; {how}") };
    let (path, baud) = rest.rsplit_once('@').ok_or_else(|| anyhow!("--bus {text}: no baud rate; {how}"))?;
    let baud: u32 = baud.parse().map_err(|_| anyhow!("--bus {text}: \"{baud}\" is not a baud rate; {how}"))?;
    // The X-series' rates (Baud Rate, address 8).
    const RATES: [u32; 8] = [9600, 57_600, 115_200, 1_000_000, 2_000_000, 3_000_000, 4_000_000, 4_500_000];
    if !RATES.contains(&baud) {
        bail!("--bus {text}: {baud} baud is not a DYNAMIXEL X-series rate; use one of {RATES:?}");
    }
    if path.is_empty() {
        bail!("--bus {text}: no device; {how}");
    }
    Ok(BusChoice::Dynamixel { path: path.to_string(), baud })
}

pub fn run(args: &PackArgs, name: &str) -> anyhow::Result<ExitCode> {
    let bus = parse_bus(&args.bus)?;
    if name == "mock" && bus != BusChoice::Sim {
        bail!("tendon mock is the simulated pack; for real servos run tendon pack --bus {}", args.bus);
    }
    let profile = Profile::load_or_builtin(args.profile.as_deref())?;
    let key = super::keys::link_key(args.key.as_deref(), args.udp.as_deref(), "--udp")?;
    let faults: Vec<(usize, u16, f64)> = args.fault.iter().map(|f| parse_fault(f)).collect::<Result<_, _>>()?;
    let impairments = Impairments {
        drop: fraction("drop", args.drop)?,
        corrupt: fraction("corrupt", args.corrupt)?,
        delay: Duration::from_millis(args.delay_ms),
        seed: 0x7E4D_0A11,
    };
    if bus != BusChoice::Sim && (!faults.is_empty() || args.drop > 0.0 || args.corrupt > 0.0 || args.delay_ms > 0) {
        bail!(
            "--fault, --drop, --corrupt and --delay-ms act on the simulated pack only; leave them out with --bus dynamixel"
        );
    }
    if args.serial.is_some() || args.pty {
        crate::link::line::check(args.baud).map_err(|e| anyhow!("--baud {}: {e}", args.baud))?;
    }
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .context("cannot start the runtime")?;
    // The servos' bus first: a pack that cannot drive them must not listen.
    let limits = Limits::from_profile(&profile);
    let dynamixel = match &bus {
        BusChoice::Sim => None,
        BusChoice::Dynamixel { path, baud } => {
            Some(DynamixelBus::open(&profile, &limits, path, *baud).map_err(|e| anyhow!(e))?)
        }
    };
    runtime.block_on(async {
        let wire = open_wire(args, if name == "mock" { "mock pack" } else { "pack" }).await?;
        if key.is_unauthenticated() {
            say!("no --key: the link is unauthenticated (frames from this machine only)");
        }
        match bus {
            BusChoice::Sim => {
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
                serve_until_stopped(running).await
            }
            BusChoice::Dynamixel { path, baud } => {
                let Some(dynamixel) = dynamixel else { bail!("the DYNAMIXEL bus is not open") };
                if let Some(stop) = dynamixel.emergency_stop() {
                    // A panic anywhere takes the torque off first.
                    let previous = std::panic::take_hook();
                    std::panic::set_hook(Box::new(move |info| {
                        stop.torque_off();
                        previous(info);
                    }));
                }
                let servos = dynamixel.servos().ids().len();
                say!("DYNAMIXEL bus {path} at {baud} baud: {servos} servos; checking each before the pack may arm");
                let running = spawn(Pack::with_bus(dynamixel, &limits).with_key(&key), wire, impairments);
                let pack = running.pack.clone();
                // Say once when the servos are ready, and why not while they are not.
                tokio::spawn(async move {
                    let mut said: Option<Option<String>> = None;
                    loop {
                        let now = pack.lock().ok().map(|p| p.bus.not_ready());
                        if let Some(now) = now
                            && said.as_ref() != Some(&now)
                        {
                            match &now {
                                None => say!("every servo answered and is set as the profile says: the pack may arm"),
                                Some(why) => say!("not ready to arm: {why}"),
                            }
                            said = Some(now);
                        }
                        tokio::time::sleep(Duration::from_millis(200)).await;
                    }
                });
                serve_until_stopped(running).await
            }
        }
    })
}

/// The console's wire, as the flags say.
async fn open_wire(args: &PackArgs, name: &str) -> anyhow::Result<PackWire> {
    let wire = if let Some(address) = &args.udp {
        let socket =
            tokio::net::UdpSocket::bind(address).await.with_context(|| format!("cannot listen on udp {address}"))?;
        say!("{name} listening on udp://{}", socket.local_addr()?);
        PackWire::Udp(socket)
    } else if let Some(path) = &args.serial {
        let stream = tokio_serial::new(path, args.baud)
            .open_native_async()
            .with_context(|| format!("cannot open serial device {path}"))?;
        say!("{name} on serial:{path}@{}", args.baud);
        PackWire::SerialAt { stream, baud: args.baud }
    } else if args.pty {
        let (pack_end, console_end) =
            tokio_serial::SerialStream::pair().context("cannot open a pseudo-terminal pair")?;
        let device = console_end.name().unwrap_or_else(|| "(unnamed)".into());
        say!("{name} on a pseudo-terminal: start the console with --link serial:{device}@{}", args.baud);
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
    Ok(wire)
}

/// Serve until Ctrl-C or SIGTERM; then the torque goes off before exit.
async fn serve_until_stopped<B: Bus + 'static>(running: Running<B>) -> anyhow::Result<ExitCode> {
    say!("press Ctrl-C to stop");
    let mut term =
        tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()).context("cannot wait for SIGTERM")?;
    let why = tokio::select! {
        r = tokio::signal::ctrl_c() => { r.context("cannot wait for Ctrl-C")?; "Ctrl-C" }
        _ = term.recv() => "SIGTERM",
    };
    let pack = running.pack.clone();
    drop(running);
    match pack.lock() {
        Ok(mut p) => p.shut_down(),
        Err(poisoned) => poisoned.into_inner().shut_down(),
    }
    say!("{why}: stopped, torque off");
    Ok(ExitCode::SUCCESS)
}

#[cfg(test)]
mod tests {
    use super::{BusChoice, parse_bus, parse_fault};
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
    fn buses_parse_and_mistakes_say_how_to_write_them() {
        assert_eq!(parse_bus("sim").ok(), Some(BusChoice::Sim));
        assert_eq!(
            parse_bus("dynamixel:/dev/ttyUSB0@4000000").ok(),
            Some(BusChoice::Dynamixel { path: "/dev/ttyUSB0".into(), baud: 4_000_000 })
        );
        assert!(parse_bus("dynamixel:/dev/ttyUSB0").unwrap_err().to_string().contains("no baud rate"));
        assert!(parse_bus("dynamixel:/dev/ttyUSB0@1234").unwrap_err().to_string().contains("not a DYNAMIXEL"));
        assert!(parse_bus("canopen:can0").unwrap_err().to_string().contains("unknown bus"));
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
