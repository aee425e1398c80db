//! What each subcommand does, as plain functions of already-parsed arguments, so that
//! `main.rs` stays a command-line parser and tests can call the work directly.

pub mod demo;
pub mod inspect;
pub mod profile_check;
pub mod relocalize;
pub mod replay_headless;
pub mod survey;

use crate::profile::Profile;
use std::path::Path;

/// Load a profile from a path, or the embedded demo profile when none is given.
pub fn load_profile(path: Option<&Path>) -> anyhow::Result<Profile> {
    Ok(match path {
        Some(p) => Profile::load(p)?,
        None => Profile::demo(),
    })
}

/// Human-readable tracing on stderr; `RUST_LOG` overrides the level.
pub fn init_tracing(verbose: u8) {
    let level = match verbose {
        0 => "warn",
        1 => "info",
        _ => "debug",
    };
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new(level));
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .try_init();
    quiet_opencv(verbose);
}

/// OpenCV's own warnings (its videoio back-ends, FFmpeg) would print before pipescout's
/// message naming the file; pipescout reports what failed itself. `-v` keeps them.
fn quiet_opencv(verbose: u8) {
    if verbose > 0 {
        return;
    }
    let _ = opencv::core::set_log_level(opencv::core::LogLevel::LOG_LEVEL_SILENT);
    // FFmpeg's own messages ("moov atom not found") are set up when the library loads,
    // before `main`: only OPENCV_FFMPEG_LOGLEVEL=-8 in the environment silences them.
}
