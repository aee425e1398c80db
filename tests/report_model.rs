//! The report model built from the fixed fixture log (tests/fixtures/report/survey.jsonl,
//! written by hand to the CONTRACT's section 3, with defect lines) and the demo profile.

use pipescout::profile::Profile;
use pipescout::report::{
    build_report, ChainageSource, ObservationSource, Report, ReportError, ReportOptions, Standard,
    SurveyDirection,
};
use pipescout::surveylog::{parse_log, Record};

const FIXTURE: &str = include_str!("fixtures/report/survey.jsonl");

fn records(text: &str) -> Vec<Record> {
    parse_log(text.as_bytes(), "survey.jsonl").unwrap().records
}

fn opts(standard: Standard) -> ReportOptions {
    ReportOptions {
        standard,
        operator: Some("A. Crew".into()),
        log_name: "survey.jsonl".into(),
    }
}

fn report(standard: Standard) -> Report {
    build_report(&records(FIXTURE), &Profile::demo(), &opts(standard)).unwrap()
}

#[test]
fn segments_get_headers_from_the_profile_and_the_log() {
    let r = report(Standard::En13508);
    assert_eq!(r.segments.len(), 2);
    let h = &r.segments[0].header;
    assert_eq!(h.id, "MH1-MH2");
    assert_eq!(
        (h.start_node.as_str(), h.finish_node.as_str()),
        ("MH1", "MH2")
    );
    assert_eq!(h.upstream_manhole, "MH1");
    assert_eq!(h.direction, Some(SurveyDirection::Downstream));
    assert_eq!(h.diameter_mm, 450.0);
    assert_eq!(h.material.as_deref(), Some("concrete"));
    assert_eq!(h.joint_length_m, Some(2.0));
    assert_eq!((h.length_m, h.length_surveyed_m), (20.0, 20.0));
    assert_eq!(
        (h.date.as_str(), h.time.as_str()),
        ("2026-12-16", "09:30:00")
    );
    assert_eq!(h.operator.as_deref(), Some("A. Crew"));
    assert_eq!(r.segments[1].header.start_chainage_m, 20.0);
    assert_eq!(r.chainages, ChainageSource::Live);
}

#[test]
fn observations_carry_codes_positions_and_quantities() {
    let r = report(Standard::En13508);
    let s0: Vec<(&str, f64)> = r.segments[0]
        .observations
        .iter()
        .map(|o| (o.code.as_str(), o.distance_m))
        .collect();
    assert_eq!(
        s0,
        [
            ("BCD", 0.0),
            ("BBA", 7.3),
            ("BAB", 13.1),
            ("BAB", 15.4),
            ("BDB", 18.0),
            ("BCE", 20.0)
        ]
    );
    let roots = &r.segments[0].observations[1];
    assert_eq!(roots.clock_from, Some(2));
    assert_eq!(roots.range_m, Some(0.62));
    assert_eq!(roots.intrusion_pct, Some(12.0));
    assert_eq!(roots.snapshot.as_deref(), Some("snapshots/roots.png"));
    assert_eq!(roots.video_hms(), "00:00:24");
    assert!(!roots.at_joint);
    assert!(matches!(roots.source, ObservationSource::Detector { .. }));
    let crack = &r.segments[0].observations[2];
    assert_eq!(crack.characterisation1.as_deref(), Some("A"));
    assert_eq!(crack.continuous.unwrap().code(), "S01");
    assert_eq!(
        r.segments[0].observations[3].continuous.unwrap().code(),
        "F01"
    );
    let remark = &r.segments[0].observations[4];
    assert_eq!(remark.source, ObservationSource::Operator);
    assert_eq!(remark.remark.as_deref(), Some("water level about 10 %"));
    // Distances in the second segment are from MH2; 28.05 m lies at the joint at 28 m.
    let deposits = &r.segments[1].observations[1];
    assert_eq!(deposits.code, "BBC");
    assert!((deposits.distance_m - 8.05).abs() < 1e-9);
    assert!(deposits.at_joint);
    // The log says the connection at 33.2 m is not at a joint.
    assert!(!r.segments[1].observations[2].at_joint);
    assert_eq!(r.segments[1].observations.last().unwrap().code, "BCE");
}

#[test]
fn localization_evidence_is_counted_from_the_log() {
    let r = report(Standard::En13508);
    assert_eq!(r.evidence.joints_detected, 17);
    assert_eq!(r.evidence.joints_inserted, 1);
    assert_eq!(r.evidence.joints_rejected, 1);
    assert_eq!(r.evidence.manholes.len(), 2);
    assert_eq!(r.evidence.manholes[0].correction_m, Some(0.12));
    assert_eq!(r.track.len(), 81);
    assert_eq!(r.segments[0].joints_m.len(), 9);
}

#[test]
fn a_pacp_report_uses_pacp_codes_and_access_points() {
    let r = report(Standard::Pacp);
    let codes: Vec<&str> = r.segments[0]
        .observations
        .iter()
        .map(|o| o.code.as_str())
        .collect();
    assert_eq!(codes, ["AMH", "RMB", "CM", "CM", "MGO", "AMH"]);
}

#[test]
fn smoothed_chainages_are_said_to_be_used() {
    let mut text = String::new();
    for (i, l) in FIXTURE.lines().enumerate() {
        text.push_str(l);
        text.push('\n');
        if i == 0 {
            text.push_str(
                r#"{"type":"smoothed","from_log":"live.jsonl","method":"FFBSm","frames":81,"mean_shift_m":0.02,"max_shift_m":0.1}"#,
            );
            text.push('\n');
        }
    }
    let r = build_report(&records(&text), &Profile::demo(), &opts(Standard::En13508)).unwrap();
    assert!(matches!(r.chainages, ChainageSource::Smoothed { .. }));
    assert!(
        r.chainages.describe().contains("smoothed"),
        "{}",
        r.chainages.describe()
    );
    assert!(ChainageSource::Live.describe().contains("not smoothed"));
}

#[test]
fn an_unknown_code_is_refused_naming_the_line_and_the_reason() {
    let text = FIXTURE.replace(r#""code":"BBC""#, r#""code":"BBX""#);
    let e = build_report(&records(&text), &Profile::demo(), &opts(Standard::En13508))
        .unwrap_err()
        .to_string();
    assert!(
        e.starts_with("survey.jsonl: defect BBX at frame 933"),
        "{e}"
    );
    assert!(
        e.contains("BBX is not in the code table (nearest: BB"),
        "{e}"
    );
}

#[test]
fn a_continuous_finish_without_a_start_is_refused() {
    let text = FIXTURE.replace(r#""continuous":"start""#, r#""continuous":"begin""#);
    let e = build_report(&records(&text), &Profile::demo(), &opts(Standard::En13508))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains(r#"continuous must be "start" or "finish", found "begin""#),
        "{e}"
    );
    let text = FIXTURE.replace(r#","continuous":"start""#, "");
    let e = build_report(&records(&text), &Profile::demo(), &opts(Standard::En13508))
        .unwrap_err()
        .to_string();
    assert!(e.contains("continuous finish of BAB with no start"), "{e}");
}

#[test]
fn a_survey_that_stops_short_ends_with_survey_abandoned() {
    // Keep the lines up to 30 m: the second segment is surveyed 10 m of 20.
    let text: String = FIXTURE
        .lines()
        .filter(|l| {
            let v: serde_json::Value = serde_json::from_str(l).unwrap();
            v["chainage_m"].as_f64().is_none_or(|c| c <= 30.0) && v["type"] != "summary"
        })
        .map(|l| format!("{l}\n"))
        .collect();
    let r = build_report(&records(&text), &Profile::demo(), &opts(Standard::En13508)).unwrap();
    let h = &r.segments[1].header;
    assert_eq!(h.length_surveyed_m, 10.0);
    let last = r.segments[1].observations.last().unwrap();
    assert_eq!((last.code.as_str(), last.distance_m), ("BDC", 10.0));
    assert_eq!(
        build_report(&records(&text), &Profile::demo(), &opts(Standard::Pacp))
            .unwrap()
            .segments[1]
            .observations
            .last()
            .unwrap()
            .code,
        "MSA"
    );
}

#[test]
fn a_log_without_poses_is_refused() {
    let text: String = FIXTURE
        .lines()
        .filter(|l| !l.contains(r#""type":"pose""#))
        .map(|l| format!("{l}\n"))
        .collect();
    let e = build_report(&records(&text), &Profile::demo(), &opts(Standard::En13508));
    assert_eq!(
        e.unwrap_err(),
        ReportError::NoPoses {
            log: "survey.jsonl".into()
        }
    );
}
