use clap::Parser;
use std::process::ExitCode;
use tendon::cli::{Cli, run};

fn main() -> ExitCode {
    let cli = Cli::parse();
    match run(cli) {
        Ok(code) => code,
        Err(error) => {
            eprintln!("tendon: {error:#}");
            ExitCode::from(1)
        }
    }
}
