//! Styles with meaning: e-stop, faults, link health, defect status. With colour off
//! (`NO_COLOR`), every style that carries meaning falls back to bold / reverse / plain,
//! and the words on screen carry the meaning on their own.

use super::app::{DefectStatus, EventKind};
use super::view::{CutterState, LinkHealth};
use ratatui::style::{Color, Modifier, Style};

#[derive(Debug, Clone, Copy)]
pub struct Theme {
    pub color: bool,
}

impl Theme {
    pub fn new(no_color: bool) -> Theme {
        Theme { color: !no_color }
    }

    fn pick(&self, colored: Style, plain: Style) -> Style {
        if self.color {
            colored
        } else {
            plain
        }
    }

    pub fn base(&self) -> Style {
        Style::default()
    }
    pub fn dim(&self) -> Style {
        self.pick(Style::default().fg(Color::DarkGray), Style::default())
    }
    pub fn title(&self) -> Style {
        Style::default().add_modifier(Modifier::BOLD)
    }
    pub fn key(&self) -> Style {
        self.pick(
            Style::default()
                .fg(Color::Cyan)
                .add_modifier(Modifier::BOLD),
            Style::default().add_modifier(Modifier::BOLD),
        )
    }
    /// The e-stop state, shown in the status bar at all times.
    pub fn estop(&self, engaged: bool) -> Style {
        if engaged {
            self.pick(
                Style::default()
                    .fg(Color::White)
                    .bg(Color::Red)
                    .add_modifier(Modifier::BOLD),
                Style::default().add_modifier(Modifier::BOLD | Modifier::REVERSED),
            )
        } else {
            self.pick(Style::default().fg(Color::Green), Style::default())
        }
    }
    pub fn status_bar(&self) -> Style {
        self.pick(
            Style::default().bg(Color::Blue).fg(Color::White),
            Style::default().add_modifier(Modifier::REVERSED),
        )
    }
    pub fn chainage(&self, has_fix: bool) -> Style {
        if has_fix {
            self.pick(
                Style::default()
                    .fg(Color::White)
                    .add_modifier(Modifier::BOLD),
                Style::default().add_modifier(Modifier::BOLD),
            )
        } else {
            self.pick(Style::default().fg(Color::Yellow), Style::default())
        }
    }
    pub fn warn(&self) -> Style {
        self.pick(
            Style::default()
                .fg(Color::Yellow)
                .add_modifier(Modifier::BOLD),
            Style::default().add_modifier(Modifier::BOLD),
        )
    }
    pub fn alarm(&self) -> Style {
        self.pick(
            Style::default().fg(Color::Red).add_modifier(Modifier::BOLD),
            Style::default().add_modifier(Modifier::BOLD | Modifier::REVERSED),
        )
    }
    pub fn good(&self) -> Style {
        self.pick(Style::default().fg(Color::Green), Style::default())
    }
    pub fn robot(&self) -> Style {
        self.pick(
            Style::default()
                .fg(Color::Cyan)
                .add_modifier(Modifier::BOLD),
            Style::default().add_modifier(Modifier::BOLD),
        )
    }
    pub fn manhole(&self) -> Style {
        self.pick(Style::default().fg(Color::Magenta), Style::default())
    }
    pub fn link(&self, h: LinkHealth) -> Style {
        match h {
            LinkHealth::Ok => self.good(),
            LinkHealth::Degraded => self.warn(),
            LinkHealth::Lost => self.alarm(),
        }
    }
    pub fn cutter(&self, c: CutterState) -> Style {
        match c {
            CutterState::Safe => self.good(),
            CutterState::Armed => self.warn(),
            CutterState::Running => self.alarm(),
        }
    }
    pub fn defect(&self, s: DefectStatus) -> Style {
        match s {
            DefectStatus::Found => self.pick(Style::default().fg(Color::Yellow), Style::default()),
            DefectStatus::Targeted => self.pick(
                Style::default()
                    .fg(Color::LightRed)
                    .add_modifier(Modifier::BOLD),
                Style::default().add_modifier(Modifier::BOLD),
            ),
            DefectStatus::Cleaned => self.pick(Style::default().fg(Color::Green), Style::default()),
            DefectStatus::Abandoned => {
                self.pick(Style::default().fg(Color::Gray), Style::default())
            }
        }
    }
    pub fn event(&self, k: EventKind) -> Style {
        match k {
            EventKind::Joint => self.base(),
            EventKind::Manhole => self.manhole(),
            EventKind::Defect => self.pick(Style::default().fg(Color::Yellow), Style::default()),
            EventKind::Fault => self.alarm(),
            EventKind::Refused => self.warn(),
            EventKind::Operator => self.pick(Style::default().fg(Color::Cyan), Style::default()),
            EventKind::Info => self.dim(),
        }
    }
    pub fn selected(&self) -> Style {
        Style::default().add_modifier(Modifier::REVERSED)
    }
    /// Overlay colours on the camera picture.
    pub fn joint_circle(&self) -> Color {
        Color::Rgb(0, 255, 0)
    }
    pub fn defect_box(&self) -> Color {
        Color::Rgb(255, 64, 0)
    }
}
