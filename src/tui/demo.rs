//! `pipescout demo` for the console: a live survey of the profile's synthetic pipe with the
//! built-in simulated robot. Nothing in it is a stand-in: the camera is a [`SimCamera`]
//! that renders the pipe from where the simulated wheels have carried the robot, the robot
//! is the hardware layer's simulated robot behind the real safety gate (drivers, Modbus RTU
//! and SLCAN bytes over pty pairs), and the survey is the same [`crate::survey::Session`]
//! as `pipescout survey`. Defects are what the shipped detector finds in the rendered frames.

use super::app::Mode;
use super::keys::KeyConfig;
use super::runner::LoopStats;
use super::survey::{run_survey, SurveyConsole};
use crate::hw::exit::LiveRobot;
use crate::perception::model::Model;
use crate::profile::Profile;
use crate::source::RunRecorder;
use crate::surveylog::{LogHandle, SurveyLogWriter};
use crate::synth::camera::SimCamera;
use std::path::PathBuf;

/// How the demo runs.
#[derive(Debug, Clone, Default)]
pub struct DemoOptions {
    pub seed: u64,
    /// Survey log to write (poses, joints, manholes, the robot's records, operator actions).
    pub log: Option<PathBuf>,
    /// Also store the simulated camera's frames as a recorded run (replayable with pictures).
    pub record: Option<PathBuf>,
    /// Burn the CCTV text overlay into the recorded frames (`--record-overlay`).
    pub record_overlay: bool,
    /// Render frames as fast as the machine can (for latency measurements) instead of at
    /// the profile's frame rate.
    pub full_speed: bool,
    /// A trained model (manhole recognition, keypoint joints), as `pipescout train` writes.
    pub model: Option<(Model, String)>,
}

/// Run the demo in the console until the operator quits. Returns the loop's measurements;
/// the robot is stopped (and the stop answered) before it returns.
pub fn run_demo(
    profile: &Profile,
    keys: KeyConfig,
    opts: &DemoOptions,
) -> anyhow::Result<LoopStats> {
    use anyhow::Context;
    let mut profile = profile.clone();
    // The demo's robot is always the built-in simulator, whatever the profile says.
    profile.hardware.simulated = true;
    let log_path = match &opts.log {
        Some(p) => p.clone(),
        None => crate::surveylog::new_default_log_path(
            std::path::Path::new("logs"),
            &profile.pipe.name,
            chrono::Utc::now(),
        )?,
    };
    let log = LogHandle::spawn(
        SurveyLogWriter::create(&log_path)
            .with_context(|| format!("{}: cannot create the survey log", log_path.display()))?,
    )?;
    let recorder = match &opts.record {
        Some(d) => Some(
            RunRecorder::for_survey(d, &profile, opts.record_overlay, chrono::Local::now())
                .with_context(|| format!("--record {}", d.display()))?,
        ),
        None => None,
    };
    let live = LiveRobot::start(&profile, Some(log.clone()))?;
    let robot = live.robot().clone();
    // The camera is where the simulated wheels have carried the robot.
    let position = Box::new(move || robot.odometry_m());
    let camera = SimCamera::new(&profile, opts.seed, position, opts.full_speed);
    let stats = run_survey(SurveyConsole {
        mode: Mode::Demo,
        detector: profile.detection.detector,
        source: Box::new(camera),
        log,
        recorder,
        keys,
        pace: false,
        robot: Some(live.robot().clone()),
        model: opts.model.clone(),
        defects: Some(crate::perception::defects::DefectDetector::shipped()?),
        profile,
    });
    drop(live);
    stats
}
