//! `sama`: the command-line program (DESIGN.md §4).
//!
//! Every command that reports numbers takes `--json` and then prints one JSON document on
//! stdout; human text goes to stderr. Errors on user input print one line on stderr naming the
//! file, the field and the rule, and exit with code 2.

/// `eprintln!` that does not panic when stderr cannot be written (a closed pipe, a full disk):
/// the human text is a courtesy, and the exit code still says how the command ended.
macro_rules! say {
    ($($arg:tt)*) => {{
        use std::io::Write as _;
        let _ = writeln!(std::io::stderr(), $($arg)*);
    }};
}

mod commands;
mod output;
mod reproduce;
mod train;

use std::process::ExitCode;

use clap::{Parser, Subcommand};

/// Robust, adaptive neural multirotor control learned from a Robust Tube MPC expert.
#[derive(Parser, Debug)]
#[command(name = "sama", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Fly one episode and report APE; optionally log every 2 ms step as CSV.
    Simulate(commands::SimulateArgs),
    /// Print the hover model, LQR design and allocation for a parameter vector.
    Inspect(commands::InspectArgs),
    /// Train a policy into a run directory: Phase 1 (DAgger with tube-guided augmentation from
    /// the RTMPC expert), then Phase 2 (the adaptation module).
    Train(train::TrainArgs),
    /// APE and robustness of each controller over seeded episodes (and R² of ẑ for sama).
    Eval(commands::EvalArgs),
    /// Time each controller's action over one episode of the trajectory (paper Table III).
    Bench(commands::BenchArgs),
    /// Regenerate the paper's tables and figures (Table II-III, Fig. 3-7) with a report.
    Reproduce(reproduce::ReproduceArgs),
}

fn main() -> ExitCode {
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        Err(e) => {
            // Help and version are not errors; usage errors exit 2 as clap does.
            let code = if e.use_stderr() { 2 } else { 0 };
            let _ = e.print();
            return ExitCode::from(code);
        }
    };
    let result = match cli.command {
        Command::Simulate(args) => commands::simulate(&args),
        Command::Inspect(args) => commands::inspect(&args),
        Command::Bench(args) => commands::bench(&args),
        Command::Eval(args) => commands::eval(&args),
        Command::Train(args) => train::train(&args),
        Command::Reproduce(args) => reproduce::reproduce(&args),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            // One line: the chain of causes joined.
            let msg = format!("{e:#}").replace('\n', " ");
            say!("error: {msg}");
            ExitCode::from(2)
        }
    }
}
