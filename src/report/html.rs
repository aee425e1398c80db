//! The HTML report: one self-contained file (inline CSS, SVG drawn with plotters' SVG
//! backend, snapshots embedded as `data:` URIs, a content-security policy that forbids any
//! fetch). Per segment: the header, a pipe strip in the style of inspection reports (joints,
//! manholes, observations by code at their distance) and the observation table; for the
//! survey: the chainage estimate against time beside the odometry (σ band when logged) and
//! the localization evidence.

use super::model::{Observation, Report, SegmentReport};
use base64::Engine;
use plotters::prelude::*;

/// Reads a snapshot's bytes by the path the log gave (the command resolves it beside the
/// log); `None` when it cannot be read (the table says so).
pub type SnapshotReader<'a> = &'a dyn Fn(&str) -> Option<Vec<u8>>;

const STRIP_W: u32 = 1000;
const STRIP_H: u32 = 150;
const TRACK_W: u32 = 1000;
const TRACK_H: u32 = 320;

fn esc(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

fn draw_err<E: std::fmt::Debug>(e: E) -> String {
    format!("drawing the report's SVG: {e:?}")
}

/// The colour of an observation by its code's group (EN B?? / PACP families).
fn code_colour(code: &str) -> RGBColor {
    match code.get(..2).unwrap_or("") {
        "BA" | "CL" | "CC" | "CM" | "CS" | "FL" | "FC" | "FM" | "FS" => RGBColor(200, 30, 30),
        "BB" | "RF" | "RT" | "RM" | "RB" | "DA" | "DS" | "OB" => RGBColor(200, 120, 0),
        "TF" | "TB" | "TS" | "TR" | "BC" => RGBColor(30, 90, 200),
        _ => RGBColor(90, 90, 90),
    }
}

/// The pipe strip of a segment: distance from the start node along, joints as ticks.
fn strip_svg(s: &SegmentReport) -> Result<String, String> {
    let h = &s.header;
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (STRIP_W, STRIP_H)).into_drawing_area();
        root.fill(&WHITE).map_err(draw_err)?;
        let len = h.length_m.max(0.1);
        let mut chart = ChartBuilder::on(&root)
            .margin(10)
            .x_label_area_size(28)
            .build_cartesian_2d(-0.02 * len..len * 1.02, 0.0..1.0)
            .map_err(draw_err)?;
        chart
            .configure_mesh()
            .disable_y_axis()
            .disable_mesh()
            .x_desc(format!("distance from {} (m)", h.start_node))
            .draw()
            .map_err(draw_err)?;
        let pipe = ShapeStyle::from(&RGBColor(120, 120, 120)).stroke_width(2);
        chart
            .draw_series([Rectangle::new([(0.0, 0.35), (len, 0.65)], pipe)])
            .map_err(draw_err)?;
        let surveyed = RGBColor(210, 230, 250).filled();
        chart
            .draw_series([Rectangle::new(
                [(0.0, 0.36), (h.length_surveyed_m, 0.64)],
                surveyed,
            )])
            .map_err(draw_err)?;
        let tick = ShapeStyle::from(&RGBColor(60, 60, 60)).stroke_width(1);
        chart
            .draw_series(s.joints_m.iter().map(|j| {
                let d = (j - h.start_chainage_m).abs();
                PathElement::new([(d, 0.3), (d, 0.7)], tick)
            }))
            .map_err(draw_err)?;
        for (d, id) in [(0.0, &h.start_node), (len, &h.finish_node)] {
            chart
                .draw_series([Circle::new((d, 0.5), 9, BLACK.stroke_width(2))])
                .map_err(draw_err)?;
            chart
                .draw_series([Text::new(id.clone(), (d, 0.9), ("sans-serif", 13))])
                .map_err(draw_err)?;
        }
        for (i, o) in s
            .observations
            .iter()
            .filter(|o| o.frame.is_some())
            .enumerate()
        {
            let c = code_colour(&o.code);
            let y = if i % 2 == 0 { 0.18 } else { 0.08 };
            chart
                .draw_series([TriangleMarker::new((o.distance_m, 0.5), 7, c.filled())])
                .map_err(draw_err)?;
            chart
                .draw_series([Text::new(
                    format!("{} {:.1}", o.code, o.distance_m),
                    (o.distance_m, y + 0.1),
                    ("sans-serif", 12).into_font().color(&c),
                )])
                .map_err(draw_err)?;
        }
        root.present().map_err(draw_err)?;
    }
    Ok(svg)
}

/// Estimated chainage against time, with the σ band, beside the odometry.
fn track_svg(r: &Report) -> Result<String, String> {
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (TRACK_W, TRACK_H)).into_drawing_area();
        root.fill(&WHITE).map_err(draw_err)?;
        let t_max = r.track.last().map_or(1.0, |p| p.t_s).max(1.0);
        let c_max = r
            .track
            .iter()
            .flat_map(|p| {
                [
                    p.chainage_m + p.sigma_m.unwrap_or(0.0),
                    p.odometry_m.unwrap_or(0.0),
                ]
            })
            .fold(1.0, f64::max);
        let mut chart = ChartBuilder::on(&root)
            .margin(12)
            .x_label_area_size(32)
            .y_label_area_size(48)
            .build_cartesian_2d(0.0..t_max, 0.0..c_max * 1.05)
            .map_err(draw_err)?;
        chart
            .configure_mesh()
            .x_desc("time (s)")
            .y_desc("metres")
            .light_line_style(RGBColor(235, 235, 235))
            .draw()
            .map_err(draw_err)?;
        let band: Vec<(f64, f64)> = r
            .track
            .iter()
            .filter_map(|p| Some((p.t_s, p.chainage_m + p.sigma_m?)))
            .chain(
                r.track
                    .iter()
                    .rev()
                    .filter_map(|p| Some((p.t_s, p.chainage_m - p.sigma_m?))),
            )
            .collect();
        if !band.is_empty() {
            chart
                .draw_series([Polygon::new(band, RGBColor(30, 90, 200).mix(0.2).filled())])
                .map_err(draw_err)?
                .label("±σ")
                .legend(|(x, y)| {
                    Rectangle::new(
                        [(x, y - 4), (x + 16, y + 4)],
                        RGBColor(30, 90, 200).mix(0.2),
                    )
                });
        }
        let blue = RGBColor(30, 90, 200);
        chart
            .draw_series(LineSeries::new(
                r.track.iter().map(|p| (p.t_s, p.chainage_m)),
                blue.stroke_width(2),
            ))
            .map_err(draw_err)?
            .label("chainage estimate")
            .legend(move |(x, y)| PathElement::new([(x, y), (x + 16, y)], blue.stroke_width(2)));
        let grey = RGBColor(150, 150, 150);
        chart
            .draw_series(LineSeries::new(
                r.track.iter().filter_map(|p| Some((p.t_s, p.odometry_m?))),
                grey.stroke_width(1),
            ))
            .map_err(draw_err)?
            .label("odometry")
            .legend(move |(x, y)| PathElement::new([(x, y), (x + 16, y)], grey));
        let red = RGBColor(200, 30, 30);
        chart
            .draw_series(
                r.evidence
                    .manholes
                    .iter()
                    .map(|m| Circle::new((m.t_s, m.chainage_m), 5, red.filled())),
            )
            .map_err(draw_err)?
            .label("manhole")
            .legend(move |(x, y)| Circle::new((x + 8, y), 4, red.filled()));
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperLeft)
            .background_style(WHITE.mix(0.9))
            .border_style(BLACK)
            .draw()
            .map_err(draw_err)?;
        root.present().map_err(draw_err)?;
    }
    Ok(svg)
}

fn snapshot_cell(o: &Observation, read: SnapshotReader) -> String {
    let Some(path) = &o.snapshot else {
        return String::new();
    };
    let mime = if path.to_ascii_lowercase().ends_with(".png") {
        "image/png"
    } else {
        "image/jpeg"
    };
    match read(path) {
        Some(bytes) => format!(
            "<img alt=\"{}\" src=\"data:{mime};base64,{}\">",
            esc(path),
            base64::engine::general_purpose::STANDARD.encode(bytes)
        ),
        None => format!("<span class=\"missing\">{} not found</span>", esc(path)),
    }
}

fn observation_rows(s: &SegmentReport, read: SnapshotReader) -> String {
    let mut rows = String::new();
    for o in &s.observations {
        let opt = |v: Option<String>| esc(&v.unwrap_or_default());
        let chars = [o.characterisation1.clone(), o.characterisation2.clone()]
            .into_iter()
            .flatten()
            .collect::<Vec<_>>()
            .join(" ");
        rows.push_str(&format!(
            "<tr><td class=\"n\">{:.2}</td><td><b>{}</b> {}</td><td>{}</td><td>{}</td>\
             <td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td></tr>\n",
            o.distance_m,
            esc(&o.code),
            esc(&o.name),
            esc(&chars),
            opt(o.clock_from.map(|c| c.to_string())),
            if o.at_joint { "yes" } else { "" },
            opt(o.continuous.map(|c| c.code())),
            opt(o.intrusion_pct.map(|q| format!("{q} %"))),
            opt(o.range_m.map(|r| format!("{r:.2} m"))),
            opt(o.remark.clone()),
            esc(&o.video_hms()),
            snapshot_cell(o, read),
        ));
    }
    rows
}

fn segment_html(s: &SegmentReport, read: SnapshotReader) -> Result<String, String> {
    let h = &s.header;
    let cells = [
        ("Segment", h.id.clone()),
        ("Upstream manhole", h.upstream_manhole.clone()),
        ("Downstream manhole", h.downstream_manhole.clone()),
        (
            "Direction",
            h.direction
                .map_or("not in the profile".into(), |d| d.label().to_string()),
        ),
        ("Diameter", format!("{:.0} mm", h.diameter_mm)),
        ("Material", h.material.clone().unwrap_or_default()),
        (
            "Joint length",
            h.joint_length_m
                .map(|l| format!("{l:.2} m"))
                .unwrap_or_default(),
        ),
        ("Length", format!("{:.2} m", h.length_m)),
        ("Length surveyed", format!("{:.2} m", h.length_surveyed_m)),
        ("Date", format!("{} {}", h.date, h.time)),
        ("Operator", h.operator.clone().unwrap_or_default()),
        ("Profile", h.profile.clone()),
    ];
    let header: String = cells
        .iter()
        .map(|(k, v)| format!("<div><span>{}</span>{}</div>", esc(k), esc(v)))
        .collect();
    Ok(format!(
        "<section><h2>Segment {id}: {up} → {down}</h2><div class=\"hdr\">{header}</div>\n\
         <div class=\"svg\">{strip}</div>\n<table><tr><th>Distance m</th><th>Code</th>\
         <th>Char.</th><th>Clock</th><th>Joint</th><th>Cont.</th><th>Intrusion</th>\
         <th>Range</th><th>Remarks</th><th>Video</th><th>Snapshot</th></tr>\n{rows}</table>\
         </section>\n",
        id = esc(&h.id),
        up = esc(&h.start_node),
        down = esc(&h.finish_node),
        strip = strip_svg(s)?,
        rows = observation_rows(s, read),
    ))
}

fn evidence_html(r: &Report) -> String {
    let e = &r.evidence;
    let mut rows = format!(
        "<li>{} poses; joints counted: {} detected, {} inserted (missed, plainly passed by \
         odometry), {} rejected</li>",
        e.frames, e.joints_detected, e.joints_inserted, e.joints_rejected
    );
    if let Some(l) = e.learned_joint_spacing_m {
        rows.push_str(&format!(
            "<li>joint spacing learned from odometry: {l:.3} m</li>"
        ));
    }
    for m in &e.manholes {
        let how = m.how.clone().unwrap_or_else(|| "recognised".into());
        let corr = m
            .correction_m
            .map(|c| format!(", corrected {c:+.2} m"))
            .unwrap_or_default();
        rows.push_str(&format!(
            "<li>manhole {} {how} at {:.1} s, {:.2} m{corr}</li>",
            esc(&m.id),
            m.t_s,
            m.chainage_m
        ));
    }
    format!("<ul>{rows}</ul>")
}

const STYLE: &str = "body{font-family:sans-serif;margin:24px;color:#222}\
h1{font-size:22px}h2{font-size:18px;margin-top:28px}\
.hdr{display:grid;grid-template-columns:repeat(4,1fr);gap:4px 16px;margin:8px 0}\
.hdr span{display:block;font-size:11px;color:#666}\
table{border-collapse:collapse;width:100%;font-size:13px}\
td,th{border:1px solid #ccc;padding:3px 6px;text-align:left;vertical-align:top}\
th{background:#eef}.n{text-align:right}.missing{color:#a00}\
img{max-width:160px;image-rendering:pixelated;width:96px}.meta{color:#444}";

/// The whole report as one HTML file.
pub fn write_html(r: &Report, read: SnapshotReader) -> Result<String, String> {
    let mut body = String::new();
    for s in &r.segments {
        body.push_str(&segment_html(s, read)?);
    }
    let notes: String = r
        .notes
        .iter()
        .map(|n| format!("<li>{}</li>", esc(n)))
        .collect();
    Ok(format!(
        "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">\
         <meta http-equiv=\"Content-Security-Policy\" content=\"default-src 'none'; \
         img-src data:; style-src 'unsafe-inline'\">\
         <title>Survey report: {name}</title><style>{STYLE}</style></head><body>\n\
         <h1>Survey report: {name}</h1>\n<p class=\"meta\">Started {start} · codes: {std} · \
         chainages: {chain} · log written by {tool}</p>\n\
         <h2>Localization</h2><div class=\"svg\">{track}</div>{evidence}\n{body}\
         {notes}</body></html>\n",
        name = esc(&r.profile),
        start = esc(&r.started_at),
        std = r.standard.label(),
        chain = esc(&r.chainages.describe()),
        tool = esc(&r.log_tool),
        track = track_svg(r)?,
        evidence = evidence_html(r),
        notes = if notes.is_empty() {
            String::new()
        } else {
            format!("<h2>Notes</h2><ul>{notes}</ul>")
        },
    ))
}
