//! The console's cleaning workflow on the simulated robot in the demo's 450 mm pipe, through
//! the console's state (no terminal): a detected root defect, the cutter fitted with `t`,
//! `enter`, then `n` for each step (and `y` to move onto the target), the console fed the
//! robot's state and the estimate as the UI loop would, every intent through the real gate,
//! until a `cleaned` record is logged. Nothing the gate refuses on the way. Twice: with a
//! defect line as the detector writes it, and with the one a headless survey of a synthetic
//! pipe actually logged (detection → localization → cleaning).

mod common;

use crossterm::event::{KeyCode, KeyEvent, KeyModifiers};
use pipescout::hw::Robot;
use pipescout::profile::Profile;
use pipescout::surveylog::Record;
use pipescout::tui::app::{App, AppEvent, DefectStatus, Effect, Mode, PipeInfo};
use pipescout::tui::robot_link::{robot_view, HwGate};
use pipescout::tui::{IntentSink, KeyConfig};
use std::sync::Arc;
use std::time::{Duration, Instant};

fn profile() -> Profile {
    let mut p = Profile::demo();
    p.hardware.rs485[0].timeout_ms = 60;
    p.hardware.can.timeout_ms = 60;
    p.hardware.press.max_speed_mm_s = 100.0;
    p.cleaning.slow_within_m = 0.3;
    p
}

struct Console {
    app: App,
    gate: HwGate,
    robot: Arc<Robot>,
    start_m: f64,
    t0: Instant,
    refused: Vec<String>,
    logged: Vec<Record>,
}

impl Console {
    fn apply(&mut self, fx: Vec<Effect>) {
        for e in fx {
            match e {
                Effect::Robot(intent) => {
                    let words = self.app.describe(&intent);
                    if let Err(why) = self.gate.send(intent) {
                        self.refused.push(format!("{words}: {why}"));
                    }
                }
                Effect::LogRecord(r) => self.logged.push(r),
                _ => {}
            }
        }
    }

    fn key(&mut self, c: KeyCode) {
        let fx = self
            .app
            .handle(AppEvent::Key(KeyEvent::new(c, KeyModifiers::NONE)));
        self.apply(fx);
    }

    /// One UI-loop round: the estimate, the clock, the robot's state.
    fn round(&mut self) {
        let s = self.robot.state().borrow().clone();
        let t_s = self.t0.elapsed().as_secs_f64();
        self.app.handle(AppEvent::Record(Record::pose(
            0,
            t_s,
            self.start_m + s.odometry_m,
        )));
        self.app.handle(AppEvent::Tick {
            mono_s: t_s,
            wall: String::new(),
        });
        let tool = *self.gate.tool.lock().unwrap();
        let view = robot_view(&s, &self.gate.profile.hardware, tool);
        self.app.handle(AppEvent::Robot(view));
        let fx = self.app.handle(AppEvent::RobotState(Arc::new(s)));
        self.apply(fx);
        self.gate.heartbeat();
    }

    /// Rounds every 20 ms until `done` (the step ticked on the console).
    async fn until(&mut self, what: &str, limit: Duration, done: impl Fn(&App) -> bool) {
        let t = Instant::now();
        while !done(&self.app) {
            self.round();
            assert!(
                t.elapsed() < limit,
                "waiting for {what}; refused {:#?}; events {:#?}",
                self.refused,
                self.app.events.iter().take(8).collect::<Vec<_>>()
            );
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
    }
}

fn steps_done(a: &App) -> usize {
    a.cleaning.as_ref().map_or(0, |c| c.work.steps_done())
}

/// The console, with the simulated robot started and its e-stop released, is given `defect`
/// (a survey log's `defect` line), fits the cutter and cleans it. Returns the `cleaning`
/// record it logged.
async fn clean_with_the_console(profile: &Profile, defect: Record) -> Record {
    let wanted_frame = match &defect {
        Record::Defect { frame, .. } => *frame,
        other => panic!("not a defect line: {other:?}"),
    };
    let robot = Arc::new(Robot::start_simulated(profile, None).await.unwrap());
    common::devices_ready(&robot).await;
    let shared = Arc::new(profile.clone());
    let mut app = App::new(
        Mode::Demo,
        PipeInfo::from_profile(profile),
        KeyConfig::default(),
        true,
    )
    .unwrap();
    app.profile = Some(shared.clone());
    let mut c = Console {
        app,
        gate: HwGate::new(robot.clone(), shared),
        robot: robot.clone(),
        start_m: profile.start_chainage_m(),
        t0: Instant::now(),
        refused: Vec::new(),
        logged: Vec::new(),
    };
    c.apply(vec![Effect::Robot(
        pipescout::tui::OperatorIntent::ReleaseEStop,
    )]);
    c.round();
    c.app.handle(AppEvent::Record(defect));
    c.key(KeyCode::Char('3'));
    c.key(KeyCode::Char('t'));
    c.round();
    assert!(c.app.defect_fits_tool(0), "the cutter cleans roots");
    c.key(KeyCode::Enter);
    assert!(c.app.cleaning.is_some(), "{:?}", c.app.cleaning_refusal);
    c.key(KeyCode::Char('n'));
    // Asked again while driving: refused, nothing ticked.
    c.key(KeyCode::Char('n'));
    assert!(c
        .app
        .cleaning_refusal
        .as_deref()
        .is_some_and(|r| r.contains("waiting for the devices")));
    assert_eq!(steps_done(&c.app), 0);
    c.until("the work area", Duration::from_secs(90), |a| {
        steps_done(a) >= 1
    })
    .await;
    for (step, want) in [(2, "press"), (3, "approach")] {
        c.key(KeyCode::Char('n'));
        c.until(want, Duration::from_secs(30), |a| steps_done(a) >= step)
            .await;
    }
    c.key(KeyCode::Char('n'));
    c.key(KeyCode::Char('y'));
    c.until("the target", Duration::from_secs(30), |a| {
        steps_done(a) >= 4
    })
    .await;
    c.key(KeyCode::Char('n'));
    c.until("the tool", Duration::from_secs(10), |a| steps_done(a) >= 5)
        .await;
    c.key(KeyCode::Char('n'));
    c.until("the outcome", Duration::from_secs(40), |a| {
        a.defects[0].status == DefectStatus::Cleaned
    })
    .await;
    assert!(c.refused.is_empty(), "the gate refused: {:#?}", c.refused);
    let rec = c
        .logged
        .iter()
        .find(|r| matches!(r, Record::Cleaning { .. }))
        .expect("a cleaning record for the log");
    match rec {
        Record::Cleaning {
            outcome,
            tool,
            defect_frame,
            ..
        } => assert_eq!(
            (outcome.as_str(), tool.as_str(), *defect_frame),
            ("cleaned", "cutter", wanted_frame)
        ),
        other => panic!("{other:?}"),
    }
    eprintln!("logged {rec:?} after {:.1} s", c.t0.elapsed().as_secs_f64());
    rec.clone()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_console_cleans_a_root_defect_in_the_demo_pipe_on_the_simulated_robot() {
    let defect = Record::Defect {
        frame: 30,
        t_s: 1.2,
        class: "roots".into(),
        confidence: 0.81,
        chainage_m: 1.2,
        depth_m: Some(0.62),
        code: "BBA".into(),
        clock: Some(2.0),
        source: None,
        remark: None,
        continuous: None,
        detected: Default::default(),
    };
    clean_with_the_console(&profile(), defect).await;
}

/// Detection → localization → cleaning (SCR's workflow, issue 16's end-to-end case): a
/// synthetic demo pipe with roots at 2.5 m, 2 o'clock is surveyed headless with the shipped
/// defect detector; the roots line that survey logs — its chainage from the estimator, not
/// the scene — is what the console is given to clean.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn roots_found_by_a_survey_are_cleaned_by_the_console() {
    let mut profile = profile();
    let synth = profile.synth.get_or_insert_with(Default::default);
    synth.defects = vec![pipescout::profile::SynthDefect {
        class: "roots".into(),
        chainage_m: 2.5,
        clock: 2.0,
        size: 0.5,
    }];
    let dir = tempfile::tempdir().unwrap();
    let profile_path = dir.path().join("roots.toml");
    std::fs::write(&profile_path, profile.to_toml_string()).unwrap();
    let (pp, run, log) = (
        profile_path.to_str().unwrap(),
        dir.path().join("run"),
        dir.path().join("survey.jsonl"),
    );
    let (run, log) = (run.to_str().unwrap(), log.to_str().unwrap());
    common::run_ok(&[
        "synth",
        "--max-length",
        "5",
        "--seed",
        "31",
        "--profile",
        pp,
        "--out",
        run,
    ]);
    common::run_ok(&[
        "survey",
        "--headless",
        "--profile",
        pp,
        "--source",
        run,
        "--log",
        log,
    ]);
    let records = pipescout::surveylog::read_log(std::path::Path::new(log))
        .unwrap()
        .records;
    let roots: Vec<Record> = records
        .into_iter()
        .filter(|r| matches!(r, Record::Defect { class, .. } if class == "roots"))
        .collect();
    assert_eq!(roots.len(), 1, "one roots line expected: {roots:#?}");
    let Record::Defect { chainage_m, .. } = &roots[0] else {
        unreachable!()
    };
    assert!(
        (chainage_m - 2.5).abs() < 0.5,
        "roots logged at {chainage_m} m, placed at 2.5 m"
    );
    clean_with_the_console(&profile, roots[0].clone()).await;
}
