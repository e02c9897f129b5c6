use clap::Parser;
use std::io::Write;
use std::process::ExitCode;
use tendon::cli::{Cli, run};

fn main() -> ExitCode {
    let cli = Cli::parse();
    match run(cli) {
        Ok(code) => code,
        Err(error) => {
            // One line per problem, each prefixed, so a list of profile problems reads alike.
            // Not eprintln: a terminal that hung up must not turn an error into a panic.
            let mut stderr = std::io::stderr().lock();
            for line in format!("{error:#}").lines() {
                let _ = writeln!(stderr, "tendon: {line}");
            }
            ExitCode::from(1)
        }
    }
}
