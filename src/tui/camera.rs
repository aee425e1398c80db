//! The camera picture in the terminal: half-block characters (`▀`, upper pixel as the
//! foreground colour, lower as the background), which work over SSH and in any terminal
//! with 24-bit colour. The joint circle and the defect boxes are drawn into the same pixel
//! grid, so they line up with the picture at every size. With colour off (`NO_COLOR`) the
//! picture becomes a brightness ramp of ASCII characters and the overlays `o` and `#`.
//!
//! Written here rather than with ratatui-image: that crate's 0.29-compatible line (8.x)
//! would add the `image` crate and a resize per frame to reach the same half-blocks over
//! SSH, and would not draw our overlays or honour NO_COLOR.

use super::theme::Theme;
use super::view::CameraFrame;
use ratatui::buffer::Buffer;
use ratatui::layout::Rect;
use ratatui::style::{Color, Style};
use ratatui::widgets::Widget;

/// Brightness ramp for the no-colour picture, dark to light (no `o` or `#`: overlays).
const RAMP: &[u8] = b" .:-=+*%@";

pub struct CameraWidget<'a> {
    pub frame: &'a CameraFrame,
    pub theme: Theme,
}

/// How the image maps onto a cell area: scale (cell pixels per image pixel) and offsets.
#[derive(Debug, Clone, Copy)]
struct Fit {
    scale: f64,
    off_x: f64,
    off_y: f64,
}

fn fit(frame: &CameraFrame, area: Rect) -> Fit {
    let (w, h) = (area.width as f64, area.height as f64 * 2.0);
    let scale = (w / frame.width.max(1) as f64).min(h / frame.height.max(1) as f64);
    Fit {
        scale,
        off_x: (w - frame.width as f64 * scale) / 2.0,
        off_y: (h - frame.height as f64 * scale) / 2.0,
    }
}

/// What is at one grid pixel: picture colour, or an overlay.
#[derive(Clone, Copy, PartialEq)]
enum Px {
    Outside,
    Image([u8; 3]),
    Circle,
    Box,
}

impl CameraWidget<'_> {
    fn sample(&self, f: &Fit, gx: f64, gy: f64) -> Px {
        let ix = (gx + 0.5 - f.off_x) / f.scale;
        let iy = (gy + 0.5 - f.off_y) / f.scale;
        let fr = self.frame;
        if ix < 0.0 || iy < 0.0 || ix >= fr.width as f64 || iy >= fr.height as f64 {
            return Px::Outside;
        }
        // Half a grid pixel either side of a line, in image pixels.
        let tol = 0.6 / f.scale;
        if let Some(c) = fr.circle {
            let d = ((ix - c.cx).powi(2) + (iy - c.cy).powi(2)).sqrt();
            if (d - c.r).abs() <= tol.max(0.5) {
                return Px::Circle;
            }
        }
        for b in &fr.boxes {
            let inside_x = ix >= b.x - tol && ix <= b.x + b.w + tol;
            let inside_y = iy >= b.y - tol && iy <= b.y + b.h + tol;
            let on_v = (ix - b.x).abs() <= tol || (ix - (b.x + b.w)).abs() <= tol;
            let on_h = (iy - b.y).abs() <= tol || (iy - (b.y + b.h)).abs() <= tol;
            if (inside_x && on_h) || (inside_y && on_v) {
                return Px::Box;
            }
        }
        Px::Image(fr.pixel(ix as usize, iy as usize))
    }

    fn colour(&self, p: Px) -> Color {
        match p {
            Px::Outside => Color::Reset,
            Px::Image([r, g, b]) => Color::Rgb(r, g, b),
            Px::Circle => self.theme.joint_circle(),
            Px::Box => self.theme.defect_box(),
        }
    }
}

impl Widget for CameraWidget<'_> {
    fn render(self, area: Rect, buf: &mut Buffer) {
        if area.width == 0 || area.height == 0 || self.frame.width == 0 {
            return;
        }
        let f = fit(self.frame, area);
        for cy in 0..area.height {
            for cx in 0..area.width {
                let top = self.sample(&f, cx as f64, cy as f64 * 2.0);
                let bottom = self.sample(&f, cx as f64, cy as f64 * 2.0 + 1.0);
                let Some(cell) = buf.cell_mut((area.x + cx, area.y + cy)) else {
                    continue;
                };
                if top == Px::Outside && bottom == Px::Outside {
                    continue;
                }
                if self.theme.color {
                    cell.set_char('▀').set_style(
                        Style::default()
                            .fg(self.colour(top))
                            .bg(self.colour(bottom)),
                    );
                } else {
                    let ch = match (top, bottom) {
                        (Px::Circle, _) | (_, Px::Circle) => 'o',
                        (Px::Box, _) | (_, Px::Box) => '#',
                        _ => {
                            let lum = |p: Px| match p {
                                Px::Image([r, g, b]) => {
                                    (r as f64 * 0.299 + g as f64 * 0.587 + b as f64 * 0.114) / 255.0
                                }
                                _ => 0.0,
                            };
                            let l = (lum(top) + lum(bottom)) / 2.0;
                            let i = ((l * RAMP.len() as f64) as usize).min(RAMP.len() - 1);
                            RAMP[i] as char
                        }
                    };
                    cell.set_char(ch).set_style(Style::default());
                }
            }
        }
        // Labels above each box (or inside it at the top edge).
        for b in &self.frame.boxes {
            let gx = b.x * f.scale + f.off_x;
            let gy = b.y * f.scale + f.off_y;
            let x = area.x + (gx.max(0.0) as u16).min(area.width.saturating_sub(1));
            let row = ((gy / 2.0) as u16)
                .saturating_sub(1)
                .min(area.height.saturating_sub(1));
            let style = if self.theme.color {
                Style::default()
                    .fg(Color::Black)
                    .bg(self.theme.defect_box())
            } else {
                Style::default()
            };
            let room = (area.x + area.width).saturating_sub(x) as usize;
            let label: String = b.code.chars().take(room).collect();
            buf.set_string(x, area.y + row, label, style);
        }
    }
}
