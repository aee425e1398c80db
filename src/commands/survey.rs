//! `pipescout survey` and `pipescout demo` in headless form: open the source, the model and
//! the log, run the pipeline, print a summary a crew can read.

use crate::perception::model::Model;
use crate::profile::{DetectorKind, Profile};
use crate::source::{open_source, RunRecorder};
use crate::survey::{run_headless, SurveySummary};
use crate::surveylog::{default_log_path, SurveyLogWriter};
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
}

pub fn run(args: SurveyArgs) -> anyhow::Result<(SurveySummary, PathBuf)> {
    let model = match args.model {
        Some(p) => Some(Model::load(p)?),
        None => None,
    };
    let detector = args.detector.unwrap_or(args.profile.detection.detector);
    let mut source = open_source(args.source)?;
    let log_path = args.log.unwrap_or_else(|| {
        default_log_path(&args.log_dir, &args.profile.pipe.name, chrono::Utc::now())
    });
    let mut log = SurveyLogWriter::create(&log_path)?;
    let mut recorder = match &args.record {
        Some(dir) => {
            Some(RunRecorder::create(dir).with_context(|| format!("--record {}", dir.display()))?)
        }
        None => None,
    };
    let model_name = args.model.map(|p| p.display().to_string());
    let summary = run_headless(
        args.profile,
        model.as_ref().zip(model_name.as_deref()),
        detector,
        source.as_mut(),
        &mut log,
        recorder.as_mut(),
    )?;
    Ok((summary, log_path))
}

pub fn print_summary(s: &SurveySummary, log: &Path) {
    eprintln!(
        "survey complete: {} frames in {:.1} s ({:.0} frames/s), {} joints counted, {} manholes recognised, final chainage {:.2} m\nlog: {}",
        s.frames,
        s.seconds,
        s.frames as f64 / s.seconds.max(1e-9),
        s.joints,
        s.manholes,
        s.final_chainage_m,
        log.display()
    );
}

/// Start the robot the profile's `[hardware]` section describes (the simulated robot when it
/// says `simulated = true`) on a runtime that the caller keeps alive for the survey.
pub fn start_robot(
    profile: &Profile,
    log: Option<crate::hw::SharedLog>,
) -> anyhow::Result<(tokio::runtime::Runtime, std::sync::Arc<crate::hw::Robot>)> {
    let rt = tokio::runtime::Runtime::new()?;
    let robot = if profile.hardware.simulated {
        rt.block_on(crate::hw::Robot::start_simulated(profile, log))
    } else {
        rt.block_on(crate::hw::Robot::start(&profile.hardware, log))
    }
    .context("starting the robot's devices (set [hardware] simulated = true to survey with the simulated robot)")?;
    robot.install_panic_estop();
    Ok((rt, std::sync::Arc::new(robot)))
}
