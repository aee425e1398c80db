//! The operator's console: a ratatui terminal UI for `survey` (live), `demo` and `replay`.
//! Only this module knows ratatui and crossterm. State ([`app::App`]) is apart from drawing
//! ([`draw::draw`], a pure function of the state); everything reaches the state through one
//! event channel, and operator keys leave as typed intents for the safety gate.

pub mod app;
pub mod camera;
pub mod cleaning;
pub mod demo;
pub mod draw;
pub mod intent;
pub mod keys;
pub mod replay;
pub mod robot_link;
pub mod runner;
pub mod survey;
pub mod theme;
pub mod view;

pub use app::{App, AppEvent, Effect, Mode, PipeInfo, ReplayControl, Screen};
pub use draw::draw;
pub use intent::{IntentSink, OperatorIntent};
pub use keys::KeyConfig;
pub use view::{CameraFrame, Circle, DefectBox, RobotView};
