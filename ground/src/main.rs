//! `ground`: plans, coordinates and (later) flies rendezvous scenarios.

use anyhow::Context as _;
use clap::{Parser, Subcommand};
use rendezvous_ground::report::PlanSummary;
use rendezvous_ground::scenario::{Scenario, ScenarioError};
use rendezvous_ground::team::{TeamPlanError, plan_team};
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Debug, Parser)]
#[command(
    name = "ground",
    version,
    about = "Plan and coordinate minimum-snap trajectories for a team of quadrotors"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Plan every vehicle, coordinate their arrival and print the plan.
    Plan {
        /// Scenario file (JSON); the paper's two-vehicle scenario when left out.
        scenario: Option<PathBuf>,
        /// Print one JSON object instead of a table.
        #[arg(long)]
        json: bool,
    },
}

/// Exit status for input the user has to fix (a bad scenario, an infeasible plan), as for
/// a bad command line.
const EXIT_BAD_INPUT: u8 = 2;

fn main() -> ExitCode {
    let cli = Cli::parse();
    match run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(err) => {
            eprintln!("error: {err:#}");
            let bad_input =
                err.chain().any(|cause| cause.is::<ScenarioError>() || cause.is::<TeamPlanError>());
            ExitCode::from(if bad_input { EXIT_BAD_INPUT } else { 1 })
        }
    }
}

fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Plan { scenario, json } => {
            let scenario = load(scenario.as_deref())?;
            let team =
                plan_team(&scenario).with_context(|| format!("planning scenario {}", scenario.name))?;
            let summary = PlanSummary::of(&scenario.name, &team);
            if json {
                println!("{}", serde_json::to_string_pretty(&summary)?);
            } else {
                print!("{}", summary.to_table());
            }
            Ok(())
        }
    }
}

fn load(path: Option<&std::path::Path>) -> Result<Scenario, ScenarioError> {
    match path {
        Some(path) => Scenario::from_file(path),
        None => Ok(Scenario::paper()),
    }
}
