//! What each subcommand does, as plain functions of already-parsed arguments, so that
//! `main.rs` stays a command-line parser and tests can call the work directly.

pub mod arm;
pub mod calibrate;
pub mod demo;
pub mod detect_eval;
pub mod inspect;
pub mod profile_check;
pub mod relocalize;
pub mod replay_headless;
pub mod report;
pub mod survey;
pub mod survey_batch;

use crate::profile::Profile;
use std::path::Path;

/// Load a profile from a path, or the embedded demo profile when none is given.
pub fn load_profile(path: Option<&Path>) -> anyhow::Result<Profile> {
    Ok(match path {
        Some(p) => Profile::load(p)?,
        None => Profile::demo(),
    })
}

/// Which defect model a survey or `inspect` uses.
#[derive(Debug, Clone, Default)]
pub enum DefectModel {
    /// The project's own, compiled in (`models/defects.onnx`).
    #[default]
    Shipped,
    /// A model file with its `MODEL.classes.toml` beside it.
    File(std::path::PathBuf),
    /// No defect detection.
    Off,
}

impl DefectModel {
    pub fn from_args(path: Option<std::path::PathBuf>, off: bool) -> DefectModel {
        match (path, off) {
            (_, true) => DefectModel::Off,
            (Some(p), false) => DefectModel::File(p),
            (None, false) => DefectModel::Shipped,
        }
    }

    pub fn load(&self) -> anyhow::Result<Option<crate::perception::defects::DefectDetector>> {
        use crate::perception::defects::DefectDetector;
        Ok(match self {
            DefectModel::Shipped => Some(DefectDetector::shipped()?),
            DefectModel::File(p) => Some(DefectDetector::load(p)?),
            DefectModel::Off => None,
        })
    }
}

/// Human-readable tracing on stderr; `RUST_LOG` overrides the level. OpenCV and FFmpeg are
/// quietened first (see [`quiet_opencv`]).
pub fn init_tracing(verbose: u8) {
    quiet_opencv(verbose);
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
}

/// OpenCV's own warnings (its videoio back-ends, FFmpeg) would print before pipescout's
/// message naming the file; pipescout reports what failed itself. `-v` keeps them, and so
/// does a level the user set in the environment. Called first thing in `main`, before any
/// OpenCV call and before any thread exists (the environment is set here).
fn quiet_opencv(verbose: u8) {
    if verbose > 0 {
        return;
    }
    // OpenCV 4.6 reads these when it is first used: OPENCV_LOG_LEVEL for its own logger,
    // and OPENCV_FFMPEG_LOGLEVEL each time its FFmpeg back-end opens a file, which then
    // sets FFmpeg's level (-8 = AV_LOG_QUIET: no "moov atom not found"). Without it OpenCV
    // leaves FFmpeg at AV_LOG_ERROR, which prints such lines on stderr.
    for (name, quiet) in [
        ("OPENCV_LOG_LEVEL", "SILENT"),
        ("OPENCV_FFMPEG_LOGLEVEL", "-8"),
    ] {
        if std::env::var_os(name).is_none() {
            std::env::set_var(name, quiet);
        }
    }
    let _ = opencv::core::set_log_level(opencv::core::LogLevel::LOG_LEVEL_SILENT);
}
