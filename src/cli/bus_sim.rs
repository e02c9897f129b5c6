//! `tendon bus-sim`: simulated DYNAMIXEL servos on a pseudo-terminal, as the
//! profile's `[dynamixel]` section names them, for rehearsing `tendon pack
//! --bus dynamixel:...` without the robot.

use crate::dynamixel::sim::SimServo;
use crate::profile::Profile;
use anyhow::{Context, anyhow};
use clap::Args;
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Debug, Args)]
pub struct BusSimArgs {
    /// Robot profile with a [dynamixel] section, e.g. profiles/ma2023-dynamixel.toml.
    #[arg(long, value_name = "FILE")]
    pub profile: PathBuf,
    /// The bus's baud rate: each answer takes its bytes' time at it.
    #[arg(long, default_value_t = 1_000_000)]
    pub baud: u32,
}

pub fn run(args: &BusSimArgs) -> anyhow::Result<ExitCode> {
    let profile = Profile::load(&args.profile)?;
    let d = profile.dynamixel.as_ref().ok_or_else(|| {
        anyhow!("{} has no [dynamixel] section to simulate; use profiles/ma2023-dynamixel.toml", profile.source)
    })?;
    let mut servos: Vec<SimServo> = d.servos.iter().map(|s| SimServo::new(s.model.number, s.id)).collect();
    servos.extend(d.spindle.iter().map(|s| SimServo::new(s.model.number, s.id)));
    let count = servos.len();
    let bus = crate::dynamixel::simbus::spawn(servos, args.baud).context("cannot open a pseudo-terminal")?;
    println!(
        "{count} simulated DYNAMIXEL servos at {} baud, with the profile's ids and factory settings otherwise (the pack sets the rest); start the pack with --bus dynamixel:{}@{}",
        args.baud,
        bus.path().display(),
        args.baud
    );
    println!("press Ctrl-C to stop");
    let runtime = tokio::runtime::Builder::new_current_thread().enable_all().build().context("cannot start")?;
    runtime.block_on(tokio::signal::ctrl_c()).context("cannot wait for Ctrl-C")?;
    let seen = bus.seen();
    println!(
        "stopped: {} instructions taken, {} refused, {} statuses sent",
        seen.instructions, seen.bad_packets, seen.statuses
    );
    Ok(ExitCode::SUCCESS)
}
