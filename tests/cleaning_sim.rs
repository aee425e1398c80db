//! The cleaning workflow end to end on the simulated robot (real drivers and bytes over pty
//! pairs): a root defect from a survey log's `defect` line in a synthetic 780 mm pipe, from
//! "go to work area" to a logged `cleaned` outcome, every command accepted by the safety gate
//! (inside the limits), each step refused until its preconditions hold.

mod common;

use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use pipescout::hw::cleaning::{
    Cleaning, CleaningStep, CleaningTarget, Observation, Outcome, Stage,
};
use pipescout::hw::{OperatorCommand, Robot, Verdict};
use pipescout::profile::arm::Tool;
use pipescout::profile::Profile;
use pipescout::surveylog::{LogHandle, MemorySink, Record, SurveyLogWriter};

/// A detector's line for roots at 1.2 m, 2 o'clock (CONTRACT section 3).
const ROOTS: &str = r#"{"type":"defect","frame":30,"t_s":1.2,"class":"roots","confidence":0.81,"chainage_m":1.2,"depth_m":0.62,"code":"BBA","clock":2.0}"#;

fn profile() -> Profile {
    let mut p = Profile::demo();
    // SCR's largest pipe: the arm's elbow alone is 274..358 mm from the roll axis.
    p.pipe.diameter_mm = 780.0;
    for s in &mut p.segments {
        s.diameter_mm = None;
    }
    p.arm.base_above_invert_mm = 390.0;
    p.hardware.rs485[0].timeout_ms = 60;
    p.hardware.can.timeout_ms = 60;
    p.hardware.press.max_speed_mm_s = 100.0;
    p.cleaning.slow_within_m = 0.3;
    p
}

struct Run {
    robot: Robot,
    start_m: f64,
    t0: Instant,
    refused: Vec<String>,
}

impl Run {
    fn obs_with<R>(&self, f: impl FnOnce(&Observation) -> R) -> R {
        let s = self.robot.state().borrow().clone();
        let o = Observation {
            t_s: self.t0.elapsed().as_secs_f64(),
            // The estimate: odometry from the start (a plain input to the workflow).
            chainage_m: self.start_m + self.robot.odometry_m(),
            robot: &s,
        };
        f(&o)
    }

    fn send(&mut self, cmds: Vec<OperatorCommand>) {
        for c in cmds {
            if let Verdict::Refused(why) = self.robot.send(c.clone()) {
                self.refused.push(format!("{c:?}: {why}"));
            }
        }
    }

    fn request(&mut self, w: &mut Cleaning, step: CleaningStep) {
        let c = self
            .obs_with(|o| w.request(step, o))
            .unwrap_or_else(|e| panic!("{step:?} refused at {:?}: {e}", w.stage));
        self.send(c);
    }

    /// Tick the workflow every 20 ms (commands to the gate, heartbeat) until `stage`.
    async fn until(&mut self, w: &mut Cleaning, stage: Stage, limit: Duration) {
        let t = Instant::now();
        while w.stage != stage {
            let c = self.obs_with(|o| w.tick(o));
            self.send(c);
            self.robot.send(OperatorCommand::Heartbeat);
            assert!(
                t.elapsed() < limit,
                "waiting for {stage:?}, still {:?}; {:#?}",
                w.stage,
                self.robot.state().borrow()
            );
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_root_defect_is_cleaned_end_to_end_on_the_simulated_robot() {
    let profile = profile();
    let lines = Arc::new(Mutex::new(Vec::new()));
    let log = LogHandle::spawn(SurveyLogWriter::with_sink(Box::new(MemorySink(
        lines.clone(),
    ))))
    .unwrap();
    let robot = Robot::start_simulated(&profile, Some(log.clone()))
        .await
        .unwrap();
    common::devices_ready(&robot).await;
    assert_eq!(robot.send(OperatorCommand::ClearEStop), Verdict::Accepted);
    let mut run = Run {
        robot,
        start_m: profile.start_chainage_m(),
        t0: Instant::now(),
        refused: Vec::new(),
    };

    let line: Record = serde_json::from_str(ROOTS).unwrap();
    let target = CleaningTarget::from_record(&line).expect("a defect line");
    // The grinder does not treat roots.
    let wrong = Cleaning::plan(&profile, target.clone(), Tool::Grinder).unwrap_err();
    assert_eq!(wrong, "roots needs the cutter; the grinder is fitted");
    let mut w = Cleaning::plan(&profile, target, Tool::Cutter).expect("planned");
    let plan = w.plan.clone();
    assert!(plan.press, "roots: the press is set (profile table)");
    assert!(plan.standoff_m > 0.1 && plan.standoff_m < 0.5, "{plan:?}");
    assert!((plan.work_chainage_m - (1.2 - plan.standoff_m)).abs() < 1e-9);

    // Out of order: refused with the reason, nothing sent.
    let e = run
        .obs_with(|o| w.request(CleaningStep::Approach, o))
        .unwrap_err();
    assert!(e.contains("comes after"), "{e}");
    let e = run
        .obs_with(|o| w.request(CleaningStep::Finish(Outcome::Cleaned), o))
        .unwrap_err();
    assert!(e.contains("has not run"), "{e}");

    run.request(&mut w, CleaningStep::GoToWorkArea);
    run.until(&mut w, Stage::AtWorkArea, Duration::from_secs(40))
        .await;
    let (off_m, stopped) = run.obs_with(|o| {
        (
            o.chainage_m - plan.work_chainage_m,
            o.robot.hubs.iter().all(|h| {
                h.state
                    .as_ref()
                    .is_some_and(|s| s.left.speed_rpm.abs() < 1.0)
            }),
        )
    });
    assert!(
        off_m.abs() <= profile.cleaning.stop_tolerance_m,
        "stopped {off_m:+.3} m off"
    );
    assert!(stopped);

    // The tool may not start before the press and the arm.
    let e = run
        .obs_with(|o| w.request(CleaningStep::StartTool, o))
        .unwrap_err();
    assert!(e.contains("comes after"), "{e}");
    run.request(&mut w, CleaningStep::Press);
    run.until(&mut w, Stage::Pressed, Duration::from_secs(20))
        .await;
    run.request(&mut w, CleaningStep::Approach);
    run.until(&mut w, Stage::AtApproach, Duration::from_secs(30))
        .await;
    run.request(&mut w, CleaningStep::ToTarget);
    run.until(&mut w, Stage::AtTarget, Duration::from_secs(30))
        .await;
    run.request(&mut w, CleaningStep::StartTool);
    run.until(&mut w, Stage::Working, Duration::from_secs(10))
        .await;
    // While the tool runs the robot may not drive: the gate refuses.
    let v = run.robot.send(OperatorCommand::Drive {
        left_rpm: 5.0,
        right_rpm: 5.0,
    });
    assert!(matches!(v, Verdict::Refused(_)), "{v:?}");
    run.request(&mut w, CleaningStep::Finish(Outcome::Cleaned));
    run.until(&mut w, Stage::Done, Duration::from_secs(40))
        .await;

    assert!(
        run.refused.is_empty(),
        "the gate refused: {:#?}",
        run.refused
    );
    let rec = w.take_log().expect("the outcome");
    log.write(&rec).unwrap();
    log.sync().unwrap();
    let logged: Vec<serde_json::Value> = lines
        .lock()
        .unwrap()
        .iter()
        .filter_map(|l| serde_json::from_str(l).ok())
        .collect();
    let line = logged
        .iter()
        .find(|v| v["type"] == "cleaning")
        .expect("a cleaning line in the survey log");
    assert_eq!(line["outcome"], "cleaned");
    assert_eq!(line["defect_frame"], 30);
    // The one refusal is the test's own drive while the tool ran.
    let refusals: Vec<&serde_json::Value> =
        logged.iter().filter(|v| v["type"] == "refused").collect();
    assert_eq!(refusals.len(), 1, "{refusals:#?}");
    assert!(
        refusals[0]["reason"]
            .as_str()
            .is_some_and(|r| r.contains("cutter is running")),
        "{refusals:#?}"
    );
    eprintln!("plan {plan:?}; logged {line}");
    match &rec {
        Record::Cleaning {
            outcome,
            tool,
            class,
            defect_frame,
            duration_s,
            ..
        } => {
            assert_eq!(
                (outcome.as_str(), tool.as_str(), class.as_str()),
                ("cleaned", "cutter", "roots")
            );
            assert_eq!(*defect_frame, 30);
            assert!(*duration_s > 1.0, "{duration_s}");
        }
        other => panic!("{other:?}"),
    }
    // The e-stop-free run left the cutter stopped and the press released.
    let s = run.robot.state().borrow().clone();
    assert!(s
        .cutter
        .state
        .as_ref()
        .is_some_and(|c| c.speed_rpm.abs() < 1.0));
    assert!(!s.cutter_armed);
}
