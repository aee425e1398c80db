//! The console's key bindings as plain data: which key name does what, from the profile's
//! `[keys]` table or `~/.config/pipescout/keys.toml`. Owns the names, their parsing, the
//! defaults and the clash check, so a profile is validated without the console. It knows no
//! terminal library: the console turns these plain keys into matches for its key events.
//! Every action has a serde default, so a file names only the keys it changes. Keys are
//! checked for clashes within the group that is active at once (robot keys are inert in
//! replay, so the replay group may reuse them).

use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::path::Path;
use thiserror::Error;

/// Everything a key can do.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Action {
    EStop,
    ReleaseEStop,
    Quit,
    Help,
    NextScreen,
    PrevScreen,
    ScreenSurvey,
    ScreenCamera,
    ScreenDefects,
    ScreenDrives,
    ScreenEvents,
    Faster,
    Slower,
    Stop,
    PressExtend,
    PressRetract,
    ArmJointNext,
    ArmJogPlus,
    ArmJogMinus,
    GimbalUp,
    GimbalDown,
    ToolNext,
    ArmCutter,
    DisarmCutter,
    DefectPrev,
    DefectNext,
    TargetDefect,
    Observe,
    StepNext,
    StepBack,
    ReplayPause,
    ReplayStep,
    ReplayFaster,
    ReplaySlower,
    ReplaySeekBack,
    ReplaySeekForward,
}

/// Which actions are live at once; clashes are errors only inside one group plus Global.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Group {
    Global,
    Robot,
    Replay,
}

/// The `[keys]` table. Key names: a single character (`q`, `?`, `]`), or `space`, `enter`,
/// `esc`, `tab`, `backtab`, `up`, `down`, `left`, `right`, `pageup`, `pagedown`, `home`,
/// `end`, `f1`…`f12`, optionally with a `ctrl-` prefix.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct KeyConfig {
    pub estop: String,
    pub release_estop: String,
    pub quit: String,
    pub help: String,
    pub next_screen: String,
    pub prev_screen: String,
    pub screen_survey: String,
    pub screen_camera: String,
    pub screen_defects: String,
    pub screen_drives: String,
    pub screen_events: String,
    pub faster: String,
    pub slower: String,
    pub stop: String,
    pub press_extend: String,
    pub press_retract: String,
    pub arm_joint_next: String,
    pub arm_jog_plus: String,
    pub arm_jog_minus: String,
    pub gimbal_up: String,
    pub gimbal_down: String,
    pub tool_next: String,
    pub arm_cutter: String,
    pub disarm_cutter: String,
    pub defect_prev: String,
    pub defect_next: String,
    pub target_defect: String,
    pub step_next: String,
    pub step_back: String,
    pub replay_pause: String,
    pub replay_step: String,
    pub replay_faster: String,
    pub replay_slower: String,
    pub replay_seek_back: String,
    pub replay_seek_forward: String,
    pub observe: String,
}

impl Default for KeyConfig {
    fn default() -> Self {
        let s = |k: &str| k.to_string();
        KeyConfig {
            estop: s("space"),
            release_estop: s("R"),
            quit: s("q"),
            help: s("?"),
            next_screen: s("tab"),
            prev_screen: s("backtab"),
            screen_survey: s("1"),
            screen_camera: s("2"),
            screen_defects: s("3"),
            screen_drives: s("4"),
            screen_events: s("5"),
            faster: s("up"),
            slower: s("down"),
            stop: s("s"),
            press_extend: s("]"),
            press_retract: s("["),
            arm_joint_next: s("j"),
            arm_jog_plus: s("right"),
            arm_jog_minus: s("left"),
            gimbal_up: s("pageup"),
            gimbal_down: s("pagedown"),
            tool_next: s("t"),
            arm_cutter: s("c"),
            disarm_cutter: s("x"),
            defect_prev: s(","),
            defect_next: s("."),
            target_defect: s("enter"),
            step_next: s("n"),
            step_back: s("b"),
            replay_pause: s("p"),
            replay_step: s("."),
            replay_faster: s("up"),
            replay_slower: s("down"),
            replay_seek_back: s("left"),
            replay_seek_forward: s("right"),
            observe: s("o"),
        }
    }
}

/// A key, as a name in a profile stands for it (no terminal library's type).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Key {
    Char(char),
    Enter,
    Esc,
    Tab,
    BackTab,
    Up,
    Down,
    Left,
    Right,
    PageUp,
    PageDown,
    Home,
    End,
    Backspace,
    Delete,
    /// F1…F12.
    F(u8),
}

/// A key as bindings see it: a key and whether Ctrl is held (Shift is in the character).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct KeySpec {
    pub key: Key,
    pub ctrl: bool,
}

#[derive(Debug, Error, PartialEq)]
pub enum KeyError {
    #[error("keys.{field}: {found:?} is not a key name (try a character, space, enter, up, pageup, f1, ctrl-x)")]
    BadName { field: &'static str, found: String },
    #[error("keys.{a} and keys.{b} are both {key:?}; give one of them another key")]
    Clash {
        a: &'static str,
        b: &'static str,
        key: String,
    },
    #[error("{file}: {message}")]
    File { file: String, message: String },
}

/// Parse one key name.
pub fn parse_key(name: &str) -> Option<KeySpec> {
    let (ctrl, rest) = match name.strip_prefix("ctrl-") {
        Some(r) if !r.is_empty() => (true, r),
        _ => (false, name),
    };
    let mut chars = rest.chars();
    let code = match (chars.next(), chars.next()) {
        (Some(c), None) => Key::Char(c),
        _ => match rest.to_ascii_lowercase().as_str() {
            "space" => Key::Char(' '),
            "enter" => Key::Enter,
            "esc" => Key::Esc,
            "tab" => Key::Tab,
            "backtab" => Key::BackTab,
            "up" => Key::Up,
            "down" => Key::Down,
            "left" => Key::Left,
            "right" => Key::Right,
            "pageup" => Key::PageUp,
            "pagedown" => Key::PageDown,
            "home" => Key::Home,
            "end" => Key::End,
            "backspace" => Key::Backspace,
            "delete" => Key::Delete,
            f if f.starts_with('f') => {
                Key::F(f[1..].parse().ok().filter(|n| (1..=12).contains(n))?)
            }
            _ => return None,
        },
    };
    Some(KeySpec { key: code, ctrl })
}

/// One row of the table that drives parsing, the clash check and the help screen.
pub struct Binding {
    pub action: Action,
    pub field: &'static str,
    pub group: Group,
    /// What the key does, for the help screen.
    pub help: &'static str,
}

/// Every action, in the order the help screen lists them.
pub const BINDINGS: &[Binding] = &[
    b(
        Action::EStop,
        "estop",
        Group::Global,
        "E-STOP, from every screen",
    ),
    b(
        Action::ReleaseEStop,
        "release_estop",
        Group::Global,
        "release e-stop (confirm)",
    ),
    b(
        Action::Quit,
        "quit",
        Group::Global,
        "quit (stops motion first)",
    ),
    b(Action::Help, "help", Group::Global, "show / hide this help"),
    b(
        Action::NextScreen,
        "next_screen",
        Group::Global,
        "next screen",
    ),
    b(
        Action::PrevScreen,
        "prev_screen",
        Group::Global,
        "previous screen",
    ),
    b(
        Action::ScreenSurvey,
        "screen_survey",
        Group::Global,
        "Survey screen",
    ),
    b(
        Action::ScreenCamera,
        "screen_camera",
        Group::Global,
        "Camera screen",
    ),
    b(
        Action::ScreenDefects,
        "screen_defects",
        Group::Global,
        "Defects screen",
    ),
    b(
        Action::ScreenDrives,
        "screen_drives",
        Group::Global,
        "Drives screen",
    ),
    b(
        Action::ScreenEvents,
        "screen_events",
        Group::Global,
        "Events screen",
    ),
    b(
        Action::Faster,
        "faster",
        Group::Robot,
        "faster downstream +0.05 m/s",
    ),
    b(
        Action::Slower,
        "slower",
        Group::Robot,
        "slower/upstream −0.05 m/s",
    ),
    b(Action::Stop, "stop", Group::Robot, "stop driving"),
    b(
        Action::PressExtend,
        "press_extend",
        Group::Robot,
        "press: extend 5 mm",
    ),
    b(
        Action::PressRetract,
        "press_retract",
        Group::Robot,
        "press: retract 5 mm",
    ),
    b(
        Action::ArmJointNext,
        "arm_joint_next",
        Group::Robot,
        "arm: next axis (J1-3, x y z)",
    ),
    b(
        Action::ArmJogPlus,
        "arm_jog_plus",
        Group::Robot,
        "arm: jog +2° / +10 mm",
    ),
    b(
        Action::ArmJogMinus,
        "arm_jog_minus",
        Group::Robot,
        "arm: jog −2° / −10 mm",
    ),
    b(
        Action::GimbalUp,
        "gimbal_up",
        Group::Robot,
        "gimbal: tilt up 5°",
    ),
    b(
        Action::GimbalDown,
        "gimbal_down",
        Group::Robot,
        "gimbal: tilt down 5°",
    ),
    b(Action::ToolNext, "tool_next", Group::Robot, "fit next tool"),
    b(
        Action::ArmCutter,
        "arm_cutter",
        Group::Robot,
        "ARM tool motor (confirm)",
    ),
    b(
        Action::DisarmCutter,
        "disarm_cutter",
        Group::Robot,
        "disarm cutter",
    ),
    b(
        Action::DefectPrev,
        "defect_prev",
        Group::Robot,
        "select previous defect",
    ),
    b(
        Action::DefectNext,
        "defect_next",
        Group::Robot,
        "select next defect",
    ),
    b(
        Action::TargetDefect,
        "target_defect",
        Group::Robot,
        "target defect to clean",
    ),
    b(
        Action::StepNext,
        "step_next",
        Group::Robot,
        "cleaning: do next step",
    ),
    b(
        Action::StepBack,
        "step_back",
        Group::Robot,
        "cleaning: abandon",
    ),
    b(
        Action::ReplayPause,
        "replay_pause",
        Group::Replay,
        "pause / play",
    ),
    b(
        Action::ReplayStep,
        "replay_step",
        Group::Replay,
        "one frame (when paused)",
    ),
    b(
        Action::ReplayFaster,
        "replay_faster",
        Group::Replay,
        "replay twice as fast",
    ),
    b(
        Action::ReplaySlower,
        "replay_slower",
        Group::Replay,
        "replay half as fast",
    ),
    b(
        Action::ReplaySeekBack,
        "replay_seek_back",
        Group::Replay,
        "back 10 s",
    ),
    b(
        Action::ReplaySeekForward,
        "replay_seek_forward",
        Group::Replay,
        "forward 10 s",
    ),
    b(
        Action::Observe,
        "observe",
        Group::Robot,
        "enter an observation (code, clock, remark)",
    ),
];

const fn b(action: Action, field: &'static str, group: Group, help: &'static str) -> Binding {
    Binding {
        action,
        field,
        group,
        help,
    }
}

impl KeyConfig {
    /// The key name configured for a binding's field.
    pub fn name_of(&self, field: &str) -> &str {
        match field {
            "estop" => &self.estop,
            "release_estop" => &self.release_estop,
            "quit" => &self.quit,
            "help" => &self.help,
            "next_screen" => &self.next_screen,
            "prev_screen" => &self.prev_screen,
            "screen_survey" => &self.screen_survey,
            "screen_camera" => &self.screen_camera,
            "screen_defects" => &self.screen_defects,
            "screen_drives" => &self.screen_drives,
            "screen_events" => &self.screen_events,
            "faster" => &self.faster,
            "slower" => &self.slower,
            "stop" => &self.stop,
            "press_extend" => &self.press_extend,
            "press_retract" => &self.press_retract,
            "arm_joint_next" => &self.arm_joint_next,
            "arm_jog_plus" => &self.arm_jog_plus,
            "arm_jog_minus" => &self.arm_jog_minus,
            "gimbal_up" => &self.gimbal_up,
            "gimbal_down" => &self.gimbal_down,
            "tool_next" => &self.tool_next,
            "arm_cutter" => &self.arm_cutter,
            "disarm_cutter" => &self.disarm_cutter,
            "defect_prev" => &self.defect_prev,
            "defect_next" => &self.defect_next,
            "target_defect" => &self.target_defect,
            "step_next" => &self.step_next,
            "step_back" => &self.step_back,
            "replay_pause" => &self.replay_pause,
            "replay_step" => &self.replay_step,
            "replay_faster" => &self.replay_faster,
            "replay_slower" => &self.replay_slower,
            "replay_seek_back" => &self.replay_seek_back,
            "replay_seek_forward" => &self.replay_seek_forward,
            "observe" => &self.observe,
            _ => "",
        }
    }

    /// Load `[keys]` from a TOML file that holds only key names (or a `[keys]` table), over
    /// the defaults.
    pub fn load(path: &Path) -> Result<KeyConfig, KeyError> {
        KeyConfig::default().load_over(path)
    }

    /// The keys a file names, over `self` (the profile's `[keys]`, say). The file is first
    /// read on its own so its errors carry its line numbers; then only the names it holds
    /// replace those of `self`.
    pub fn load_over(&self, path: &Path) -> Result<KeyConfig, KeyError> {
        let file = path.display().to_string();
        let bad = |message: String| KeyError::File {
            file: file.clone(),
            message,
        };
        let text = std::fs::read_to_string(path).map_err(|e| bad(e.to_string()))?;
        #[derive(Deserialize)]
        struct Wrapped {
            // Parsed only for its errors.
            #[allow(dead_code)]
            keys: KeyConfig,
        }
        let mut table: toml::Table = toml::from_str(&text).map_err(|e| bad(e.to_string()))?;
        // Either a whole `[keys]` table (as in a profile) or just its keys. Parsed as keys
        // first so a wrong name is reported with its line.
        let named = match table.remove("keys") {
            Some(toml::Value::Table(keys)) => {
                toml::from_str::<Wrapped>(&text).map_err(|e| bad(e.to_string()))?;
                keys
            }
            _ => {
                toml::from_str::<KeyConfig>(&text).map_err(|e| bad(e.to_string()))?;
                table
            }
        };
        let mut merged = toml::Table::try_from(self).map_err(|e| bad(e.to_string()))?;
        merged.extend(named);
        let keys: KeyConfig = merged.try_into().map_err(|e| bad(e.to_string()))?;
        keys.bindings().map_err(|e| bad(e.to_string()))?;
        Ok(keys)
    }

    /// `~/.config/pipescout/keys.toml` when it exists, else the defaults.
    pub fn from_user_config() -> Result<KeyConfig, KeyError> {
        KeyConfig::default().with_user_config()
    }

    /// `self` (a profile's `[keys]`) with `~/.config/pipescout/keys.toml` over it when that
    /// file exists: the crew's profile sets the keys, an operator's own file changes some.
    pub fn with_user_config(&self) -> Result<KeyConfig, KeyError> {
        let Some(home) = std::env::var_os("HOME") else {
            return Ok(self.clone());
        };
        let path = Path::new(&home).join(".config/pipescout/keys.toml");
        if path.exists() {
            self.load_over(&path)
        } else {
            Ok(self.clone())
        }
    }

    /// The profile key an error of [`KeyConfig::bindings`] is about (`keys.quit`), for
    /// located profile errors: of two clashing keys, the one that was changed.
    pub fn error_key(&self, err: &KeyError) -> String {
        match err {
            KeyError::BadName { field, .. } => format!("keys.{field}"),
            KeyError::Clash { a, b, .. } => {
                let default = KeyConfig::default();
                let changed = |f: &str| self.name_of(f) != default.name_of(f);
                let f = if changed(a) && !changed(b) { a } else { b };
                format!("keys.{f}")
            }
            KeyError::File { .. } => "keys".into(),
        }
    }

    /// True when every key is the default one (a profile then writes no `[keys]` table).
    pub fn is_default(&self) -> bool {
        *self == KeyConfig::default()
    }

    /// Parse every name and check for clashes: each binding's key, group and action, in
    /// the order of [`BINDINGS`].
    pub fn bindings(&self) -> Result<Vec<(KeySpec, Group, Action)>, KeyError> {
        let mut bound = Vec::with_capacity(BINDINGS.len());
        let mut map: HashMap<(KeySpec, u8), (Action, &'static str)> = HashMap::new();
        for bind in BINDINGS {
            let name = self.name_of(bind.field);
            let spec = parse_key(name).ok_or_else(|| KeyError::BadName {
                field: bind.field,
                found: name.to_string(),
            })?;
            // Global keys clash with both groups; robot and replay keys only among themselves.
            let slots: &[u8] = match bind.group {
                Group::Global => &[1, 2],
                Group::Robot => &[1],
                Group::Replay => &[2],
            };
            for slot in slots {
                if let Some((_, other)) = map.get(&(spec, *slot)) {
                    return Err(KeyError::Clash {
                        a: other,
                        b: bind.field,
                        key: name.to_string(),
                    });
                }
                map.insert((spec, *slot), (bind.action, bind.field));
            }
            bound.push((spec, bind.group, bind.action));
        }
        Ok(bound)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_keys_parse_without_clashes() {
        KeyConfig::default()
            .bindings()
            .expect("defaults are consistent");
    }

    #[test]
    fn key_names_parse_as_crews_write_them() {
        for (name, key, ctrl) in [
            ("q", Key::Char('q'), false),
            ("space", Key::Char(' '), false),
            ("Space", Key::Char(' '), false),
            ("pageup", Key::PageUp, false),
            ("f5", Key::F(5), false),
            ("ctrl-x", Key::Char('x'), true),
            ("]", Key::Char(']'), false),
        ] {
            assert_eq!(parse_key(name), Some(KeySpec { key, ctrl }), "{name}");
        }
        assert_eq!(parse_key("f13"), None);
        assert_eq!(parse_key("banana"), None);
    }

    #[test]
    fn a_clash_names_both_keys() {
        let cfg = KeyConfig {
            stop: "q".into(),
            ..KeyConfig::default()
        };
        assert_eq!(
            cfg.bindings().unwrap_err().to_string(),
            "keys.quit and keys.stop are both \"q\"; give one of them another key"
        );
    }

    #[test]
    fn keys_file_changes_only_what_it_names() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("keys.toml");
        std::fs::write(&p, "[keys]\nstop = \"ctrl-s\"\n").unwrap();
        let cfg = KeyConfig::load(&p).unwrap();
        assert_eq!(cfg.stop, "ctrl-s");
        assert_eq!(cfg.estop, "space");
        std::fs::write(&p, "[keys]\nstpo = \"s\"\n").unwrap();
        assert!(KeyConfig::load(&p)
            .unwrap_err()
            .to_string()
            .contains("stpo"));
    }

    #[test]
    fn user_file_changes_only_its_keys_over_the_profile() {
        let profile_text = format!(
            "{}\n[keys]\nquit = \"Q\"\nstop = \"S\"\n",
            crate::profile::DEMO_PROFILE_TOML
        );
        let profile = crate::profile::Profile::from_toml_str(&profile_text, "p.toml").unwrap();
        assert_eq!(profile.keys.quit, "Q");
        assert!(!profile.keys.is_default());
        // the profile round-trips its keys, and a profile without keys writes none
        assert!(profile.to_toml_string().contains("[keys]"));
        assert!(!crate::profile::Profile::demo()
            .to_toml_string()
            .contains("[keys]"));

        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("keys.toml");
        std::fs::write(&p, "stop = \"ctrl-s\"\n").unwrap();
        let cfg = profile.keys.load_over(&p).unwrap();
        assert_eq!(cfg.quit, "Q", "the profile's key stays");
        assert_eq!(cfg.stop, "ctrl-s", "the user's file wins where it speaks");
        assert_eq!(cfg.estop, "space");
        // a user file that clashes with the profile's keys is refused, naming the file
        std::fs::write(&p, "help = \"Q\"\n").unwrap();
        let err = profile.keys.load_over(&p).unwrap_err().to_string();
        assert!(
            err.contains("keys.toml") && err.contains("both \"Q\""),
            "{err}"
        );
    }

    #[test]
    fn a_bad_key_name_in_a_profile_names_the_file_and_the_key() {
        let text = format!(
            "{}\n[keys]\nquit = \"banana\"\n",
            crate::profile::DEMO_PROFILE_TOML
        );
        let err = crate::profile::Profile::from_toml_str(&text, "pipe.toml")
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("pipe.toml:") && err.contains("keys.quit") && err.contains("banana"),
            "{err}"
        );
    }
}
