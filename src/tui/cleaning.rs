//! The console's side of the cleaning workflow: which tool is fitted, which defect is
//! targeted, the operator's step keys and the robot's state fed to [`crate::hw::cleaning`]
//! every time the devices report. The rules (preconditions, plans, refusals, when a step is
//! done) are the hardware layer's; this only keeps the workflow's state in [`App`] and turns
//! its answers into effects (gate commands, events, log records). No drawing here.

use super::app::{App, Cleaning, DefectStatus, Effect, EventKind};
use super::intent::OperatorIntent;
use crate::hw::cleaning::{
    stage_word, Cleaning as Work, CleaningStep, CleaningTarget, Observation, Stage, STEPS,
};
use crate::hw::intent::JogAxis;
use crate::profile::arm::Tool;
use crate::surveylog::Record;

impl App {
    /// The tools the crew can fit: the camera, then each tool of the profile's cleaning table
    /// in the table's order.
    pub fn fittable_tools(&self) -> Vec<Tool> {
        let mut tools = vec![Tool::Camera];
        for t in self.profile.iter().flat_map(|p| &p.cleaning.targets) {
            if !tools.contains(&t.tool) {
                tools.push(t.tool);
            }
        }
        tools
    }

    /// Whether the fitted tool cleans this defect's class (the profile's table).
    pub fn defect_fits_tool(&self, i: usize) -> bool {
        let (Some(p), Some(d)) = (&self.profile, self.defects.get(i)) else {
            return false;
        };
        self.tool.spins()
            && p.cleaning
                .target_for(&d.class)
                .is_some_and(|t| t.tool == self.tool)
    }

    /// The next tool of the table. Refused while a workflow is under way; a planned but not
    /// started target is dropped (it was planned for the old tool).
    pub(super) fn next_tool(&mut self) -> Vec<Effect> {
        if let Some(c) = &self.cleaning {
            if !matches!(c.work.stage, Stage::Planned | Stage::Done) {
                return self
                    .refuse_cleaning("finish or abandon the cleaning before changing tools");
            }
            let i = c.defect;
            self.cleaning = None;
            if self.defects[i].status == DefectStatus::Targeted {
                self.defects[i].status = DefectStatus::Found;
            }
        }
        let tools = self.fittable_tools();
        let at = tools.iter().position(|t| *t == self.tool);
        self.tool = tools[at.map_or(0, |i| (i + 1) % tools.len())];
        self.operator(OperatorIntent::SelectTool(self.tool))
    }

    /// A manual jog of the selected axis, one step in `sign`'s direction.
    pub(super) fn jog(&mut self, sign: f64) -> Vec<Effect> {
        let axis = JogAxis::ALL[self.arm_joint % JogAxis::ALL.len()];
        self.operator(OperatorIntent::ArmJog {
            axis,
            delta: sign * axis.step(),
            chainage_m: self.chainage_m.unwrap_or(self.pipe.start_chainage_m),
        })
    }

    /// A refusal of a cleaning request: on the cleaning panel and in the events.
    pub(super) fn refuse_cleaning(&mut self, why: &str) -> Vec<Effect> {
        self.cleaning_refusal = Some(why.to_string());
        self.note(EventKind::Refused, format!("cleaning: {why}"));
        Vec::new()
    }

    /// Plan the work at the selected defect with the fitted tool.
    pub(super) fn target_defect(&mut self) -> Vec<Effect> {
        let Some(i) = self.selected_defect else {
            return Vec::new();
        };
        if let Some(c) = &self.cleaning {
            if !matches!(c.work.stage, Stage::Planned | Stage::Done) {
                return self.refuse_cleaning("finish or abandon the current cleaning first");
            }
        }
        let Some(profile) = self.profile.clone() else {
            return self.refuse_cleaning("no robot to clean with");
        };
        let d = &self.defects[i];
        let target = CleaningTarget {
            frame: d.frame,
            class: d.class.clone(),
            code: d.code.clone(),
            chainage_m: d.chainage_m,
            clock: d.clock.unwrap_or(12.0),
        };
        let work = match Work::plan(&profile, target, self.tool) {
            Ok(w) => w,
            Err(why) => return self.refuse_cleaning(&why),
        };
        if let Some(old) = self.cleaning.take() {
            if self.defects[old.defect].status == DefectStatus::Targeted {
                self.defects[old.defect].status = DefectStatus::Found;
            }
        }
        let d = &mut self.defects[i];
        d.status = DefectStatus::Targeted;
        let text = format!(
            "targeted {} at {:.2} m: work position {:.2} m ({:.2} m standoff), {}",
            d.code,
            d.chainage_m,
            work.plan.work_chainage_m,
            work.plan.standoff_m,
            work.fitted().word()
        );
        self.cleaning = Some(Cleaning { defect: i, work });
        self.cleaning_refusal = None;
        self.push_event(self.t_s, EventKind::Operator, text.clone());
        vec![Effect::LogOperator(text)]
    }

    /// Ask the workflow for a step with what the devices and the estimate say now.
    pub(super) fn cleaning_step(&mut self, step: CleaningStep) -> Vec<Effect> {
        let (Some(s), Some(chainage_m)) = (self.robot_state.clone(), self.chainage_m) else {
            return self.refuse_cleaning("no robot state or chainage estimate yet");
        };
        let Some(c) = self.cleaning.as_mut() else {
            return self.refuse_cleaning("no defect targeted");
        };
        let o = Observation {
            t_s: self.mono_s,
            chainage_m,
            robot: &s,
        };
        match c.work.request(step, &o) {
            Ok(commands) => {
                self.cleaning_refusal = None;
                self.operator(OperatorIntent::Cleaning {
                    words: step.word().into(),
                    commands,
                })
            }
            Err(why) => self.refuse_cleaning(&format!("{}: {why}", step.word())),
        }
    }

    /// The devices reported: the workflow drives on, ticks what is done, logs the outcome.
    pub(super) fn tick_cleaning(&mut self) -> Vec<Effect> {
        let (Some(s), Some(chainage_m)) = (self.robot_state.clone(), self.chainage_m) else {
            return Vec::new();
        };
        let Some(c) = self.cleaning.as_mut() else {
            return Vec::new();
        };
        let o = Observation {
            t_s: self.mono_s,
            chainage_m,
            robot: &s,
        };
        let before = c.work.steps_done();
        let commands = c.work.tick(&o);
        let after = c.work.steps_done();
        let words = stage_word(c.work.stage);
        let log = c.work.take_log();
        let defect = c.defect;
        let mut out = Vec::new();
        if !commands.is_empty() {
            // The workflow's own commands (driving, retracting): not operator actions.
            out.push(Effect::Robot(OperatorIntent::Cleaning {
                words: words.into(),
                commands,
            }));
        }
        for done in STEPS.iter().take(after.min(STEPS.len())).skip(before) {
            self.note(EventKind::Info, format!("cleaning: {done} done"));
        }
        if let Some(rec) = log {
            if let Record::Cleaning { outcome, .. } = &rec {
                self.defects[defect].status = if outcome == "cleaned" {
                    DefectStatus::Cleaned
                } else {
                    DefectStatus::Abandoned
                };
            }
            self.record(rec.clone());
            out.push(Effect::LogRecord(rec));
        }
        out
    }
}
