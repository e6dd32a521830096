//! `sunline`: the command line of the sunline sun-sensor toolkit.

mod budget;
mod calibrate;
mod campaign;
mod centroid;
mod emulator;
mod logger;
mod paper;
mod plots;
mod simulate;

use std::process::ExitCode;

use clap::{Parser, Subcommand};

/// sunline: simulate, test, calibrate and judge pinhole (APS) sun sensors.
#[derive(Parser)]
#[command(name = "sunline", version, about, long_about = None)]
struct Cli {
    /// Log what the drivers send and receive (-v: info, -vv: every line on the wire).
    #[arg(short, long, global = true, action = clap::ArgAction::Count)]
    verbose: u8,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Find and centroid the sun spots of image files (FITS, 16-bit PNG, TIFF).
    Centroid(centroid::Args),
    /// Run test campaigns into a store (SQLite), report on them, export them.
    Campaign(campaign::Args),
    /// The paper in one command: its campaign on the twin, every calibration, Tables 4–10.
    Paper(paper::Args),
    /// What each effect of the twin costs, alone, after calibration (an error budget).
    Budget(budget::Args),
    /// Fit a calibration (nominal, least squares, neural networks) to a campaign store.
    Calibrate(calibrate::CalibrateArgs),
    /// Judge a calibration file on a campaign store: the paper's statistics per set and axis.
    Evaluate(calibrate::EvaluateArgs),
    /// Write a calibration file as Rust source that the no_std core evaluates bit for bit.
    Codegen(calibrate::CodegenArgs),
    /// Simulate frames of a sensor on the test facility (the digital twin) as FITS files.
    Simulate(simulate::Args),
    /// Emulate PI rotation-stage controllers (GCS 2.0 or Mercury native) on TCP or a pty.
    StageEmulator(emulator::Args),
}

/// A closed pipe (`sunline … | head`) ends the process quietly, as it does any Unix filter,
/// instead of a panic in `println!`: Rust ignores SIGPIPE by default, this restores it.
#[cfg(unix)]
#[allow(unsafe_code)]
fn quiet_on_closed_pipe() {
    // SAFETY: called first in `main`, before any other thread exists; setting SIGPIPE back
    // to its default disposition touches nothing else of the process.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
}

fn main() -> ExitCode {
    #[cfg(unix)]
    quiet_on_closed_pipe();
    let cli = Cli::parse();
    logger::init(cli.verbose);
    let result = match cli.command {
        Command::Centroid(args) => centroid::run(&args),
        Command::Simulate(args) => simulate::run(&args),
        Command::Campaign(args) => campaign::run(&args),
        Command::Paper(args) => paper::run(&args),
        Command::Budget(args) => budget::run(&args),
        Command::Calibrate(args) => calibrate::run_calibrate(&args),
        Command::Evaluate(args) => calibrate::run_evaluate(&args),
        Command::StageEmulator(args) => emulator::run(&args),
        Command::Codegen(args) => calibrate::run_codegen(&args),
    };
    match result {
        Ok(code) => code,
        Err(e) => {
            eprintln!("sunline: error: {e:#}");
            ExitCode::from(2)
        }
    }
}
