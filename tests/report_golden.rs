//! Golden files of every export of `pipescout report`, made from the fixed fixture log
//! (tests/fixtures/report/survey.jsonl) and the demo profile (insta snapshots in
//! tests/snapshots/). A change to any export shows here as a diff to review.

use pipescout::commands::report::{run, ReportArgs};
use pipescout::profile::Profile;
use pipescout::report::Standard;
use std::path::Path;

fn exports(standard: Standard) -> tempfile::TempDir {
    let out = tempfile::tempdir().unwrap();
    let args = ReportArgs {
        log: Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/report/survey.jsonl"),
        out: out.path().to_path_buf(),
        standard,
        operator: Some("A. Crew".into()),
    };
    run(&Profile::demo(), &args).unwrap();
    out
}

fn read(dir: &tempfile::TempDir, name: &str) -> String {
    std::fs::read_to_string(dir.path().join(name)).unwrap()
}

#[test]
fn golden_en13508_exports() {
    let d = exports(Standard::En13508);
    insta::assert_snapshot!("report_isybau_xml", read(&d, "isybau.xml"));
    insta::assert_snapshot!("report_en13508_text", read(&d, "en13508-2.txt"));
    insta::assert_snapshot!("report_observations_csv", read(&d, "observations.csv"));
    insta::assert_snapshot!("report_geojson", read(&d, "report.geojson"));
    insta::assert_snapshot!("report_html", read(&d, "report.html"));
}

#[test]
fn golden_pacp_exports() {
    let d = exports(Standard::Pacp);
    insta::assert_snapshot!("report_pacp_inspections", read(&d, "pacp/Inspections.csv"));
    insta::assert_snapshot!("report_pacp_conditions", read(&d, "pacp/Conditions.csv"));
    insta::assert_snapshot!("report_pacp_media", read(&d, "pacp/Media_Conditions.csv"));
    insta::assert_snapshot!("report_pacp_observations_csv", read(&d, "observations.csv"));
}
