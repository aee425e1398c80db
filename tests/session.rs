//! One survey session (issue 12): the headless survey and the console's vision feed are two
//! consumers of the same loop, so the same run gives the same log; and every `t_s` in a
//! log is on one clock, the robot's records and the operator's included.

mod common;

use std::sync::atomic::AtomicBool;
use std::sync::Arc;
use std::time::Duration;

use pipescout::hw::Robot;
use pipescout::profile::Profile;
use pipescout::source::open_source;
use pipescout::surveylog::{LogHandle, SurveyLogWriter};
use pipescout::tui::app::AppEvent;
use pipescout::tui::survey::{spawn_vision, VisionFeed};

/// The log's lines without the header's start time (the only line that may differ).
fn comparable(log: &std::path::Path) -> Vec<String> {
    std::fs::read_to_string(log)
        .unwrap()
        .lines()
        .map(|l| {
            let mut v: serde_json::Value = serde_json::from_str(l).unwrap();
            if v["type"] == "header" {
                v["started_at"] = serde_json::Value::Null;
            }
            if v["type"] == "defect" {
                // Snapshots go beside each log, named after it.
                v["snapshot"] = serde_json::Value::Null;
            }
            v.to_string()
        })
        .collect()
}

/// Run the console's vision feed (no terminal) on `run` into `log`, until it ends.
fn console_feed(
    run: &std::path::Path,
    log: &std::path::Path,
    pace: bool,
    robot: Option<Arc<Robot>>,
) {
    let profile = Profile::demo();
    let handle = LogHandle::spawn(SurveyLogWriter::create(log).unwrap()).unwrap();
    let (tx, rx) = std::sync::mpsc::channel();
    let h = spawn_vision(
        VisionFeed {
            detector: profile.detection.detector,
            profile,
            model: None,
            source: open_source(&run.display().to_string()).unwrap(),
            log: Some(handle.clone()),
            recorder: None,
            pace,
            robot,
            clock: Default::default(),
            // As `pipescout survey` gives the console: the shipped defect detector.
            defects: Some(pipescout::perception::defects::DefectDetector::shipped().unwrap()),
        },
        tx,
        Arc::new(AtomicBool::new(false)),
    )
    .unwrap();
    loop {
        match rx
            .recv_timeout(Duration::from_secs(60))
            .expect("the feed ends")
        {
            AppEvent::SourceEnded => break,
            AppEvent::Hangup(why) => panic!("feed stopped: {why}"),
            _ => {}
        }
    }
    h.join().unwrap();
    handle.sync().unwrap();
}

#[test]
fn headless_and_console_write_the_same_log_from_the_same_run() {
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("run");
    common::synth_short_run(&run, 4);
    let headless = dir.path().join("headless.jsonl");
    let out = std::process::Command::new(common::BIN)
        .args(["survey", "--headless", "--profile"])
        .arg(common::demo_profile())
        .arg("--source")
        .arg(&run)
        .arg("--log")
        .arg(&headless)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let console = dir.path().join("console.jsonl");
    console_feed(&run, &console, false, None);
    let (a, b) = (comparable(&headless), comparable(&console));
    assert!(a.len() > 20, "{} lines", a.len());
    // The header names the source the same way; everything after is the survey itself.
    assert_eq!(a.len(), b.len(), "line counts differ");
    for (i, (x, y)) in a.iter().zip(&b).enumerate() {
        assert_eq!(x, y, "line {} differs", i + 1);
    }
}

/// A paced survey with the robot connected: its records (5 Hz actuator snapshots, commands)
/// lie on the frames' timeline, between the poses written around them, within one frame.
#[test]
fn the_robot_and_the_frames_share_one_clock() {
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("run");
    common::synth_short_run(&run, 5);
    let log = dir.path().join("paced.jsonl");
    let rt = tokio::runtime::Runtime::new().unwrap();
    let profile = Profile::demo();
    // The robot writes into the same log as the session.
    let shared = LogHandle::spawn(SurveyLogWriter::create(&log).unwrap()).unwrap();
    let robot = Arc::new(
        rt.block_on(Robot::start_simulated(&profile, Some(shared.clone())))
            .unwrap(),
    );
    // Let the robot log a while before the survey starts: its clock must be re-aligned.
    std::thread::sleep(Duration::from_millis(700));
    let (tx, rx) = std::sync::mpsc::channel();
    let h = spawn_vision(
        VisionFeed {
            detector: profile.detection.detector,
            profile: profile.clone(),
            model: None,
            source: open_source(&run.display().to_string()).unwrap(),
            log: Some(shared.clone()),
            recorder: None,
            pace: true,
            robot: Some(robot.clone()),
            clock: Default::default(),
            defects: None,
        },
        tx,
        Arc::new(AtomicBool::new(false)),
    )
    .unwrap();
    let mut robot_heartbeat = std::time::Instant::now();
    loop {
        match rx.recv_timeout(Duration::from_millis(50)) {
            Ok(AppEvent::SourceEnded) => break,
            Ok(AppEvent::Hangup(why)) => panic!("{why}"),
            _ => {}
        }
        if robot_heartbeat.elapsed() > Duration::from_millis(100) {
            robot.send(pipescout::hw::OperatorCommand::Heartbeat);
            robot_heartbeat = std::time::Instant::now();
        }
    }
    h.join().unwrap();
    shared.sync().unwrap();
    let frame_period = 1.0 / 5.0;
    let lines: Vec<serde_json::Value> = std::fs::read_to_string(&log)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    let first_pose = lines.iter().position(|v| v["type"] == "pose").unwrap();
    let last_pose = lines.iter().rposition(|v| v["type"] == "pose").unwrap();
    let mut checked = 0;
    let mut last_pose_t: f64 = lines[first_pose]["t_s"].as_f64().unwrap();
    for v in &lines[first_pose..=last_pose] {
        let t = v["t_s"].as_f64();
        match (v["type"].as_str(), t) {
            (Some("pose"), Some(t)) => last_pose_t = t,
            (Some("actuators"), Some(t)) => {
                checked += 1;
                assert!(
                    (t - last_pose_t).abs() <= frame_period * 1.5,
                    "robot record at {t:.3} s beside a pose at {last_pose_t:.3} s: {v}"
                );
            }
            _ => {}
        }
    }
    assert!(checked >= 5, "{checked} robot records between the poses");

    // Replay seeks by `t_s`: a seek to a time shows the pose of that time, within a frame.
    let records = pipescout::surveylog::read_log(&log).unwrap().records;
    for target in [1.0, 2.5, 4.0] {
        let mut clock = pipescout::tui::replay::ReplayClock::new(&records);
        let _ = clock.seek(target);
        let shown = records[..clock.next]
            .iter()
            .rev()
            .find_map(|r| match r {
                pipescout::surveylog::Record::Pose { t_s, .. } => Some(*t_s),
                _ => None,
            })
            .expect("a pose before the seek point");
        assert!(
            (shown - target).abs() <= frame_period + 1e-9,
            "seek to {target} s shows the pose of {shown} s"
        );
    }
}

fn survey_recording(run: &std::path::Path, dir: &std::path::Path, overlay: bool) -> Vec<String> {
    let mut cmd = std::process::Command::new(common::BIN);
    cmd.args(["survey", "--headless", "--profile"])
        .arg(common::demo_profile())
        .arg("--source")
        .arg(run)
        .arg("--log")
        .arg(dir.with_extension("jsonl"))
        .arg("--record")
        .arg(dir);
    if overlay {
        cmd.arg("--record-overlay");
    }
    let out = cmd.output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let mut names: Vec<String> = std::fs::read_dir(dir.join("frames"))
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    names
}

fn decoded(p: &std::path::Path) -> opencv::core::Mat {
    opencv::imgcodecs::imread(&p.display().to_string(), opencv::imgcodecs::IMREAD_COLOR).unwrap()
}

/// `--record-overlay` burns the CCTV text into the recorded pictures, at the top and
/// nowhere else; without it the recorded frames are the received bytes, unchanged.
#[test]
fn record_overlay_burns_text_into_the_top_of_recorded_frames_only_when_asked() {
    use opencv::prelude::*;
    let tmp = tempfile::tempdir().unwrap();
    let run = tmp.path().join("run");
    common::synth_short_run(&run, 6);
    let mut source: Vec<String> = std::fs::read_dir(run.join("frames"))
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    source.sort();

    let plain = tmp.path().join("plain");
    assert_eq!(survey_recording(&run, &plain, false), source);
    for name in &source {
        assert_eq!(
            std::fs::read(run.join("frames").join(name)).unwrap(),
            std::fs::read(plain.join("frames").join(name)).unwrap(),
            "{name} is stored as received"
        );
    }

    let burnt = tmp.path().join("burnt");
    let names = survey_recording(&run, &burnt, true);
    assert_eq!(names.len(), source.len());
    for (src, rec) in source.iter().zip(&names) {
        let a = decoded(&run.join("frames").join(src));
        let b = decoded(&burnt.join("frames").join(rec));
        assert_eq!((a.rows(), a.cols()), (b.rows(), b.cols()));
        let band = a.rows() / 4;
        let (mut in_band, mut below) = (0usize, 0usize);
        for y in 0..a.rows() {
            for x in 0..a.cols() {
                let pa = *a.at_2d::<opencv::core::Vec3b>(y, x).unwrap();
                let pb = *b.at_2d::<opencv::core::Vec3b>(y, x).unwrap();
                if pa != pb {
                    if y < band {
                        in_band += 1;
                    } else {
                        below += 1;
                    }
                }
            }
        }
        assert_eq!(below, 0, "{rec}: the picture changed below the overlay");
        assert!(
            in_band > (a.cols() * band / 20) as usize,
            "{rec}: only {in_band} pixels of the overlay band changed"
        );
    }
}
