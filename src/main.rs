use clap::Parser;
use std::process::ExitCode;
use tendon::cli::{Cli, run};

fn main() -> ExitCode {
    let cli = Cli::parse();
    match run(cli) {
        Ok(code) => code,
        Err(error) => {
            // One line per problem, each prefixed, so a list of profile problems reads alike.
            for line in format!("{error:#}").lines() {
                eprintln!("tendon: {line}");
            }
            ExitCode::from(1)
        }
    }
}
