//! The pipescout command line. This file only parses arguments and hands them to the
//! library (`pipescout::commands`); all the work lives there.

use anyhow::Result;
use clap::{Parser, Subcommand};
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Parser)]
#[command(name = "pipescout", version, about = "Survey a sewer pipe with a robot: where it is, what is wrong, and drive it.", long_about = None)]
struct Cli {
    /// More log output on stderr (repeat for more).
    #[arg(short, long, global = true, action = clap::ArgAction::Count)]
    verbose: u8,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Check pipe profiles and print a summary of each.
    Profile {
        #[command(subcommand)]
        action: ProfileAction,
    },
    /// Render a synthetic recorded run of a profile's pipe (frames, run.csv, labels, truth).
    Synth {
        /// Pipe profile (TOML); default: the embedded demo pipe.
        #[arg(long)]
        profile: Option<PathBuf>,
        /// Output run directory (created; must not already hold a run).
        #[arg(long)]
        out: PathBuf,
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Pipe look: concrete, clay, plastic, brick or random (default: the profile's).
        #[arg(long)]
        look: Option<String>,
        /// Odometry: drift, exact or none (default: the profile's).
        #[arg(long)]
        odometry: Option<String>,
        /// Render only the first METRES of the pipe.
        #[arg(long)]
        max_length: Option<f64>,
        /// Frames per second (default: the profile's).
        #[arg(long)]
        fps: Option<f64>,
    },
}

#[derive(Subcommand)]
enum ProfileAction {
    /// Validate profiles: errors name file, line, column and key.
    Check {
        #[arg(required = true)]
        files: Vec<PathBuf>,
    },
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    pipescout::commands::init_tracing(cli.verbose);
    match run(cli) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("pipescout: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

fn run(cli: Cli) -> Result<ExitCode> {
    use pipescout::commands as cmd;
    match cli.command {
        Command::Profile {
            action: ProfileAction::Check { files },
        } => {
            let failed =
                cmd::profile_check::run(&files, &mut std::io::stdout(), &mut std::io::stderr());
            Ok(if failed == 0 {
                ExitCode::SUCCESS
            } else {
                ExitCode::FAILURE
            })
        }
        Command::Synth {
            profile,
            out,
            seed,
            look,
            odometry,
            max_length,
            fps,
        } => {
            let profile = cmd::load_profile(profile.as_deref())?;
            let opts = pipescout::synth::SynthOptions {
                seed,
                look,
                odometry,
                max_length_m: max_length,
                fps,
            };
            let s = pipescout::synth::synthesize(&profile, &out, &opts)?;
            eprintln!(
                "{}: {} frames ({} look, {} joints), {:.1} MB, {:.1} s ({:.0} frames/s)",
                out.display(),
                s.frames,
                s.look,
                s.joints,
                s.bytes as f64 / 1e6,
                s.seconds,
                s.frames as f64 / s.seconds.max(1e-9)
            );
            Ok(ExitCode::SUCCESS)
        }
    }
}
