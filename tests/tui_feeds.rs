//! The console's feeds, without a terminal: the survey pipeline on its own thread sends
//! records, pictures and its rate through the one channel (and writes the log); the replay
//! feed obeys pause, step and seek, resetting the console when seeking back.

use pipescout::profile::Profile;
use pipescout::source::open_source;
use pipescout::surveylog::{read_log, LogHandle, Record, SurveyLogWriter};
use pipescout::synth::{synthesize, SynthOptions};
use pipescout::tui::app::AppEvent;
use pipescout::tui::survey::{spawn_vision, VisionFeed};
use pipescout::tui::ReplayControl;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;
use std::time::Duration;

#[test]
fn vision_thread_sends_records_and_pictures_through_one_channel_and_logs_them() {
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("run");
    let profile = Profile::demo();
    synthesize(
        &profile,
        &run,
        &SynthOptions {
            max_length_m: Some(3.0),
            ..SynthOptions::default()
        },
    )
    .unwrap();
    let log_path = dir.path().join("log.jsonl");
    let log = LogHandle::spawn(SurveyLogWriter::create(&log_path).unwrap()).unwrap();
    let (tx, rx) = std::sync::mpsc::channel();
    let h = spawn_vision(
        VisionFeed {
            detector: profile.detection.detector,
            profile,
            model: None,
            source: open_source(&run.display().to_string()).unwrap(),
            log: Some(log),
            recorder: None,
            pace: false,
            robot: None,
            clock: Default::default(),
            defects: None,
        },
        tx,
        Arc::new(AtomicBool::new(false)),
    )
    .unwrap();
    let (mut poses, mut pictures, mut ended) = (0, 0, false);
    while let Ok(ev) = rx.recv_timeout(Duration::from_secs(60)) {
        match ev {
            AppEvent::Record(Record::Pose { .. }) => poses += 1,
            AppEvent::Camera(c) => {
                assert!(c.width <= 160 && c.width > 0);
                pictures += 1;
            }
            AppEvent::SourceEnded => {
                ended = true;
                break;
            }
            _ => {}
        }
    }
    h.join().unwrap();
    assert!(ended, "the feed says when the source is exhausted");
    assert!(poses > 50, "{poses} poses");
    assert!(pictures >= 1);
    let logged = read_log(&log_path).unwrap().records;
    assert!(matches!(logged.first(), Some(Record::Header { .. })));
    assert!(matches!(logged.last(), Some(Record::Summary { .. })));
    let logged_poses = logged
        .iter()
        .filter(|r| matches!(r, Record::Pose { .. }))
        .count();
    assert_eq!(logged_poses, poses, "every pose shown is in the log");

    // Replaying that log over its run draws each frame with the ring its pose line carries.
    let rings: std::collections::HashMap<u64, pipescout::surveylog::RingSeen> = logged
        .iter()
        .filter_map(|r| match r {
            Record::Pose {
                frame,
                ring: Some(c),
                ..
            } => Some((*frame, *c)),
            _ => None,
        })
        .collect();
    assert!(!rings.is_empty(), "a 3 m demo run passes joints");
    let (tx, rx) = std::sync::mpsc::channel();
    let (ctx, crx) = std::sync::mpsc::channel();
    let h = pipescout::tui::replay::spawn_feed(logged, Some(run.clone()), tx, crx).unwrap();
    ctx.send(ReplayControl::Speed(64.0)).unwrap();
    let (mut drawn, mut plain) = (0, 0);
    while let Ok(ev) = rx.recv_timeout(Duration::from_secs(10)) {
        match ev {
            AppEvent::Camera(c) => match (c.circle, rings.get(&c.frame)) {
                (Some(shown), Some(logged)) => {
                    // 320 px frames shown 160 px across: half scale.
                    assert!(
                        (shown.r * 2.0 - logged.r).abs() < 1e-9,
                        "{shown:?} {logged:?}"
                    );
                    assert!((shown.cx * 2.0 - logged.cx).abs() < 1e-9);
                    drawn += 1;
                }
                (None, None) => plain += 1,
                (shown, logged) => panic!("frame {}: shown {shown:?}, logged {logged:?}", c.frame),
            },
            AppEvent::SourceEnded => break,
            _ => {}
        }
    }
    drop(ctx);
    h.join().unwrap();
    assert!(
        drawn > 0 && plain > 0,
        "{drawn} frames with a ring, {plain} without"
    );
}

fn pose(t: f64) -> Record {
    Record::pose((t * 10.0) as u64, t, t * 0.3)
}

#[test]
fn replay_feed_pauses_steps_and_resets_the_console_when_seeking_back() {
    let records: Vec<Record> = (0..300).map(|i| pose(i as f64 * 0.1)).collect();
    let (tx, rx) = std::sync::mpsc::channel();
    let (ctx, crx) = std::sync::mpsc::channel();
    let h = pipescout::tui::replay::spawn_feed(records, None, tx, crx).unwrap();
    ctx.send(ReplayControl::Speed(64.0)).unwrap();
    // Let it play to the end at 64× (30 s of survey in about half a second).
    let mut last_t = 0.0;
    loop {
        match rx
            .recv_timeout(Duration::from_secs(5))
            .expect("replay events")
        {
            AppEvent::Record(Record::Pose { t_s, .. }) => last_t = t_s,
            AppEvent::SourceEnded => break,
            _ => {}
        }
    }
    assert!((last_t - 29.9).abs() < 1e-9);
    ctx.send(ReplayControl::SeekBy(-20.0)).unwrap();
    ctx.send(ReplayControl::Step).unwrap();
    let mut saw_reset = false;
    let mut status = None;
    while let Ok(ev) = rx.recv_timeout(Duration::from_millis(300)) {
        match ev {
            AppEvent::Reset => saw_reset = true,
            AppEvent::Replay(s) => status = Some(s),
            _ => {}
        }
    }
    assert!(saw_reset, "seeking back resets the console");
    let s = status.expect("status sent");
    assert!(s.paused, "a step pauses");
    assert!((s.position_s - 10.0).abs() < 0.2, "{s:?}");
    drop(rx);
    drop(ctx);
    h.join().unwrap();
}
