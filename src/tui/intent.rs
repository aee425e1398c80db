//! What the operator asks for, as typed intents. The console turns keys into these and
//! hands them to the safety gate ([`IntentSink`]); it never talks to a bus. The gate may
//! refuse any of them (it answers with a `refused` record that the console shows).

use super::view::Tool;

/// A step of the cleaning workflow at a targeted defect, in the order a crew works.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CleaningStep {
    /// Drive to the defect's chainage and stop.
    Approach,
    /// Extend the pressing mechanism so the robot cannot move while cutting.
    Clamp,
    /// Roll and aim the arm at the defect's clock position.
    Align,
    /// Run the (armed) cutter.
    Cut,
    /// Stop the cutter, retract the arm and release the press.
    Release,
}

impl CleaningStep {
    pub const ALL: [CleaningStep; 5] = [
        CleaningStep::Approach,
        CleaningStep::Clamp,
        CleaningStep::Align,
        CleaningStep::Cut,
        CleaningStep::Release,
    ];
    pub fn word(self) -> &'static str {
        match self {
            CleaningStep::Approach => "approach",
            CleaningStep::Clamp => "clamp",
            CleaningStep::Align => "align",
            CleaningStep::Cut => "cut",
            CleaningStep::Release => "release",
        }
    }
    pub fn index(self) -> usize {
        CleaningStep::ALL
            .iter()
            .position(|s| *s == self)
            .unwrap_or(0)
    }
}

/// One operator request to the robot.
#[derive(Debug, Clone, PartialEq)]
pub enum OperatorIntent {
    /// Cut all motion now and latch (the gate's e-stop).
    EStop,
    /// Release the e-stop latch (confirmed on the console first).
    ReleaseEStop,
    /// Drive at this ground speed (negative = back upstream).
    Drive {
        speed_m_s: f64,
    },
    /// Stop the drives (not a latch: driving may resume).
    StopMotion,
    /// Move the pressing mechanism by this much stroke (positive = extend against the wall).
    Press {
        delta_mm: f64,
    },
    /// Jog one arm joint by an angle.
    ArmJog {
        joint: usize,
        delta_deg: f64,
    },
    /// Tilt the camera gimbal by an angle (positive = up).
    GimbalTilt {
        delta_deg: f64,
    },
    SelectTool(Tool),
    /// Arm the cutter (confirmed on the console first).
    ArmCutter,
    DisarmCutter,
    /// Carry out one step of the cleaning workflow at a defect's chainage and clock.
    Cleaning {
        step: CleaningStep,
        chainage_m: f64,
        clock: Option<f64>,
    },
}

impl OperatorIntent {
    /// Short words for the events panel and the survey log's `operator` records.
    pub fn describe(&self) -> String {
        match self {
            OperatorIntent::EStop => "E-STOP pressed".into(),
            OperatorIntent::ReleaseEStop => "e-stop released".into(),
            OperatorIntent::Drive { speed_m_s } => format!("drive {speed_m_s:+.2} m/s"),
            OperatorIntent::StopMotion => "stop".into(),
            OperatorIntent::Press { delta_mm } => format!("press {delta_mm:+.0} mm"),
            OperatorIntent::ArmJog { joint, delta_deg } => {
                format!("arm joint {} {delta_deg:+.1}°", joint + 1)
            }
            OperatorIntent::GimbalTilt { delta_deg } => format!("gimbal {delta_deg:+.1}°"),
            OperatorIntent::SelectTool(t) => format!("tool: {}", t.word()),
            OperatorIntent::ArmCutter => "cutter ARMED".into(),
            OperatorIntent::DisarmCutter => "cutter disarmed".into(),
            OperatorIntent::Cleaning {
                step, chainage_m, ..
            } => format!("cleaning: {} at {chainage_m:.2} m", step.word()),
        }
    }
}

/// Where the console sends intents: the safety gate of the hardware layer, the demo's
/// simulated robot, or nothing (replay). Must not block: a gate queues and answers later.
pub trait IntentSink: Send {
    /// Hand over one intent. An `Err` is the gate refusing at once, in crew words.
    fn send(&mut self, intent: OperatorIntent) -> Result<(), String>;
    /// "The operator is still there", called by the UI loop several times a second; a gate
    /// with an operator watchdog halts motion when these stop (a frozen or killed console).
    fn heartbeat(&mut self) {}
}

/// A sink for replay: the robot is not there, so every intent is refused with that reason.
pub struct NoRobot;

impl IntentSink for NoRobot {
    fn send(&mut self, _intent: OperatorIntent) -> Result<(), String> {
        Err("replay: no robot connected".into())
    }
}
