//! `pipescout bench --run` through the real binary on a tiny synthesised run: the report
//! has the whole-survey figure, the stages of the real path and an actual `survey
//! --headless` beside it. No timing thresholds (speed lives in benchmarks).

mod common;

use std::ffi::OsStr;
use std::process::Command;

/// Run the binary; its stdout, or a panic with its stderr.
fn pipescout(args: &[&OsStr]) -> String {
    let out = Command::new(common::BIN).args(args).output().unwrap();
    assert!(
        out.status.success(),
        "pipescout {args:?} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).unwrap()
}

#[test]
fn bench_run_reports_the_whole_survey_its_stages_and_survey_beside_it() {
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("run");
    let s = |x: &'static str| OsStr::new(x);
    pipescout(&[
        s("synth"),
        s("--max-length"),
        s("3"),
        s("--out"),
        run.as_os_str(),
    ]);
    let frames = std::fs::read_dir(run.join("frames")).unwrap().count();
    let report = pipescout(&[s("bench"), s("--run"), run.as_os_str()]);
    for want in [
        "`bench --run` (run_headless in this process)",
        "`survey --headless` (subprocess",
        "read frame file",
        "decode (JPEG/PNG)",
        "grey + resize",
        "ring detector",
        "windowing + estimator + records",
        "log: queueing records",
        "**whole survey**",
        "log writer thread",
    ] {
        assert!(report.contains(want), "no {want:?} in:\n{report}");
    }
    // Both rows survey every frame of the run, with a frames/s figure.
    let rows: Vec<&str> = report
        .lines()
        .filter(|l| l.starts_with("| `bench --run`") || l.starts_with("| `survey --headless`"))
        .collect();
    assert!(rows.len() >= 2, "{report}");
    for row in rows {
        let cells: Vec<&str> = row.split('|').map(str::trim).collect();
        assert_eq!(cells[3], frames.to_string(), "{row}");
        let fps: f64 = cells[5].trim_matches('*').parse().unwrap();
        assert!(fps > 0.0, "{row}");
    }
    // The stage shares are percentages of the whole survey's wall time.
    let shares: f64 = report
        .lines()
        .filter(|l| l.ends_with(" % |") && !l.contains("log writer thread"))
        .filter(|l| !l.contains("**whole survey**"))
        .map(|l| {
            let cells: Vec<&str> = l.split('|').map(str::trim).collect();
            cells[3].trim_end_matches(" %").parse::<f64>().unwrap()
        })
        .sum();
    assert!(
        (shares - 100.0).abs() < 1.0,
        "shares sum to {shares}:\n{report}"
    );
}
