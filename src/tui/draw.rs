//! Drawing: a pure function of [`App`]. `draw(&app, frame)` lays out the status bar, the
//! distance strip with the chainage in large digits, the current screen's panels, the key
//! hints, and any help or question on top. It reads nothing but the state it is given, so
//! snapshot tests build a state and draw it with ratatui's `TestBackend`.

use super::app::{App, Confirm, DefectStatus, EventKind, Mode, ObservationEntry, Screen};
use super::camera::CameraWidget;
use super::keys::{key_label, Group, BINDINGS};
use super::theme::Theme;
use super::view::{CutterState, LinkHealth};
use crate::hw::cleaning::{stage_word, STEPS};
use crate::hw::intent::JogAxis;
use ratatui::layout::{Alignment, Constraint, Layout, Rect};
use ratatui::style::{Modifier, Style};
use ratatui::text::{Line, Span};
use ratatui::widgets::{Block, Cell, Clear, Paragraph, Row, Table, Wrap};
use ratatui::Frame;

/// Smallest terminal the full console is laid out for; below it a compact view shows the
/// e-stop, the chainage and what to do.
pub const MIN_WIDTH: u16 = 80;
pub const MIN_HEIGHT: u16 = 24;

/// Draw the whole console.
pub fn draw(app: &App, f: &mut Frame) {
    let theme = Theme::new(app.no_color);
    let area = f.area();
    if area.width < MIN_WIDTH || area.height < MIN_HEIGHT {
        draw_tiny(app, f, area, theme);
        return;
    }
    let [status, strip, body, hints] = Layout::vertical([
        Constraint::Length(1),
        Constraint::Length(4),
        Constraint::Min(8),
        Constraint::Length(1),
    ])
    .areas(area);
    draw_status(app, f, status, theme);
    draw_strip(app, f, strip, theme);
    match app.screen {
        Screen::Survey => draw_survey(app, f, body, theme),
        Screen::Camera => draw_camera_panel(app, f, body, theme, true),
        Screen::Defects => draw_defects_screen(app, f, body, theme),
        Screen::Drives => draw_drives(app, f, body, theme),
        Screen::Events => draw_events(app, f, body, theme),
    }
    draw_hints(app, f, hints, theme);
    if app.show_help {
        draw_help(app, f, body.union(hints), theme);
    }
    if let Some(e) = &app.entry {
        draw_entry(app, e, f, body, theme);
    }
    if let Some(q) = app.confirm {
        draw_confirm(q, f, body, theme);
    }
}

fn estop_span(app: &App, theme: Theme) -> Span<'static> {
    if app.estop {
        let release = key_label(&app.keys.release_estop);
        Span::styled(
            format!(" ■ E-STOP ENGAGED ({release} release) "),
            theme.estop(true),
        )
    } else {
        let key = key_label(&app.keys.estop);
        Span::styled(format!(" e-stop: clear ({key}) "), theme.estop(false))
    }
}

fn draw_status(app: &App, f: &mut Frame, area: Rect, theme: Theme) {
    let bar = theme.status_bar();
    let mut spans = vec![
        Span::styled(
            format!(" {} ", app.mode.word()),
            bar.add_modifier(Modifier::BOLD),
        ),
        estop_span(app, theme),
    ];
    if app.simulated_robot {
        spans.push(Span::styled(" SIMULATED ROBOT ", theme.warn()));
    }
    if let Some(r) = app.replay {
        let state = if r.paused { "paused" } else { "playing" };
        spans.push(Span::styled(
            format!(
                " {state} ×{} {:.1}/{:.1} s ",
                fmt_speed(r.speed),
                r.position_s,
                r.length_s
            ),
            bar,
        ));
    }
    let fps = app
        .frame_rate
        .map_or("-- frames/s".to_string(), |r| format!("{r:.1} frames/s"));
    let log = app.log_file.as_deref().unwrap_or("no log");
    let right = format!(
        " {fps} │ {} ",
        if app.wall.is_empty() {
            "--:--:--"
        } else {
            &app.wall
        }
    );
    let used: usize = spans.iter().map(|s| s.width()).sum::<usize>() + right.chars().count();
    let room = (area.width as usize).saturating_sub(used);
    if room > 8 {
        let log_text = format!(" log {}", shorten_path(log, room - 6));
        let pad = room.saturating_sub(log_text.chars().count());
        spans.push(Span::styled(format!("{log_text}{}", " ".repeat(pad)), bar));
    }
    spans.push(Span::styled(right, bar));
    f.render_widget(Paragraph::new(Line::from(spans)).style(bar), area);
}

fn fmt_speed(s: f64) -> String {
    if s >= 1.0 {
        format!("{s:.0}")
    } else {
        format!("{s:.2}").trim_end_matches('0').to_string()
    }
}

/// Keep the end of a long path (the file name is what matters).
fn shorten_path(p: &str, max: usize) -> String {
    let n = p.chars().count();
    if n <= max || max < 4 {
        return p.to_string();
    }
    let tail: String = p.chars().skip(n - (max - 1)).collect();
    format!("…{tail}")
}

/// Three-row block digits, for the chainage read at arm's length.
fn big_glyph(c: char) -> [&'static str; 3] {
    match c {
        '0' => ["█▀█", "█ █", "█▄█"],
        '1' => ["▀█ ", " █ ", "▄█▄"],
        '2' => ["▀▀█", "█▀▀", "█▄▄"],
        '3' => ["▀▀█", " ▀█", "▄▄█"],
        '4' => ["█ █", "▀▀█", "  █"],
        '5' => ["█▀▀", "▀▀█", "▄▄█"],
        '6' => ["█▀▀", "█▀█", "█▄█"],
        '7' => ["▀▀█", "  █", "  █"],
        '8' => ["█▀█", "█▀█", "█▄█"],
        '9' => ["█▀█", "▀▀█", "▄▄█"],
        '.' => [" ", " ", "▄"],
        '-' => ["   ", "▀▀▀", "   "],
        _ => ["   ", "   ", "   "],
    }
}

/// The chainage in big digits: three lines, each glyph followed by a space.
pub fn big_text(s: &str) -> [String; 3] {
    let mut rows = [String::new(), String::new(), String::new()];
    for c in s.chars() {
        let g = big_glyph(c);
        for (row, part) in rows.iter_mut().zip(g) {
            row.push_str(part);
            row.push(' ');
        }
    }
    rows
}

fn draw_strip(app: &App, f: &mut Frame, area: Rect, theme: Theme) {
    let big = big_text(
        &app.chainage_m
            .map_or("--.--".to_string(), |c| format!("{c:.2}")),
    );
    let big_w = big[0].chars().count() as u16 + 2;
    let [left, right] =
        Layout::horizontal([Constraint::Length(big_w), Constraint::Min(20)]).areas(area);
    f.render_widget(Paragraph::new(chainage_readout(app, big, theme)), left);

    // The strip: the current segment, upstream manhole to downstream manhole.
    let at = app.chainage_m.unwrap_or(app.pipe.start_chainage_m);
    let Some((seg_i, up, down)) = app.pipe.segment_at(at) else {
        f.render_widget(Paragraph::new("no manholes in the profile"), right);
        return;
    };
    let spacing = app.pipe.joint_spacing_m.get(seg_i).copied().flatten();
    let strip = SegmentStrip {
        up: (up.0.as_str(), up.1),
        down: (down.0.as_str(), down.1),
        width: right.width as usize,
    };
    let (above, pipe) = strip.cells(app, spacing, theme);
    let to_line = |cells: StripRow| -> Line<'static> {
        Line::from(
            cells
                .into_iter()
                .map(|(c, s)| Span::styled(c.to_string(), s))
                .collect::<Vec<_>>(),
        )
    };
    f.render_widget(
        Paragraph::new(vec![
            to_line(above),
            to_line(pipe),
            strip.ends_line(app.chainage_m, theme),
            strip_info_line(app, spacing, theme),
        ]),
        right,
    );
}

/// The chainage in big digits with its unit, and under it its σ (or that there is no fix).
fn chainage_readout(app: &App, big: [String; 3], theme: Theme) -> Vec<Line<'static>> {
    let chainage = app.chainage_m;
    let style = theme.chainage(chainage.is_some());
    let mut lines: Vec<Line> = big
        .into_iter()
        .enumerate()
        .map(|(i, r)| {
            let unit = if i == 2 { "m" } else { " " };
            Line::from(vec![Span::styled(r, style), Span::styled(unit, style)])
        })
        .collect();
    lines.push(Line::from(Span::styled(
        match (chainage, app.sigma_m) {
            (Some(_), Some(sd)) => format!("chainage ±{sd:.2}"),
            (Some(_), None) => "chainage".to_string(),
            _ => "NO FIX YET".to_string(),
        },
        if chainage.is_some() {
            theme.dim()
        } else {
            theme.warn()
        },
    )));
    lines
}

/// One row of the strip: a character and its style per column.
type StripRow = Vec<(char, Style)>;

/// The current segment drawn across `width` columns, upstream manhole at the left edge.
struct SegmentStrip<'a> {
    up: (&'a str, f64),
    down: (&'a str, f64),
    width: usize,
}

impl SegmentStrip<'_> {
    /// The column of chainage `z_m`, clamped to the strip.
    fn col(&self, z_m: f64) -> usize {
        let (a, b) = (self.up.1, self.down.1);
        let last = self.width.saturating_sub(1) as f64;
        (((z_m - a) / (b - a).max(1e-6)) * last)
            .round()
            .clamp(0.0, last) as usize
    }

    /// Row 0 (defects above the pipe) and row 1 (the pipe with joint ticks and the robot).
    fn cells(&self, app: &App, spacing: Option<f64>, theme: Theme) -> (StripRow, StripRow) {
        let (a, b, w) = (self.up.1, self.down.1, self.width);
        let mut pipe: StripRow = vec![('─', theme.dim()); w];
        // Joints still to come, every L from the last one counted in the segment: where the
        // first joint lies after a manhole is not known until one is seen.
        let last_counted = app
            .joint_chainages_m
            .iter()
            .copied()
            .filter(|j| *j > a && *j < b)
            .fold(None, |m: Option<f64>, j| Some(m.map_or(j, |m| m.max(j))));
        if let (Some(l), Some(anchor)) = (spacing.filter(|l| *l > 0.0), last_counted) {
            let mut z = anchor + l;
            while z < b - 1e-6 {
                pipe[self.col(z)] = ('┼', theme.base());
                z += l;
            }
        }
        for &j in &app.joint_chainages_m {
            if j > a && j < b {
                pipe[self.col(j)] = ('╋', theme.good());
            }
        }
        pipe[0] = ('┃', theme.manhole());
        pipe[w - 1] = ('┃', theme.manhole());
        let mut above: StripRow = vec![(' ', theme.base()); w];
        for d in &app.defects {
            if d.chainage_m >= a && d.chainage_m <= b {
                above[self.col(d.chainage_m)] = ('▼', theme.defect(d.status));
            }
        }
        if let Some(c) = app.chainage_m {
            pipe[self.col(c)] = ('◆', theme.robot());
        }
        (above, pipe)
    }

    /// Row 2: the ends, named, with their chainages, and the robot's distance between them.
    fn ends_line(&self, chainage_m: Option<f64>, theme: Theme) -> Line<'static> {
        let (up, down) = (self.up, self.down);
        let left_lbl = format!("{} {:.1} m", up.0, up.1);
        let right_lbl = format!("{:.1} m {}", down.1, down.0);
        let mid = match chainage_m {
            Some(c) => format!("robot {:.2} m from {}", c - up.1, up.0),
            None => "robot: no position yet".to_string(),
        };
        let gap = self
            .width
            .saturating_sub(left_lbl.chars().count() + right_lbl.chars().count());
        let mid: String = mid.chars().take(gap.saturating_sub(2)).collect();
        let lpad = gap.saturating_sub(mid.chars().count()) / 2;
        let rpad = gap.saturating_sub(mid.chars().count() + lpad);
        Line::from(vec![
            Span::styled(left_lbl, theme.manhole()),
            Span::raw(" ".repeat(lpad)),
            Span::styled(mid, theme.robot()),
            Span::raw(" ".repeat(rpad)),
            Span::styled(right_lbl, theme.manhole()),
        ])
    }
}

/// Row 3 of the strip: the banner of the moment (a manhole recognised, a joint counted), or
/// the segment's facts.
fn strip_info_line(app: &App, spacing: Option<f64>, theme: Theme) -> Line<'static> {
    if let Some((id, corr)) = app.recent_manhole() {
        let text = match corr {
            Some(c) if c.abs() >= 0.005 => format!("MANHOLE {id} recognised: corrected {c:+.2} m"),
            _ => format!("MANHOLE {id} recognised"),
        };
        Line::from(Span::styled(text, theme.warn()))
    } else if app.at_joint() {
        let (_, z) = app.last_joint.unwrap_or((0.0, 0.0));
        // "At" only when the estimate is there: a joint is counted when its ring passes the
        // camera's band, which may be ahead of the robot.
        let here = app.chainage_m.is_some_and(|c| (c - z).abs() <= 0.15);
        let text = if here {
            format!("AT JOINT {} ({z:.2} m)", app.joints_counted)
        } else {
            format!("JOINT {} COUNTED at {z:.2} m", app.joints_counted)
        };
        Line::from(Span::styled(
            text,
            theme.good().add_modifier(Modifier::BOLD),
        ))
    } else {
        let joint = spacing.map_or("joints: spacing unknown".to_string(), |l| {
            format!("joints every {l:.2} m")
        });
        let material = app.pipe.material.as_deref().unwrap_or("pipe");
        let ev = app
            .evidence
            .map(|e| format!(" · by {}", e.label()))
            .unwrap_or_default();
        Line::from(Span::styled(
            format!(
                "{} mm {material} · {joint} · {} counted{ev}",
                app.pipe.diameter_mm, app.joints_counted
            ),
            theme.dim(),
        ))
    }
}

fn block(title: &str, theme: Theme) -> Block<'static> {
    Block::bordered().title(Span::styled(format!(" {title} "), theme.title()))
}

fn draw_survey(app: &App, f: &mut Frame, area: Rect, theme: Theme) {
    let [left, right] =
        Layout::horizontal([Constraint::Percentage(50), Constraint::Percentage(50)]).areas(area);
    draw_camera_panel(app, f, left, theme, false);
    let [ev, df, rb] = Layout::vertical([
        Constraint::Min(4),
        // Borders and the header row around the newest (up to four) defects.
        Constraint::Length(if app.defects.is_empty() {
            3
        } else {
            (app.defects.len() as u16).min(4) + 3
        }),
        Constraint::Length(4),
    ])
    .areas(right);
    draw_events(app, f, ev, theme);
    draw_defect_table(app, f, df, theme, true);
    draw_robot_summary(app, f, rb, theme);
}

fn draw_camera_panel(app: &App, f: &mut Frame, area: Rect, theme: Theme, full: bool) {
    let title = match &app.camera {
        Some(c) => {
            let ring = c
                .circle
                .map(|k| format!(" · joint ring r {:.0} px", k.r))
                .unwrap_or_default();
            format!("Camera · frame {}{ring}", c.frame)
        }
        None => "Camera".to_string(),
    };
    let b = block(&title, theme);
    let inner = b.inner(area);
    f.render_widget(b, area);
    let Some(cam) = &app.camera else {
        f.render_widget(
            Paragraph::new("no picture yet")
                .alignment(Alignment::Center)
                .style(theme.dim()),
            inner,
        );
        return;
    };
    let pic = if full && inner.height > 2 {
        let [pic, legend] =
            Layout::vertical([Constraint::Min(1), Constraint::Length(1)]).areas(inner);
        let text = if theme.color {
            "green ring: joint · orange box: defect"
        } else {
            "o ring: joint · # box: defect"
        };
        f.render_widget(Paragraph::new(text).style(theme.dim()), legend);
        pic
    } else {
        inner
    };
    f.render_widget(CameraWidget { frame: cam, theme }, pic);
    draw_cctv_overlay(app, f, pic, theme);
}

/// The CCTV overlay's lines for the console's state ([`crate::survey::overlay`], the same
/// text `--record-overlay` burns into recorded frames), over the picture's top-left corner.
pub fn cctv_overlay_lines(app: &App) -> Vec<String> {
    let when = [app.date.as_str(), app.wall.as_str()]
        .into_iter()
        .filter(|s| !s.is_empty())
        .collect::<Vec<_>>()
        .join(" ");
    let flow = app
        .chainage_m
        .and_then(|c| app.pipe.segment_at(c))
        .and_then(|(i, _, _)| app.pipe.flow.get(i).copied().flatten());
    crate::survey::overlay::cctv_overlay_lines(&crate::survey::overlay::OverlayText {
        when: &when,
        pipe: &app.pipe.name,
        segment: app.segment.as_deref(),
        flow,
        chainage_m: app.chainage_m,
    })
}

fn draw_cctv_overlay(app: &App, f: &mut Frame, pic: Rect, theme: Theme) {
    if pic.height < 4 || pic.width < 24 {
        return;
    }
    for (i, line) in cctv_overlay_lines(app).into_iter().enumerate() {
        let w = (line.chars().count() as u16).min(pic.width);
        let r = Rect {
            x: pic.x,
            y: pic.y + i as u16,
            width: w,
            height: 1,
        };
        f.render_widget(Clear, r);
        f.render_widget(Paragraph::new(line).style(theme.title()), r);
    }
}

fn event_mark(k: EventKind) -> &'static str {
    match k {
        EventKind::Joint => "┼",
        EventKind::Manhole => "M",
        EventKind::Defect => "▼",
        EventKind::Fault => "!",
        EventKind::Refused => "✗",
        EventKind::Operator => ">",
        EventKind::Info => "·",
    }
}

fn draw_events(app: &App, f: &mut Frame, area: Rect, theme: Theme) {
    let b = block("Events (newest first)", theme);
    let inner = b.inner(area);
    f.render_widget(b, area);
    if app.events.is_empty() {
        f.render_widget(Paragraph::new("nothing yet").style(theme.dim()), inner);
        return;
    }
    let lines: Vec<Line> = app
        .events
        .iter()
        .take(inner.height as usize)
        .map(|e| {
            Line::from(vec![
                Span::styled(format!("{:>5} ", clock_mmss(e.t_s)), theme.dim()),
                Span::styled(format!("{} ", event_mark(e.kind)), theme.event(e.kind)),
                Span::styled(e.text.clone(), theme.event(e.kind)),
            ])
        })
        .collect();
    f.render_widget(Paragraph::new(lines), inner);
}

/// Survey time as m:ss (h:mm:ss past an hour).
fn clock_mmss(t_s: f64) -> String {
    let t = t_s.max(0.0).round() as u64;
    if t >= 3600 {
        format!("{}:{:02}:{:02}", t / 3600, t / 60 % 60, t % 60)
    } else {
        format!("{}:{:02}", t / 60, t % 60)
    }
}

fn clock_text(c: Option<f64>) -> String {
    c.map_or("-".into(), |c| {
        format!("{:.0}h", if c < 0.5 { 12.0 } else { c })
    })
}

fn draw_defect_table(app: &App, f: &mut Frame, area: Rect, theme: Theme, compact: bool) {
    let b = block(&format!("Defects ({})", app.defects.len()), theme);
    if app.defects.is_empty() {
        let inner = b.inner(area);
        f.render_widget(b, area);
        f.render_widget(Paragraph::new("none found yet").style(theme.dim()), inner);
        return;
    }
    let header = if compact {
        Row::new(["code", "class", "chainage", "clock", "status"])
    } else {
        Row::new([
            "#",
            "code",
            "class",
            "chainage",
            "clock",
            "range",
            "intrusion",
            "conf",
            "status",
        ])
    }
    .style(theme.title());
    // Newest first in the compact list; in order of chainage on the defects screen.
    let mut order: Vec<usize> = (0..app.defects.len()).collect();
    if compact {
        order.reverse();
    } else {
        order.sort_by(|&i, &j| {
            app.defects[i]
                .chainage_m
                .total_cmp(&app.defects[j].chainage_m)
        });
    }
    let rows: Vec<Row> = order
        .iter()
        .map(|&i| {
            let d = &app.defects[i];
            let status = Cell::from(Span::styled(d.status.word(), theme.defect(d.status)));
            let class = d.class.replace('_', " ");
            // `*`: the fitted tool cleans this class (the profile's cleaning table).
            let fits = app.defect_fits_tool(i);
            let code = if fits {
                format!("*{}", d.code)
            } else {
                d.code.clone()
            };
            let row = if compact {
                Row::new(vec![
                    Cell::from(code),
                    Cell::from(class),
                    Cell::from(format!("{:.2} m", d.chainage_m)),
                    Cell::from(clock_text(d.clock)),
                    status,
                ])
            } else {
                Row::new(vec![
                    Cell::from(format!("{}", i + 1)),
                    Cell::from(code),
                    Cell::from(class),
                    Cell::from(format!("{:.2} m", d.chainage_m)),
                    Cell::from(clock_text(d.clock)),
                    Cell::from(d.range_m.map_or("-".into(), |m| format!("{m:.2} m"))),
                    Cell::from(d.intrusion_pct.map_or("-".into(), |p| format!("{p:.0} %"))),
                    Cell::from(format!("{:.0}%", d.confidence * 100.0)),
                    status,
                ])
            };
            if !compact && app.selected_defect == Some(i) {
                row.style(theme.selected())
            } else if fits {
                row.style(theme.good())
            } else {
                row
            }
        })
        .collect();
    let widths: Vec<Constraint> = if compact {
        vec![
            Constraint::Length(6),
            Constraint::Min(8),
            Constraint::Length(9),
            Constraint::Length(5),
            Constraint::Length(8),
        ]
    } else {
        vec![
            Constraint::Length(3),
            Constraint::Length(6),
            Constraint::Min(12),
            Constraint::Length(9),
            Constraint::Length(5),
            Constraint::Length(7),
            Constraint::Length(9),
            Constraint::Length(5),
            Constraint::Length(8),
        ]
    };
    f.render_widget(Table::new(rows, widths).header(header).block(b), area);
}

fn draw_defects_screen(app: &App, f: &mut Frame, area: Rect, theme: Theme) {
    let [table, work] = Layout::vertical([Constraint::Min(4), Constraint::Length(6)]).areas(area);
    draw_defect_table(app, f, table, theme, false);
    let b = block("Cleaning", theme);
    let inner = b.inner(work);
    f.render_widget(b, work);
    let cutter = app.robot.as_ref().map_or(CutterState::Safe, |r| r.cutter);
    let tool_line = Line::from(vec![
        Span::raw(format!("tool {} · cutter ", app.tool.word())),
        Span::styled(cutter.word(), theme.cutter(cutter)),
        Span::styled(
            format!(
                "   ({} arm, {} disarm)",
                key_label(&app.keys.arm_cutter),
                key_label(&app.keys.disarm_cutter)
            ),
            theme.dim(),
        ),
    ]);
    let mut lines = match &app.cleaning {
        None => vec![Line::from(format!(
            "No defect targeted. Select with {} {}, fit the tool ({}) and press {}.",
            key_label(&app.keys.defect_prev),
            key_label(&app.keys.defect_next),
            key_label(&app.keys.tool_next),
            key_label(&app.keys.target_defect)
        ))],
        Some(c) => cleaning_lines(app, c, theme),
    };
    match &app.cleaning_refusal {
        Some(why) => lines.push(Line::from(Span::styled(
            format!("refused: {why}"),
            theme.alarm(),
        ))),
        None => lines.push(Line::from(Span::styled(
            format!(
                "{} next step · {} abandon · * = cleanable with the {}",
                key_label(&app.keys.step_next),
                key_label(&app.keys.step_back),
                app.tool.word()
            ),
            theme.dim(),
        ))),
    }
    lines.push(tool_line);
    f.render_widget(Paragraph::new(lines), inner);
}

/// The targeted defect, its plan and the workflow's steps (ticked as the devices report).
fn cleaning_lines<'a>(app: &App, c: &super::app::Cleaning, theme: Theme) -> Vec<Line<'a>> {
    let d = &app.defects[c.defect];
    let done = c.work.steps_done();
    let mut steps = vec![];
    for (i, s) in STEPS.iter().enumerate() {
        let (mark, style) = if i < done {
            ("✓", theme.good())
        } else if i == done {
            ("▶", theme.warn())
        } else {
            ("·", theme.dim())
        };
        steps.push(Span::styled(format!("{mark} {s}  "), style));
    }
    vec![
        Line::from(vec![
            Span::raw(format!(
                "{} {} at {:.2} m, {}: ",
                d.code,
                d.class.replace('_', " "),
                d.chainage_m,
                clock_text(d.clock)
            )),
            Span::styled(d.status.word(), theme.defect(d.status)),
            Span::raw(format!(
                " · work at {:.2} m · {}",
                c.work.plan.work_chainage_m,
                stage_word(c.work.stage)
            )),
        ]),
        Line::from(steps),
    ]
}

fn draw_robot_summary(app: &App, f: &mut Frame, area: Rect, theme: Theme) {
    let b = block("Robot", theme);
    let inner = b.inner(area);
    f.render_widget(b, area);
    let Some(r) = &app.robot else {
        let text = if app.mode == Mode::Replay {
            "replay: no robot connected"
        } else {
            "no robot state yet"
        };
        f.render_widget(Paragraph::new(text).style(theme.dim()), inner);
        return;
    };
    let faulty: Vec<&str> = r.faulty_devices().map(|d| d.name.as_str()).collect();
    let health = if faulty.is_empty() && app.simulated_robot {
        Span::styled("all links ok (simulated robot)", theme.good())
    } else if faulty.is_empty() {
        Span::styled("all links ok", theme.good())
    } else {
        Span::styled(format!("FAULT: {}", faulty.join(", ")), theme.alarm())
    };
    let lines = vec![
        Line::from(format!(
            "{:+.2} m/s (asked {:+.2}) · tool {}",
            r.speed_m_s,
            app.speed_setpoint_m_s,
            r.tool.word()
        )),
        Line::from(vec![
            Span::raw("cutter "),
            Span::styled(r.cutter.word(), theme.cutter(r.cutter)),
            Span::raw(" · "),
            health,
        ]),
    ];
    f.render_widget(Paragraph::new(lines).wrap(Wrap { trim: true }), inner);
}

fn bar(value: f64, max: f64, width: usize) -> String {
    let n = ((value / max.max(1e-9)).clamp(0.0, 1.0) * width as f64).round() as usize;
    format!("{}{}", "█".repeat(n), "░".repeat(width - n))
}

fn draw_drives(app: &App, f: &mut Frame, area: Rect, theme: Theme) {
    let Some(r) = &app.robot else {
        let b = block("Drives and actuators", theme);
        let inner = b.inner(area);
        f.render_widget(b, area);
        let text = if app.mode == Mode::Replay {
            "replay: no robot connected"
        } else {
            "no robot state yet"
        };
        f.render_widget(Paragraph::new(text).style(theme.dim()), inner);
        return;
    };
    let [left, right] =
        Layout::horizontal([Constraint::Percentage(50), Constraint::Percentage(50)]).areas(area);
    let mut lines = vec![
        Line::from(format!(
            "wheels L {:>5.1} R {:>5.1} rpm",
            r.left_wheel_rpm, r.right_wheel_rpm
        )),
        Line::from(format!(
            "speed  {:+.2} m/s (asked {:+.2})",
            r.speed_m_s, app.speed_setpoint_m_s
        )),
    ];
    for a in &r.actuators {
        lines.push(Line::from(format!(
            "{:<11} {} {:>5.1}/{:.0} mm {:.1} A",
            a.name,
            bar(a.stroke_mm, a.max_stroke_mm, 6),
            a.stroke_mm,
            a.max_stroke_mm,
            a.current_a
        )));
    }
    let joints: Vec<Span> = r
        .arm_joints_deg
        .iter()
        .enumerate()
        .map(|(i, (name, deg))| {
            let text = format!("{name} {deg:+.1}° ");
            if JogAxis::ALL.get(app.arm_joint) == Some(&JogAxis::Joint(i + 1)) {
                Span::styled(text, theme.selected())
            } else {
                Span::raw(text)
            }
        })
        .collect();
    let mut arm = vec![Span::raw("joints ")];
    arm.extend(joints);
    if let Some(JogAxis::Cartesian(k)) = JogAxis::ALL.get(app.arm_joint) {
        arm.push(Span::styled(
            format!("jog tool {}", ["x", "y", "z"][*k]),
            theme.selected(),
        ));
    }
    lines.push(Line::from(arm));
    let hot = r.roll_temperature_c >= 70.0;
    lines.push(Line::from(vec![
        Span::styled(
            format!("roll   {:+.1}°  ", r.roll_angle_deg),
            if app.arm_joint == 0 {
                theme.selected()
            } else {
                theme.base()
            },
        ),
        Span::styled(
            format!("{:.0} °C", r.roll_temperature_c),
            if hot { theme.alarm() } else { theme.base() },
        ),
        Span::raw(format!("  {:.1} A", r.roll_current_a)),
    ]));
    lines.push(Line::from(vec![
        Span::raw("cutter "),
        Span::styled(r.cutter.word(), theme.cutter(r.cutter)),
        Span::raw(format!(" {:.0} rpm", r.cutter_speed_rpm)),
    ]));
    lines.push(Line::from(format!(
        "tool   {} · gimbal tilt {:+.1}°",
        r.tool.word(),
        r.gimbal_tilt_deg
    )));
    let b = block("Drives and actuators", theme);
    f.render_widget(Paragraph::new(lines).block(b), left);

    let rows: Vec<Row> = r
        .devices
        .iter()
        .map(|d| {
            let faults = if d.faults.is_empty() {
                "-".to_string()
            } else {
                d.faults.join("; ")
            };
            let fault_style = if d.faults.is_empty() {
                theme.dim()
            } else {
                theme.alarm()
            };
            Row::new(vec![
                Cell::from(d.name.clone()),
                Cell::from(Span::styled(d.link.word(), theme.link(d.link))),
                Cell::from(Span::styled(faults, fault_style)),
            ])
        })
        .collect();
    let bad = r
        .devices
        .iter()
        .filter(|d| d.link != LinkHealth::Ok || !d.faults.is_empty())
        .count();
    let title = if bad == 0 {
        "Devices: all ok".to_string()
    } else {
        format!("Devices: {bad} need attention")
    };
    let table = Table::new(
        rows,
        [
            Constraint::Length(10),
            Constraint::Length(8),
            Constraint::Min(10),
        ],
    )
    .header(Row::new(["device", "link", "faults"]).style(theme.title()))
    .block(block(&title, theme));
    f.render_widget(table, right);
}

fn draw_hints(app: &App, f: &mut Frame, area: Rect, theme: Theme) {
    let k = &app.keys;
    let mut spans: Vec<Span> = Vec::new();
    let mut hint = |key: &str, what: &str, style: Style| {
        spans.push(Span::styled(format!(" {} ", key_label(key)), style));
        spans.push(Span::styled(format!("{what} "), theme.dim()));
    };
    hint(&k.estop, "E-STOP", theme.estop(true));
    let tabs: String = Screen::ALL
        .iter()
        .enumerate()
        .map(|(i, s)| {
            if *s == app.screen {
                format!("[{} {}]", i + 1, s.title())
            } else {
                format!("{} {}", i + 1, s.title())
            }
        })
        .collect::<Vec<_>>()
        .join(" ");
    if app.mode == Mode::Replay {
        hint(&k.replay_pause, "pause", theme.key());
        hint(&k.replay_step, "step", theme.key());
        hint("↑↓", "pace", theme.key());
        hint("←→", "seek", theme.key());
    } else {
        // What this screen is for comes first: a newcomer reads the footer, not the help.
        match app.screen {
            Screen::Survey | Screen::Camera => {
                let drive = if app.speed_setpoint_m_s == 0.0 {
                    "drive"
                } else {
                    "speed"
                };
                hint(
                    &format!("{}{}", key_label(&k.faster), key_label(&k.slower)),
                    drive,
                    theme.key(),
                );
                hint(&k.stop, "stop", theme.key());
                hint(&k.observe, "observe", theme.key());
            }
            Screen::Defects => {
                hint(
                    &format!("{}{}", k.defect_prev, k.defect_next),
                    "select",
                    theme.key(),
                );
                hint(&k.target_defect, "target", theme.key());
                hint(
                    &format!("{}/{}", k.step_next, k.step_back),
                    "step",
                    theme.key(),
                );
            }
            Screen::Drives => {
                hint(
                    &format!("{}{}", k.press_extend, k.press_retract),
                    "press",
                    theme.key(),
                );
                hint(&k.arm_joint_next, "joint", theme.key());
                hint(&k.tool_next, "tool", theme.key());
                hint(&k.arm_cutter, "arm cutter", theme.key());
            }
            Screen::Events => {
                hint(&k.stop, "stop", theme.key());
                hint(&k.observe, "observe", theme.key());
            }
        }
    }
    hint(&k.help, "help", theme.key());
    hint(&k.quit, "quit", theme.key());
    let used: usize = spans.iter().map(|s| s.width()).sum();
    let tabs = if used + tabs.chars().count() < area.width as usize {
        tabs
    } else {
        format!(
            "[{} {}] tab: next",
            app.screen.index() + 1,
            app.screen.title()
        )
    };
    if used + tabs.chars().count() < area.width as usize {
        spans.push(Span::raw(
            " ".repeat(area.width as usize - used - tabs.chars().count()),
        ));
        spans.push(Span::styled(tabs, theme.base()));
    }
    f.render_widget(Paragraph::new(Line::from(spans)), area);
}

fn centered(area: Rect, w: u16, h: u16) -> Rect {
    let w = w.min(area.width);
    let h = h.min(area.height);
    Rect {
        x: area.x + (area.width - w) / 2,
        y: area.y + (area.height - h) / 2,
        width: w,
        height: h,
    }
}

fn draw_help(app: &App, f: &mut Frame, area: Rect, theme: Theme) {
    let group = if app.mode == Mode::Replay {
        Group::Replay
    } else {
        Group::Robot
    };
    let mut items: Vec<(String, &str)> = BINDINGS
        .iter()
        .filter(|b| b.group == Group::Global || b.group == group)
        .map(|b| (key_label(app.keys.name_of(b.field)), b.help))
        .collect();
    items.push(("ctrl-c".into(), "quit (stops motion first)"));
    items.push(("y / n".into(), "answer a question"));
    items.push(("esc".into(), "close help or question"));
    let cols = if area.width >= 80 { 2 } else { 1 };
    let per_col = items.len().div_ceil(cols);
    let h = (per_col as u16 + 3).min(area.height);
    let rect = centered(area, area.width.min(84), h);
    f.render_widget(Clear, rect);
    let b = block("Keys (? closes)", theme);
    let inner = b.inner(rect);
    f.render_widget(b, rect);
    let col_w = inner.width / cols as u16;
    for c in 0..cols {
        let lines: Vec<Line> = items
            .iter()
            .skip(c * per_col)
            .take(per_col)
            .map(|(k, what)| {
                Line::from(vec![
                    Span::styled(format!("{k:>9} "), theme.key()),
                    Span::raw(what.to_string()),
                ])
            })
            .collect();
        let r = Rect {
            x: inner.x + c as u16 * col_w,
            y: inner.y,
            width: col_w,
            height: inner.height,
        };
        f.render_widget(Paragraph::new(lines), r);
    }
}

/// The observation form: one line per field, the active one marked, the code's name once it
/// is one of the table's, and why the last Enter was refused.
fn draw_entry(app: &App, e: &ObservationEntry, f: &mut Frame, area: Rect, theme: Theme) {
    let at = app
        .chainage_m
        .map_or("no fix yet".to_string(), |c| format!("{c:.2} m"));
    let mut lines: Vec<Line> = ObservationEntry::FIELDS
        .iter()
        .enumerate()
        .map(|(i, name)| {
            let mark = if i == e.field { ">" } else { " " };
            let cursor = if i == e.field { "_" } else { "" };
            Line::from(format!("{mark} {name:<17} {}{cursor}", e.value(i)))
        })
        .collect();
    let named = app
        .codes
        .lookup(&e.code)
        .map_or(String::new(), |c| format!("  {} = {}", c.code, c.name));
    lines.push(Line::from(Span::styled(named, theme.dim())));
    lines.push(Line::from(match &e.error {
        Some(why) => Span::styled(why.clone(), theme.alarm()),
        None => Span::styled(
            "Tab next field · _ types a space · Enter log it · Esc cancel",
            theme.dim(),
        ),
    }));
    let rect = centered(area, 66, lines.len() as u16 + 2);
    f.render_widget(Clear, rect);
    let b = Block::bordered()
        .title(Span::styled(
            format!(" Observation at {at} "),
            theme.title(),
        ))
        .border_style(theme.title());
    f.render_widget(Paragraph::new(lines).block(b), rect);
}

fn draw_confirm(q: Confirm, f: &mut Frame, area: Rect, theme: Theme) {
    let (title, lines) = match q {
        Confirm::ArmCutter => (
            "Arm the cutter?",
            vec![
                "The cutter can turn once it is armed.".to_string(),
                "Check nobody is at the manhole opening.".to_string(),
                String::new(),
                "y = ARM the cutter    n = cancel".to_string(),
            ],
        ),
        Confirm::ReleaseEStop => (
            "Release the e-stop?",
            vec![
                "Motion will be allowed again.".to_string(),
                "The robot will not move until you drive it.".to_string(),
                String::new(),
                "y = release    n = keep it engaged".to_string(),
            ],
        ),
        Confirm::ToTarget => (
            "Move the tool onto the target?",
            vec![
                "The arm moves from the approach pose".to_string(),
                "to the defect, clear of the pipe wall.".to_string(),
                String::new(),
                "y = move to the target    n = stay".to_string(),
            ],
        ),
        Confirm::QuitWhileMoving => (
            "Quit while the robot moves?",
            vec![
                "The robot is moving. Quitting stops it".to_string(),
                "on every bus before pipescout exits.".to_string(),
                String::new(),
                "y = STOP and quit    n = keep surveying".to_string(),
            ],
        ),
    };
    let rect = centered(area, 48, lines.len() as u16 + 2);
    f.render_widget(Clear, rect);
    let b = Block::bordered()
        .title(Span::styled(format!(" {title} "), theme.warn()))
        .border_style(theme.warn());
    f.render_widget(Paragraph::new(lines.join("\n")).block(b), rect);
}

/// Below 80×24: the e-stop state, the chainage and what to do, nothing else.
fn draw_tiny(app: &App, f: &mut Frame, area: Rect, theme: Theme) {
    let chain = app
        .chainage_m
        .map_or("no fix yet".to_string(), |c| format!("{c:.2} m"));
    let mut lines = vec![
        Line::from(estop_span(app, theme)),
        Line::from(vec![
            Span::styled(format!("{} ", app.mode.word()), theme.title()),
            Span::styled(chain, theme.chainage(app.chainage_m.is_some())),
        ]),
    ];
    let faults = app.robot.as_ref().map_or(0, |r| r.faulty_devices().count());
    if faults > 0 {
        lines.push(Line::from(Span::styled(
            format!("{faults} device fault(s)"),
            theme.alarm(),
        )));
    }
    lines.push(Line::from(format!(
        "Terminal {}×{}: need {MIN_WIDTH}×{MIN_HEIGHT}.",
        area.width, area.height
    )));
    lines.push(Line::from(format!(
        "{} = E-STOP   {} = quit",
        key_label(&app.keys.estop),
        key_label(&app.keys.quit)
    )));
    f.render_widget(Paragraph::new(lines).wrap(Wrap { trim: true }), area);
    let _ = DefectStatus::Found;
}
