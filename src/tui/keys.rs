//! Key presses to actions: the profile's plain bindings ([`crate::profile::keys`], names,
//! defaults, clash check) matched against the terminal's key events. The only part of the
//! key bindings that knows crossterm.

use crossterm::event::{KeyCode, KeyEvent, KeyModifiers};
use std::collections::HashMap;

pub use crate::profile::keys::{
    parse_key, Action, Binding, Group, Key, KeyConfig, KeyError, KeySpec, BINDINGS,
};

/// How a key is written on screen: `space`, `↑`, `PgUp`, `ctrl-c`, `]`.
pub fn key_label(name: &str) -> String {
    match name {
        "up" => "↑".into(),
        "down" => "↓".into(),
        "left" => "←".into(),
        "right" => "→".into(),
        "pageup" => "PgUp".into(),
        "pagedown" => "PgDn".into(),
        "backtab" => "shift-tab".into(),
        other => other.into(),
    }
}

/// The plain key a terminal key event stands for; `None` for keys no binding can name.
pub fn spec_of(ev: &KeyEvent) -> Option<KeySpec> {
    let key = match ev.code {
        KeyCode::Char(c) => Key::Char(c),
        KeyCode::Enter => Key::Enter,
        KeyCode::Esc => Key::Esc,
        KeyCode::Tab => Key::Tab,
        KeyCode::BackTab => Key::BackTab,
        KeyCode::Up => Key::Up,
        KeyCode::Down => Key::Down,
        KeyCode::Left => Key::Left,
        KeyCode::Right => Key::Right,
        KeyCode::PageUp => Key::PageUp,
        KeyCode::PageDown => Key::PageDown,
        KeyCode::Home => Key::Home,
        KeyCode::End => Key::End,
        KeyCode::Backspace => Key::Backspace,
        KeyCode::Delete => Key::Delete,
        KeyCode::F(n) => Key::F(n),
        _ => return None,
    };
    Some(KeySpec {
        key,
        ctrl: ev.modifiers.contains(KeyModifiers::CONTROL),
    })
}

/// Parsed bindings, looked up per key press.
#[derive(Debug, Clone)]
pub struct KeyMap {
    map: HashMap<(KeySpec, bool), Action>,
}

impl KeyMap {
    /// The bindings of a key configuration (its names parsed and checked for clashes).
    pub fn new(keys: &KeyConfig) -> Result<KeyMap, KeyError> {
        let mut map = HashMap::new();
        for (spec, group, action) in keys.bindings()? {
            // Global keys are live in both robot modes and replay.
            let replay: &[bool] = match group {
                Group::Global => &[false, true],
                Group::Robot => &[false],
                Group::Replay => &[true],
            };
            for r in replay {
                map.insert((spec, *r), action);
            }
        }
        Ok(KeyMap { map })
    }

    /// The action for a key in robot modes (`replay == false`) or replay.
    pub fn action(&self, key: &KeyEvent, replay: bool) -> Option<Action> {
        // Shift is not part of the spec: terminals differ on reporting it; `R` is `R`.
        self.map.get(&(spec_of(key)?, replay)).copied()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn replay_keys_may_reuse_robot_keys() {
        let map = KeyMap::new(&KeyConfig::default()).unwrap();
        let up = KeyEvent::new(KeyCode::Up, KeyModifiers::NONE);
        assert_eq!(map.action(&up, false), Some(Action::Faster));
        assert_eq!(map.action(&up, true), Some(Action::ReplayFaster));
    }

    #[test]
    fn terminal_keys_match_the_names_a_profile_gives() {
        let keys = KeyConfig {
            stop: "ctrl-s".into(),
            help: "f1".into(),
            ..KeyConfig::default()
        };
        let map = KeyMap::new(&keys).unwrap();
        let ctrl_s = KeyEvent::new(KeyCode::Char('s'), KeyModifiers::CONTROL);
        let plain_s = KeyEvent::new(KeyCode::Char('s'), KeyModifiers::NONE);
        let f1 = KeyEvent::new(KeyCode::F(1), KeyModifiers::NONE);
        let space = KeyEvent::new(KeyCode::Char(' '), KeyModifiers::NONE);
        assert_eq!(map.action(&ctrl_s, false), Some(Action::Stop));
        assert_eq!(map.action(&plain_s, false), None);
        assert_eq!(map.action(&f1, true), Some(Action::Help));
        assert_eq!(map.action(&space, true), Some(Action::EStop));
    }
}
