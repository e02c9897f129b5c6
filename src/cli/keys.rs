//! `tendon keygen` and the `--key` of everything that speaks the link: which
//! links may go without a key (this machine and serial lines only).

use crate::link::auth::Key;
use anyhow::bail;
use clap::Args;
use std::net::ToSocketAddrs;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

#[derive(Debug, Args)]
pub struct KeygenArgs {
    /// Where to write the new key (never over an existing file; mode 0600).
    #[arg(value_name = "FILE")]
    pub file: PathBuf,
}

pub fn keygen(args: &KeygenArgs) -> anyhow::Result<ExitCode> {
    Key::generate(&args.file)?;
    super::out(&format!(
        "wrote a new link key to {} (readable by you only)\n\
         give the same file to the pack and the console: --key {}\n\
         copy it only over a channel you trust (scp, a USB stick), never by e-mail or chat\n",
        args.file.display(),
        args.file.display()
    ))?;
    Ok(ExitCode::SUCCESS)
}

/// Whether every address `host` (HOST:PORT) names is on this machine.
fn loopback(host: &str) -> bool {
    host.to_socket_addrs().is_ok_and(|mut addrs| addrs.all(|a| a.ip().to_canonical().is_loopback()))
}

/// The key for a link to or from `udp` (`None`: serial or in-process): the
/// file's, or without one the all-zero key, allowed only on this machine.
pub fn link_key(file: Option<&Path>, udp: Option<&str>, flag: &str) -> anyhow::Result<Key> {
    match (file, udp) {
        (Some(path), _) => Ok(Key::load(path)?),
        (None, Some(host)) if !loopback(host) => bail!(
            "{flag} {host} has no --key: a link beyond this machine must be authenticated, or anyone on the \
             network could command the robot; make a key with `tendon keygen FILE`, copy it to the other end, \
             and give both --key FILE"
        ),
        (None, _) => Ok(Key::unauthenticated()),
    }
}
