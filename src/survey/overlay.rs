//! The CCTV text overlay inspection standards ask for on survey video (EN 13508-2 / PACP
//! practice): date and time, the section in the direction of survey (from manhole → to
//! manhole) with the survey direction against the flow, and the distance. Plain text only:
//! the console draws these lines over its camera pane, `--record-overlay` burns them into
//! recorded frames ([`crate::source::RunRecorder`]). No terminal and no image library here.

use crate::profile::{FlowDirection, Profile};

/// What the overlay says at one moment.
#[derive(Debug, Clone, Copy, Default)]
pub struct OverlayText<'a> {
    /// Date and time as they are to be shown; empty when not known.
    pub when: &'a str,
    pub pipe: &'a str,
    /// The section as pose records carry it: `MH1-MH2`, upstream manhole first.
    pub segment: Option<&'a str>,
    /// The flow relative to the survey (with the flow: a downstream survey).
    pub flow: Option<FlowDirection>,
    pub chainage_m: Option<f64>,
}

/// The overlay's lines, top to bottom.
pub fn cctv_overlay_lines(o: &OverlayText<'_>) -> Vec<String> {
    let segment = o
        .segment
        .map(|s| s.replacen('-', " → ", 1))
        .unwrap_or_else(|| "section unknown".into());
    // The direction qualifies the section; without one it says nothing.
    let direction = match (o.segment, o.flow) {
        (Some(_), Some(FlowDirection::With)) => " downstream",
        (Some(_), Some(FlowDirection::Against)) => " upstream",
        _ => "",
    };
    let distance = o
        .chainage_m
        .map_or("--.-- m".to_string(), |c| format!("{c:.2} m"));
    vec![
        format!("{}  {}", o.when, o.pipe).trim().to_string(),
        format!("{segment}{direction} · {distance}"),
    ]
}

/// The flow relative to the survey at a chainage: the segment's own, else the pipe's.
pub fn flow_at(profile: &Profile, chainage_m: f64) -> Option<FlowDirection> {
    let seg = profile.segment_at(chainage_m).and_then(|v| {
        profile
            .segments
            .iter()
            .find(|s| s.from == v.upstream.id && s.to == v.downstream.id)
    });
    seg.and_then(|s| s.flow).or(profile.pipe.flow)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn overlay_names_date_section_direction_and_distance() {
        let lines = cctv_overlay_lines(&OverlayText {
            when: "2026-02-14 10:42:07",
            pipe: "Demo pipe",
            segment: Some("MH1-MH2"),
            flow: Some(FlowDirection::With),
            chainage_m: Some(3.137),
        });
        assert_eq!(
            lines,
            vec![
                "2026-02-14 10:42:07  Demo pipe".to_string(),
                "MH1 → MH2 downstream · 3.14 m".to_string()
            ]
        );
        let unknown = cctv_overlay_lines(&OverlayText {
            pipe: "P",
            flow: Some(FlowDirection::With),
            ..OverlayText::default()
        });
        assert_eq!(
            unknown,
            vec!["P".to_string(), "section unknown · --.-- m".into()]
        );
    }

    #[test]
    fn a_segment_flow_overrides_the_pipes() {
        let mut p = Profile::demo();
        assert_eq!(flow_at(&p, 5.0), Some(FlowDirection::With));
        p.segments.push(crate::profile::Segment {
            from: "MH2".into(),
            to: "MH3".into(),
            joint_spacing_m: None,
            diameter_mm: None,
            material: None,
            flow: Some(FlowDirection::Against),
            first_joint_m: None,
            joints_m: None,
        });
        assert_eq!(flow_at(&p, 5.0), Some(FlowDirection::With));
        assert_eq!(flow_at(&p, 25.0), Some(FlowDirection::Against));
    }
}
