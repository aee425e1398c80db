//! `pipescout survey` and `pipescout demo` in headless form: open the source, the model and
//! the log, run the pipeline, print a summary a crew can read.

use crate::perception::model::Model;
use crate::profile::{DetectorKind, Profile};
use crate::source::{open_source, RunRecorder};
use crate::survey::{run_headless, SurveySummary};
use crate::surveylog::{new_default_log_path, SurveyLogWriter};
use anyhow::Context;
use std::path::{Path, PathBuf};

pub struct SurveyArgs<'a> {
    pub profile: &'a Profile,
    pub model: Option<&'a Path>,
    pub detector: Option<DetectorKind>,
    pub source: &'a str,
    pub log: Option<PathBuf>,
    pub log_dir: PathBuf,
    pub record: Option<PathBuf>,
    /// Burn the CCTV text overlay into the recorded frames.
    pub record_overlay: bool,
    /// Drive the robot forward at this ground speed (m/s) while surveying.
    pub drive_m_s: Option<f64>,
    pub inject: Option<crate::survey::InjectedFailure>,
    pub defects: super::DefectModel,
    /// Show progress on stderr when it is a terminal (off in a batch: many surveys at once).
    pub progress: bool,
}

/// How a finished survey's summary line starts (a batch prefixes it with the run's name).
pub const SURVEY_COMPLETE: &str = "survey complete";

pub fn run(args: SurveyArgs) -> anyhow::Result<(SurveySummary, PathBuf)> {
    let model = match args.model {
        Some(p) => Some(Model::load(p)?),
        None => None,
    };
    let defects = args.defects.load()?;
    let mut source = open_source(args.source)?;
    let adopted = source
        .frame_size()
        .and_then(|size| args.profile.adopting_frame_size(size));
    let profile = adopted.as_ref().unwrap_or(args.profile);
    let detector = args.detector.unwrap_or(profile.detection.detector);
    let log_path = match args.log {
        Some(l) => l,
        None => new_default_log_path(&args.log_dir, &profile.pipe.name, chrono::Utc::now())?,
    };
    let log = crate::surveylog::LogHandle::spawn(SurveyLogWriter::create(&log_path)?)?;
    let recorder = match &args.record {
        Some(dir) => {
            let started = chrono::Local::now();
            Some(
                RunRecorder::for_survey(dir, profile, args.record_overlay, started)
                    .with_context(|| format!("--record {}", dir.display()))?,
            )
        }
        None => None,
    };
    let model_name = args.model.map(|p| p.display().to_string());
    // Dropped when this function returns, however it returns: the robot is stopped then.
    let live = match args.drive_m_s {
        Some(v) => Some((
            crate::hw::exit::LiveRobot::start(profile, Some(log.clone()))?,
            crate::hw::intent::wheel_rpm(v, &profile.hardware),
        )),
        None => None,
    };
    let drive = live.as_ref().map(|(l, rpm)| crate::survey::HeadlessDrive {
        robot: l.robot().clone(),
        exit: l.exit_request(),
        wheel_rpm: *rpm,
    });
    let summary = run_headless(
        profile,
        model.as_ref().zip(model_name.as_deref()),
        detector,
        source.as_mut(),
        &log,
        crate::survey::HeadlessOptions {
            recorder,
            drive,
            inject: args.inject,
            defects,
            quiet: !args.progress,
        },
    )?;
    if let Some((l, _)) = &live {
        let why = summary
            .ended_by
            .as_deref()
            .map_or("the recording ended".to_string(), |s| {
                format!("{s} received")
            });
        match l.stop_and_tell(&why) {
            Ok(line) => eprintln!("{line}"),
            Err(line) => eprintln!("pipescout: {line}"),
        }
    }
    Ok((summary, log_path))
}

pub fn print_summary(s: &SurveySummary, log: &Path) {
    eprintln!(
        "{SURVEY_COMPLETE}: {}\nlog: {}",
        summary_words(s),
        log.display()
    );
}

/// A finished survey in a crew's words: frames, speed, joints, manholes, defects, chainage.
pub fn summary_words(s: &SurveySummary) -> String {
    format!(
        "{} frames in {:.1} s ({:.0} frames/s), {} joints counted, {} manholes recognised, {} defects, final chainage {:.2} m",
        s.frames,
        s.seconds,
        s.frames as f64 / s.seconds.max(1e-9),
        s.joints,
        s.manholes,
        s.defects,
        s.final_chainage_m,
    )
}
