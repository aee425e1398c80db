//! The cleaning workflow at one defect (SCR's Detection → Localization → Cleaning), as a plain
//! state machine: the operator asks for a step, [`Cleaning::request`] checks the step's
//! preconditions against what the devices report and the chainage estimate, and answers with
//! safety-gate commands or a refusal in crew words; [`Cleaning::tick`] (every control period)
//! drives towards the work position and ticks a step only when the devices report it done.
//! The robot rules live here; the gate still has the last word on every command (the tool's
//! motor runs only through its interlocks). No bus, no clock: time and state are inputs.

use super::arm::{pose_commands, Arm, ArmError, JointsDeg};
use super::gate::OperatorCommand;
use super::intent::wheel_rpm;
use super::robot::RobotState;
use crate::profile::arm::{CleaningConfig, Tool};
use crate::profile::hardware::HardwareConfig;
use crate::profile::Profile;
use crate::surveylog::Record;
use nalgebra::Point3;

/// The defect to clean, as a survey log's `defect` line gives it (CONTRACT section 3).
#[derive(Debug, Clone, PartialEq)]
pub struct CleaningTarget {
    pub frame: u64,
    pub class: String,
    pub code: String,
    pub chainage_m: f64,
    /// Clock position (12 = crown); 12 when the line has none.
    pub clock: f64,
}

impl CleaningTarget {
    /// The target of a `defect` record; `None` for any other record.
    pub fn from_record(r: &Record) -> Option<CleaningTarget> {
        match r {
            Record::Defect {
                frame,
                class,
                code,
                chainage_m,
                clock,
                ..
            } => Some(CleaningTarget {
                frame: *frame,
                class: class.clone(),
                code: code.clone(),
                chainage_m: *chainage_m,
                clock: clock.unwrap_or(12.0),
            }),
            _ => None,
        }
    }
}

/// What the operator asks the workflow to do next.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CleaningStep {
    /// Drive to the work position (defect chainage minus the standoff) and stop there.
    GoToWorkArea,
    /// Raise the pressing mechanism against the wall (when the target type needs it).
    Press,
    /// Move the arm to the approach pose.
    Approach,
    /// Move the tool onto the target (the operator's confirmation).
    ToTarget,
    /// Arm and start the tool's motor (through the gate's interlocks).
    StartTool,
    /// Stop the tool, retract the arm, release the press and log the outcome.
    Finish(Outcome),
}

impl CleaningStep {
    /// The step in crew words.
    pub fn word(self) -> &'static str {
        match self {
            CleaningStep::GoToWorkArea => "go to work area",
            CleaningStep::Press => "press",
            CleaningStep::Approach => "approach",
            CleaningStep::ToTarget => "to target",
            CleaningStep::StartTool => "start tool",
            CleaningStep::Finish(Outcome::Cleaned) => "finish: cleaned",
            CleaningStep::Finish(Outcome::Abandoned) => "finish: abandoned",
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Outcome {
    Cleaned,
    Abandoned,
}

impl Outcome {
    pub fn word(self) -> &'static str {
        match self {
            Outcome::Cleaned => "cleaned",
            Outcome::Abandoned => "abandoned",
        }
    }
}

/// Where the workflow is. A `…ing` stage waits for the devices to report it done.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Stage {
    Planned,
    Travelling,
    AtWorkArea,
    Pressing,
    Pressed,
    ToApproach,
    AtApproach,
    ToTarget,
    AtTarget,
    Starting,
    Working,
    /// Retracting after `Finish`: 0 = to the approach pose, 1 = to park, 2 = press release.
    Retracting(u8),
    Done,
}

/// The plan for this defect in this pipe: where the robot stops and the arm's poses.
#[derive(Debug, Clone, PartialEq)]
pub struct WorkPlan {
    /// The camera's chainage at the work position.
    pub work_chainage_m: f64,
    /// How far ahead of the arm base the defect lies there.
    pub standoff_m: f64,
    pub approach_deg: JointsDeg,
    pub target_deg: JointsDeg,
    pub press: bool,
    pub tool: Tool,
}

/// What the workflow sees each tick: the devices' state and the chainage estimate.
#[derive(Debug, Clone, Copy)]
pub struct Observation<'a> {
    pub t_s: f64,
    pub chainage_m: f64,
    pub robot: &'a RobotState,
}

/// The workflow at one defect.
#[derive(Debug, Clone)]
pub struct Cleaning {
    pub target: CleaningTarget,
    pub plan: WorkPlan,
    pub stage: Stage,
    arm: Arm,
    cfg: CleaningConfig,
    hw: HardwareConfig,
    fitted: Tool,
    outcome: Option<Outcome>,
    started_s: Option<f64>,
    tool_ran: bool,
    log: Option<Record>,
}

/// The workflow's steps as a crew names them, in order ([`Cleaning::steps_done`]).
pub const STEPS: [&str; 6] = [
    "go to work area",
    "press",
    "approach",
    "to target",
    "start tool",
    "finish",
];

/// The standoff band is searched in steps of this many mm along the pipe.
const STANDOFF_STEP_MM: f64 = 5.0;

impl Cleaning {
    /// Plan the work at `target` with the `fitted` tool: refused when the profile's table does
    /// not clean this class, the fitted tool is not the one for it, or no place along the pipe
    /// lets the arm reach both the approach pose and the target clear of the wall.
    pub fn plan(
        profile: &Profile,
        target: CleaningTarget,
        fitted: Tool,
    ) -> Result<Cleaning, String> {
        let cfg = profile.cleaning.clone();
        let row = cfg.target_for(&target.class).ok_or_else(|| {
            format!(
                "{} is not in the cleaning table ([[cleaning.targets]]): nothing to clean it with",
                target.class
            )
        })?;
        if row.tool != fitted {
            return Err(format!(
                "{} needs the {}; the {} is fitted",
                target.class,
                row.tool.word(),
                fitted.word()
            ));
        }
        let arm = Arm::at(profile, target.chainage_m).map_err(|e| e.to_string())?;
        let (standoff_mm, approach_deg, target_deg) = best_standoff(&arm, &cfg, target.clock)?;
        let plan = WorkPlan {
            work_chainage_m: target.chainage_m
                - (standoff_mm + profile.arm.base_ahead_of_camera_mm) / 1000.0,
            standoff_m: standoff_mm / 1000.0,
            approach_deg,
            target_deg,
            press: row.press,
            tool: row.tool,
        };
        Ok(Cleaning {
            target,
            plan,
            stage: Stage::Planned,
            arm,
            cfg,
            hw: profile.hardware.clone(),
            fitted,
            outcome: None,
            started_s: None,
            tool_ran: false,
            log: None,
        })
    }

    /// The `cleaning` log record, once the workflow is done (taken once).
    pub fn take_log(&mut self) -> Option<Record> {
        self.log.take()
    }

    fn stopped(&self, s: &RobotState) -> bool {
        let limit = self.hw.cutter.stopped_below_rpm;
        !s.hubs.is_empty()
            && s.hubs.iter().all(|h| {
                h.state.as_ref().is_some_and(|w| {
                    w.left.speed_rpm.abs() < limit && w.right.speed_rpm.abs() < limit
                })
            })
    }

    fn press_engaged(&self, s: &RobotState) -> bool {
        s.press
            .state
            .as_ref()
            .is_some_and(|p| p.stroke_mm >= self.hw.press.engaged_stroke_mm)
    }

    /// The preconditions every arm step shares: stopped at the work position, press set.
    fn at_work(&self, o: &Observation) -> Result<(), String> {
        let off_m = o.chainage_m - self.plan.work_chainage_m;
        if off_m.abs() > self.cfg.stop_tolerance_m {
            return Err(format!(
                "the robot is {:.2} m {} the work position ({:.2} m; tolerance {:.2} m)",
                off_m.abs(),
                if off_m > 0.0 { "past" } else { "short of" },
                self.plan.work_chainage_m,
                self.cfg.stop_tolerance_m
            ));
        }
        if !self.stopped(o.robot) {
            return Err("the robot is moving (or its wheels do not report standing still)".into());
        }
        Ok(())
    }

    fn pressed(&self, o: &Observation) -> Result<(), String> {
        if self.plan.press && !self.press_engaged(o.robot) {
            return Err(format!(
                "the pressing mechanism is not set against the wall (needs {} mm)",
                self.hw.press.engaged_stroke_mm
            ));
        }
        Ok(())
    }

    fn expect(&self, want: Stage, step: &str) -> Result<(), String> {
        if self.stage != want {
            return Err(format!(
                "{step} comes after {}; the workflow is at {:?}",
                stage_word(want),
                self.stage
            ));
        }
        Ok(())
    }

    /// The arm to `q` from where the devices say it is, clearance-checked.
    fn arm_to(&self, q: &JointsDeg, s: &RobotState) -> Result<Vec<OperatorCommand>, String> {
        let now = self.arm.pose_of(s).map_err(|e| e.to_string())?;
        let q = self.arm.plan_pose(q, &now).map_err(|e| e.to_string())?;
        Ok(pose_commands(&q))
    }

    /// The operator asks for a step: the commands for the gate, or why not now.
    pub fn request(
        &mut self,
        step: CleaningStep,
        o: &Observation,
    ) -> Result<Vec<OperatorCommand>, String> {
        use CleaningStep as S;
        if self.stage == Stage::Done {
            return Err("this defect's workflow is finished".into());
        }
        match step {
            S::GoToWorkArea => {
                if !matches!(
                    self.stage,
                    Stage::Planned | Stage::Travelling | Stage::AtWorkArea
                ) {
                    return Err("the arm is out or the press is set: finish first".into());
                }
                if o.robot
                    .press
                    .state
                    .as_ref()
                    .is_none_or(|p| p.stroke_mm > self.hw.press.min_stroke_mm + 1.0)
                {
                    return Err(
                        "the pressing mechanism is not retracted: release it before driving".into(),
                    );
                }
                if !self.arm.at_pose(o.robot, &self.arm.park_deg) {
                    return Err("the arm is not parked: park it before driving".into());
                }
                self.stage = Stage::Travelling;
                self.started_s.get_or_insert(o.t_s);
                Ok(self.drive(o))
            }
            S::Press => {
                self.expect(Stage::AtWorkArea, "press")?;
                self.at_work(o)?;
                self.stage = Stage::Pressing;
                if !self.plan.press {
                    return Ok(Vec::new());
                }
                let p = &self.hw.press;
                Ok(vec![OperatorCommand::Press {
                    stroke_mm: (p.engaged_stroke_mm + 20.0).min(p.max_stroke_mm),
                }])
            }
            S::Approach => {
                self.expect(Stage::Pressed, "the approach")?;
                self.at_work(o)?;
                self.pressed(o)?;
                let c = self.arm_to(&self.plan.approach_deg, o.robot)?;
                self.stage = Stage::ToApproach;
                Ok(c)
            }
            S::ToTarget => {
                self.expect(Stage::AtApproach, "the move to the target")?;
                self.at_work(o)?;
                self.pressed(o)?;
                if !self.arm.at_pose(o.robot, &self.plan.approach_deg) {
                    return Err("the arm is not at the approach pose".into());
                }
                let c = self.arm_to(&self.plan.target_deg, o.robot)?;
                self.stage = Stage::ToTarget;
                Ok(c)
            }
            S::StartTool => {
                self.expect(Stage::AtTarget, "starting the tool")?;
                self.at_work(o)?;
                self.pressed(o)?;
                if !self.arm.at_pose(o.robot, &self.plan.target_deg) {
                    return Err("the tool is not at the target".into());
                }
                if !self.fitted.spins() {
                    return Err("no tool is fitted".into());
                }
                self.stage = Stage::Starting;
                Ok(vec![
                    OperatorCommand::ArmCutter,
                    OperatorCommand::Cutter {
                        speed_rpm: self.cfg.tool_speed_rpm.min(self.hw.cutter.max_speed_rpm),
                    },
                ])
            }
            S::Finish(outcome) => {
                if outcome == Outcome::Cleaned && !self.tool_ran {
                    return Err("the tool has not run at the target: abandon instead".into());
                }
                self.outcome = Some(outcome);
                let mut c = vec![
                    OperatorCommand::Cutter { speed_rpm: 0.0 },
                    OperatorCommand::DisarmCutter,
                ];
                // A finish asked again while retracting (after an e-stop) starts it over.
                let arm_out = matches!(
                    self.stage,
                    Stage::ToApproach
                        | Stage::AtApproach
                        | Stage::ToTarget
                        | Stage::AtTarget
                        | Stage::Starting
                        | Stage::Working
                        | Stage::Retracting(0 | 1)
                );
                if matches!(self.stage, Stage::Travelling) {
                    c.push(OperatorCommand::Stop);
                }
                if arm_out {
                    self.stage = Stage::Retracting(0);
                    c.extend(self.arm_to(&self.plan.approach_deg, o.robot)?);
                } else {
                    self.stage = Stage::Retracting(2);
                    c.push(self.release_press());
                }
                Ok(c)
            }
        }
    }

    /// The step the operator asks for next, or `None` while the devices carry one out
    /// (or when the workflow is done).
    pub fn next_step(&self) -> Option<CleaningStep> {
        match self.stage {
            Stage::Planned => Some(CleaningStep::GoToWorkArea),
            Stage::AtWorkArea => Some(CleaningStep::Press),
            Stage::Pressed => Some(CleaningStep::Approach),
            Stage::AtApproach => Some(CleaningStep::ToTarget),
            Stage::AtTarget => Some(CleaningStep::StartTool),
            Stage::Working => Some(CleaningStep::Finish(Outcome::Cleaned)),
            _ => None,
        }
    }

    /// How many of [`STEPS`] the devices have reported done.
    pub fn steps_done(&self) -> usize {
        match self.stage {
            Stage::Planned | Stage::Travelling => 0,
            Stage::AtWorkArea | Stage::Pressing => 1,
            Stage::Pressed | Stage::ToApproach => 2,
            Stage::AtApproach | Stage::ToTarget => 3,
            Stage::AtTarget | Stage::Starting => 4,
            Stage::Working | Stage::Retracting(_) => 5,
            Stage::Done => 6,
        }
    }

    /// The tool the operator said is fitted when the work was planned.
    pub fn fitted(&self) -> Tool {
        self.fitted
    }

    /// The outcome asked for, once finishing has begun.
    pub fn outcome(&self) -> Option<Outcome> {
        self.outcome
    }

    /// After an e-stop: nothing resumes by itself once it is released. A drive or a move in
    /// progress goes back to the step before it (asked for again deliberately), a running
    /// tool back to "at the target".
    pub fn halt(&mut self) {
        self.stage = match self.stage {
            Stage::Travelling => Stage::Planned,
            Stage::Pressing => Stage::AtWorkArea,
            Stage::ToApproach => Stage::Pressed,
            Stage::ToTarget => Stage::AtApproach,
            Stage::Starting | Stage::Working => Stage::AtTarget,
            other => other,
        };
    }

    fn release_press(&self) -> OperatorCommand {
        OperatorCommand::Press {
            stroke_mm: self.hw.press.min_stroke_mm,
        }
    }

    /// Ground speed towards the work position: full far away, slow within `slow_within_m`,
    /// a stop inside the tolerance (and back, slowly, after an overshoot).
    fn drive(&self, o: &Observation) -> Vec<OperatorCommand> {
        let to_go_m = self.plan.work_chainage_m - o.chainage_m;
        if to_go_m.abs() <= self.cfg.stop_tolerance_m / 2.0 {
            return vec![OperatorCommand::Stop];
        }
        let speed = if to_go_m.abs() > self.cfg.slow_within_m {
            self.cfg.travel_speed_m_s
        } else {
            // Slower still for the last few centimetres: one control period at the approach
            // speed must not carry the robot through the tolerance.
            self.cfg
                .approach_speed_m_s
                .min(to_go_m.abs().max(self.cfg.stop_tolerance_m / 4.0))
        };
        let rpm = wheel_rpm(speed.copysign(to_go_m), &self.hw);
        vec![OperatorCommand::Drive {
            left_rpm: rpm,
            right_rpm: rpm,
        }]
    }

    /// Every control period: drive commands while travelling, and the stage moved on when
    /// the devices report the step done. Returns the commands for the gate.
    pub fn tick(&mut self, o: &Observation) -> Vec<OperatorCommand> {
        let s = o.robot;
        match self.stage {
            Stage::Travelling => {
                let c = self.drive(o);
                if c == [OperatorCommand::Stop] && self.at_work(o).is_ok() {
                    self.stage = Stage::AtWorkArea;
                }
                c
            }
            Stage::Pressing if !self.plan.press || self.press_engaged(s) => {
                self.stage = Stage::Pressed;
                Vec::new()
            }
            Stage::ToApproach if self.arm.at_pose(s, &self.plan.approach_deg) => {
                self.stage = Stage::AtApproach;
                Vec::new()
            }
            Stage::ToTarget if self.arm.at_pose(s, &self.plan.target_deg) => {
                self.stage = Stage::AtTarget;
                Vec::new()
            }
            Stage::Starting => {
                let running = s.cutter.state.as_ref().is_some_and(|c| {
                    c.enabled
                        && c.speed_rpm
                            >= 0.5 * self.cfg.tool_speed_rpm.min(self.hw.cutter.max_speed_rpm)
                });
                if running {
                    self.stage = Stage::Working;
                    self.tool_ran = true;
                }
                Vec::new()
            }
            Stage::Retracting(0) if self.arm.at_pose(s, &self.plan.approach_deg) => {
                self.stage = Stage::Retracting(1);
                self.arm_to(&self.arm.park_deg.clone(), s)
                    .unwrap_or_default()
            }
            Stage::Retracting(1) if self.arm.at_pose(s, &self.arm.park_deg) => {
                self.stage = Stage::Retracting(2);
                vec![self.release_press()]
            }
            Stage::Retracting(2)
                if s.press
                    .state
                    .as_ref()
                    .is_some_and(|p| p.stroke_mm <= self.hw.press.min_stroke_mm + 1.0) =>
            {
                self.stage = Stage::Done;
                self.log = Some(self.record(o.t_s));
                Vec::new()
            }
            _ => Vec::new(),
        }
    }

    fn record(&self, t_s: f64) -> Record {
        let outcome = self.outcome.unwrap_or(Outcome::Abandoned);
        Record::Cleaning {
            t_s,
            defect_frame: self.target.frame,
            class: self.target.class.clone(),
            code: self.target.code.clone(),
            chainage_m: self.target.chainage_m,
            outcome: outcome.word().into(),
            tool: self.fitted.word().into(),
            duration_s: t_s - self.started_s.unwrap_or(t_s),
            reason: None,
        }
    }
}

/// A stage in crew words.
pub fn stage_word(s: Stage) -> &'static str {
    match s {
        Stage::Planned => "planning",
        Stage::Travelling => "going to the work area",
        Stage::AtWorkArea => "stopping at the work area",
        Stage::Pressing | Stage::Pressed => "setting the press",
        Stage::ToApproach | Stage::AtApproach => "the approach pose",
        Stage::ToTarget | Stage::AtTarget => "the move to the target",
        Stage::Starting | Stage::Working => "starting the tool",
        Stage::Retracting(_) | Stage::Done => "finishing",
    }
}

/// The approach pose of a target pose: J2 lowered until the tool is `back_mm` nearer the
/// pipe's axis (or J2 at its lower limit). The move onto the target is then J2 alone, lifting
/// the tool steadily outwards, so no order of the joints' motions can carry it past the
/// target into the wall (a move of J2 and J3 together could).
fn approach_pose(arm: &Arm, qt: &JointsDeg, back_mm: f64) -> JointsDeg {
    let at = |j2: f64| [qt[0], j2, qt[2]];
    let out_mm = |j2: f64| {
        arm.section
            .distance_from_axis_mm(&arm.model.forward(&at(j2)))
    };
    let want_mm = out_mm(qt[1]) - back_mm;
    let (mut lo, mut hi) = (arm.model.limits_deg[1].0.min(qt[1]), qt[1]);
    if out_mm(lo) >= want_mm {
        return at(lo);
    }
    // The tool's distance from the axis grows with J2 over the arm's range: bisect.
    for _ in 0..60 {
        let mid = 0.5 * (lo + hi);
        if out_mm(mid) < want_mm {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    at(lo)
}

/// The distance ahead of the arm base at which the defect should lie: the middle of the
/// longest run of distances where the arm reaches the approach pose from park and the target
/// from there, clear of the wall. With the poses, planned from the park pose.
fn best_standoff(
    arm: &Arm,
    cfg: &CleaningConfig,
    clock: f64,
) -> Result<(f64, JointsDeg, JointsDeg), String> {
    let m = &arm.model;
    // 1 mm inside the allowed radius, so rounding never puts the target on the line.
    let work_r = arm.section.allowed_mm() - 1.0;
    let reach = m.l1_mm + m.l2_mm + m.l3_mm;
    let poses_at = |z: f64| -> Result<(JointsDeg, JointsDeg), ArmError> {
        let t: Point3<f64> = arm.section.point_at_clock(clock, work_r, z);
        let qt = arm.model.inverse(&t, &arm.park_deg)?;
        let qa = approach_pose(arm, &qt, cfg.approach_back_mm);
        arm.strokes_mm(&qt)?;
        arm.strokes_mm(&qa)?;
        let qa = arm.plan_pose(&qa, &arm.park_deg)?;
        let qt = arm.plan_pose(&qt, &qa)?;
        Ok((qa, qt))
    };
    let mut best: Option<(usize, usize)> = None;
    let mut run_start = None;
    let mut last_err = None;
    let n = (reach / STANDOFF_STEP_MM).ceil() as usize;
    for i in 0..=n + 1 {
        let ok = i <= n && {
            match poses_at(i as f64 * STANDOFF_STEP_MM) {
                Ok(_) => true,
                Err(e) => {
                    last_err = Some(e);
                    false
                }
            }
        };
        match (ok, run_start) {
            (true, None) => run_start = Some(i),
            (false, Some(s)) => {
                if best.is_none_or(|(a, b)| i - s > b - a) {
                    best = Some((s, i));
                }
                run_start = None;
            }
            _ => {}
        }
    }
    let Some((a, b)) = best else {
        return Err(format!(
            "the arm cannot reach the defect at {clock:.1} o'clock in this pipe ({:.0} mm) from \
             any place along it: {}",
            2.0 * arm.section.radius_mm,
            last_err.map_or("no pose".into(), |e| e.to_string())
        ));
    };
    // The middle of a run of reachable samples is a sample or half-way between two; the
    // run's first sample when the half-way point is not reachable itself.
    let mid = (a + b - 1) as f64 / 2.0 * STANDOFF_STEP_MM;
    let (z, (qa, qt)) = match poses_at(mid) {
        Ok(p) => (mid, p),
        Err(_) => {
            let z0 = a as f64 * STANDOFF_STEP_MM;
            (z0, poses_at(z0).map_err(|e| e.to_string())?)
        }
    };
    Ok((z, qa, qt))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn roots_at(chainage_m: f64) -> CleaningTarget {
        CleaningTarget {
            frame: 1,
            class: "roots".into(),
            code: "BBA".into(),
            chainage_m,
            clock: 3.0,
        }
    }

    fn pipe(diameter_mm: f64) -> Profile {
        let mut p = Profile::demo();
        p.pipe.diameter_mm = diameter_mm;
        for s in &mut p.segments {
            s.diameter_mm = None;
        }
        p.arm.base_above_invert_mm = diameter_mm / 2.0;
        p
    }

    #[test]
    fn a_pipe_too_small_for_the_arm_is_refused_at_planning_with_the_reason() {
        let e = Cleaning::plan(&pipe(120.0), roots_at(5.0), Tool::Cutter).unwrap_err();
        assert!(
            e.contains("cannot reach the defect at 3.0 o'clock in this pipe (120 mm)"),
            "{e}"
        );
        // The 120 mm pipe's 35 mm allowed radius is inside the parked tool's 69 mm.
        let arm = Arm::at(&pipe(120.0), 5.0).unwrap();
        assert!(arm.section.check_pose(&arm.model, &arm.park_deg).is_err());
    }

    #[test]
    fn the_arm_works_across_the_scr_pipe_range_and_in_the_demo_pipe() {
        for d in [280.0, 450.0, 600.0, 780.0] {
            let w = Cleaning::plan(&pipe(d), roots_at(5.0), Tool::Cutter)
                .unwrap_or_else(|e| panic!("{d} mm: {e}"));
            assert!(w.plan.standoff_m > 0.0, "{d} mm: {:?}", w.plan);
        }
        Cleaning::plan(&Profile::demo(), roots_at(5.0), Tool::Cutter).expect("the demo pipe");
    }

    #[test]
    fn a_class_outside_the_table_and_the_camera_clean_nothing() {
        let mut t = roots_at(5.0);
        t.class = "crack".into();
        let e = Cleaning::plan(&pipe(780.0), t, Tool::Cutter).unwrap_err();
        assert!(e.contains("crack is not in the cleaning table"), "{e}");
        let e = Cleaning::plan(&pipe(780.0), roots_at(5.0), Tool::Camera).unwrap_err();
        assert_eq!(e, "roots needs the cutter; the camera is fitted");
    }

    #[test]
    fn the_drive_slows_on_approach_and_stops_inside_the_tolerance() {
        let p = pipe(780.0);
        let w = Cleaning::plan(&p, roots_at(5.0), Tool::Cutter).unwrap();
        let s = RobotState::default();
        let speed = |chainage_m: f64| -> f64 {
            let o = Observation {
                t_s: 0.0,
                chainage_m,
                robot: &s,
            };
            match w.drive(&o).as_slice() {
                [OperatorCommand::Drive { left_rpm, .. }] => *left_rpm,
                [OperatorCommand::Stop] => 0.0,
                other => panic!("{other:?}"),
            }
        };
        let work = w.plan.work_chainage_m;
        let far = speed(work - 3.0);
        let near = speed(work - 0.5);
        assert!((far - wheel_rpm(p.cleaning.travel_speed_m_s, &p.hardware)).abs() < 1e-9);
        assert!(near > 0.0 && near < far / 2.0, "{near} vs {far}");
        assert_eq!(speed(work - 0.01), 0.0);
        assert!(speed(work + 0.5) < 0.0, "back after an overshoot");
    }
}
