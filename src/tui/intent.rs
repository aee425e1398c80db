//! Where the console's intents go ([`IntentSink`]): the robot's safety gate, or nothing
//! (replay). The intents themselves, and how each becomes gate commands, are robot rules and
//! live in [`crate::hw::intent`]; the console only sends them.

pub use crate::hw::intent::OperatorIntent;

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
