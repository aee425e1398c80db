//! `survey --headless` of several runs at once: each run's log is the log a survey of that
//! run alone writes (apart from the header's `started_at`), and a broken run is named in
//! the error while the others keep complete logs.

mod common;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use common::{demo_profile, BIN};

/// Two short rendered runs, named `north` and `south`, shared by the tests here.
fn two_runs() -> &'static (tempfile::TempDir, PathBuf, PathBuf) {
    static RUNS: std::sync::OnceLock<(tempfile::TempDir, PathBuf, PathBuf)> =
        std::sync::OnceLock::new();
    RUNS.get_or_init(|| {
        let dir = tempfile::tempdir().unwrap();
        let (a, b) = (dir.path().join("north"), dir.path().join("south"));
        common::synth_short_run(&a, 11);
        common::synth_short_run(&b, 12);
        (dir, a, b)
    })
}

fn survey(args: &[&std::ffi::OsStr]) -> Output {
    Command::new(BIN)
        .args(["survey", "--headless", "--profile"])
        .arg(demo_profile())
        .args(args)
        .output()
        .unwrap()
}

/// A log without its header's `started_at` (the only field that depends on the clock).
fn log_body(path: &Path) -> Vec<serde_json::Value> {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    text.lines()
        .map(|l| {
            let mut v: serde_json::Value = serde_json::from_str(l).unwrap();
            if v["type"] == "header" {
                v.as_object_mut().unwrap().remove("started_at");
            }
            v
        })
        .collect()
}

#[test]
fn each_log_of_a_batch_is_the_log_of_that_run_surveyed_alone() {
    let (_keep, north, south) = two_runs();
    let out = tempfile::tempdir().unwrap();
    let batch_dir = out.path().join("batch");
    let res = survey(&[
        "--source".as_ref(),
        north.as_os_str(),
        "--source".as_ref(),
        south.as_os_str(),
        "--log-dir".as_ref(),
        batch_dir.as_os_str(),
        "--jobs".as_ref(),
        "2".as_ref(),
    ]);
    let stderr = String::from_utf8_lossy(&res.stderr);
    assert!(res.status.success(), "batch: {stderr}");
    assert!(stderr.contains("batch: 2 runs on 2 workers"), "{stderr}");
    for run in [north, south] {
        let name = run.file_name().unwrap().to_str().unwrap();
        // Named as in the batch, elsewhere: defect snapshots are named after the log.
        let alone_dir = out.path().join("alone");
        std::fs::create_dir_all(&alone_dir).unwrap();
        let alone = alone_dir.join(format!("{name}.jsonl"));
        let res = survey(&[
            "--source".as_ref(),
            run.as_os_str(),
            "--log".as_ref(),
            alone.as_os_str(),
        ]);
        assert!(
            res.status.success(),
            "{}",
            String::from_utf8_lossy(&res.stderr)
        );
        let batched = log_body(&batch_dir.join(format!("{name}.jsonl")));
        let single = log_body(&alone);
        assert!(batched.len() > 10, "{name}: {} lines", batched.len());
        assert_eq!(
            batched, single,
            "{name}: the batch's log differs from the single survey's"
        );
    }
}

#[test]
fn a_broken_run_is_named_and_the_others_keep_their_logs() {
    let (_keep, north, south) = two_runs();
    let out = tempfile::tempdir().unwrap();
    // A run whose run.csv has a row that is not a time.
    let broken = out.path().join("broken-run");
    std::fs::create_dir_all(broken.join("frames")).unwrap();
    for f in std::fs::read_dir(north.join("frames")).unwrap().flatten() {
        std::fs::copy(f.path(), broken.join("frames").join(f.file_name())).unwrap();
    }
    let csv = std::fs::read_to_string(north.join("run.csv")).unwrap();
    let mut lines: Vec<String> = csv.lines().map(str::to_string).collect();
    lines[3] = "2,abc,".into();
    std::fs::write(broken.join("run.csv"), lines.join("\n") + "\n").unwrap();
    let logs = out.path().join("logs");
    let res = survey(&[
        "--source".as_ref(),
        north.as_os_str(),
        "--source".as_ref(),
        broken.as_os_str(),
        "--source".as_ref(),
        south.as_os_str(),
        "--log-dir".as_ref(),
        logs.as_os_str(),
        "--jobs".as_ref(),
        "2".as_ref(),
    ]);
    let stderr = String::from_utf8_lossy(&res.stderr);
    assert!(!res.status.success(), "a failed run must fail the batch");
    assert!(
        stderr.contains("failed: broken-run") && stderr.contains("run.csv:4"),
        "the error names the run and the line: {stderr}"
    );
    for name in ["north", "south"] {
        let body = log_body(&logs.join(format!("{name}.jsonl")));
        assert_eq!(
            body.last().unwrap()["type"],
            "summary",
            "{name}'s log is complete"
        );
    }
}

#[test]
fn several_sources_take_a_log_directory_not_one_log() {
    let (_keep, north, south) = two_runs();
    let res = survey(&[
        "--source".as_ref(),
        north.as_os_str(),
        "--source".as_ref(),
        south.as_os_str(),
        "--log".as_ref(),
        "one.jsonl".as_ref(),
    ]);
    assert!(!res.status.success());
    assert!(
        String::from_utf8_lossy(&res.stderr).contains("use --log-dir"),
        "{}",
        String::from_utf8_lossy(&res.stderr)
    );
}
