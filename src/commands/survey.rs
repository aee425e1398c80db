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

/// `pipescout survey` as the command line gives it: one source headless or with the console,
/// or several sources at once (headless only).
pub struct SurveyCommand {
    pub headless: bool,
    pub profile: PathBuf,
    pub model: Option<PathBuf>,
    pub sources: Vec<String>,
    pub log: Option<PathBuf>,
    pub log_dir: PathBuf,
    pub jobs: Option<usize>,
    pub detector: Option<DetectorKind>,
    pub record: Option<PathBuf>,
    pub record_overlay: bool,
    pub drive_m_s: Option<f64>,
    pub inject: Option<crate::survey::InjectedFailure>,
    pub defects: super::DefectModel,
}

/// Run `pipescout survey`: the batch, the console (with a terminal and without
/// `--headless`) or the headless survey; the exit code says how it ended.
pub fn command(c: SurveyCommand) -> anyhow::Result<std::process::ExitCode> {
    use std::process::ExitCode;
    let profile = super::load_profile(Some(&c.profile))?;
    if c.sources.len() > 1 {
        return batch(&c, &profile);
    }
    let source = c.sources.first().cloned().unwrap_or_default();
    if !c.headless && crate::tui::runner::have_terminal() {
        return console(c, profile, &source);
    }
    let (summary, log) = run(SurveyArgs {
        profile: &profile,
        model: c.model.as_deref(),
        detector: c.detector,
        source: &source,
        log: c.log,
        log_dir: c.log_dir,
        record: c.record,
        record_overlay: c.record_overlay,
        drive_m_s: c.drive_m_s,
        inject: c.inject,
        defects: c.defects,
        progress: true,
    })?;
    print_summary(&summary, &log);
    Ok(match &summary.ended_by {
        Some(why) => {
            eprintln!("survey ended early by {why}");
            ExitCode::from(130)
        }
        None => ExitCode::SUCCESS,
    })
}

/// Several sources at once: what takes one source only is refused before anything starts.
fn batch(c: &SurveyCommand, profile: &Profile) -> anyhow::Result<std::process::ExitCode> {
    let refuse = [
        (!c.headless, "several sources are surveyed only --headless"),
        (
            c.log.is_some(),
            "--log names one log: with several sources use --log-dir",
        ),
        (c.record.is_some(), "--record takes one source"),
        (
            c.drive_m_s.is_some(),
            "--drive takes one source (one robot)",
        ),
        (c.inject.is_some(), "--inject-failure takes one source"),
    ];
    if let Some((_, why)) = refuse.iter().find(|(bad, _)| *bad) {
        anyhow::bail!("{why}");
    }
    let report = super::survey_batch::run(&super::survey_batch::BatchArgs {
        profile,
        model: c.model.as_deref(),
        detector: c.detector,
        sources: &c.sources,
        log_dir: &c.log_dir,
        jobs: c.jobs.unwrap_or(0),
        defects: c.defects.clone(),
    })?;
    super::survey_batch::print_report(&report);
    Ok(if report.failed().next().is_some() {
        std::process::ExitCode::FAILURE
    } else {
        std::process::ExitCode::SUCCESS
    })
}

/// The operator's console on the live robot.
fn console(
    c: SurveyCommand,
    profile: Profile,
    source: &str,
) -> anyhow::Result<std::process::ExitCode> {
    let model = match &c.model {
        Some(p) => Some((Model::load(p)?, p.display().to_string())),
        None => None,
    };
    let log = match c.log {
        Some(l) => l,
        None => new_default_log_path(&c.log_dir, &profile.pipe.name, chrono::Utc::now())?,
    };
    let recorder = match &c.record {
        Some(d) => Some(RunRecorder::for_survey(
            d,
            &profile,
            c.record_overlay,
            chrono::Local::now(),
        )?),
        None => None,
    };
    let shared_log = crate::surveylog::LogHandle::spawn(SurveyLogWriter::create(&log)?)?;
    // Stops the robot (and waits for the answers) however this function is left.
    let live = crate::hw::exit::LiveRobot::start(&profile, Some(shared_log.clone()))?;
    let console = crate::tui::survey::SurveyConsole {
        mode: crate::tui::app::Mode::Live,
        detector: c.detector.unwrap_or(profile.detection.detector),
        source: open_source(source)?,
        log: shared_log,
        recorder,
        keys: profile.keys.with_user_config()?,
        pace: true,
        robot: Some(live.robot().clone()),
        model,
        defects: c.defects.load()?,
        profile,
    };
    let stats = crate::tui::survey::run_survey(console)?;
    crate::tui::runner::report_latency(&stats);
    eprintln!("log: {}", log.display());
    Ok(std::process::ExitCode::SUCCESS)
}
