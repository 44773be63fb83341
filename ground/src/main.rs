//! `ground`: plans, coordinates and flies rendezvous scenarios, and lands vehicles left in
//! the air. Flags become ready objects in [`cli`]; each command runs in [`cli::commands`].

mod cli;

use clap::Parser as _;
use rendezvous_ground::planning::team::TeamPlanError;
use rendezvous_ground::scenario::ScenarioError;
use std::process::ExitCode;

fn main() -> ExitCode {
    let args = cli::Cli::parse();
    rendezvous_common::process::init_tracing();
    match cli::commands::run(args) {
        Ok(code) => code,
        Err(err) => {
            eprintln!("error: {err:#}");
            let bad_input =
                err.chain().any(|cause| cause.is::<ScenarioError>() || cause.is::<TeamPlanError>());
            ExitCode::from(if bad_input { cli::commands::EXIT_BAD_INPUT } else { 1 })
        }
    }
}
