//! A survey is a pure function of its inputs: the same recorded run surveys to the same log,
//! byte for byte apart from the header's `started_at`, and a survey's `--record` copy of what
//! it received surveys to that log again. The logs also pass the shared contract checker.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;

use common::{demo_profile, BIN};

/// 8 m of the demo pipe at 5 frames a second (joints, the start chamber, a defect),
/// rendered once per test process into the target's scratch directory and shared.
fn rendered_run() -> &'static Path {
    static RUN: std::sync::OnceLock<PathBuf> = std::sync::OnceLock::new();
    RUN.get_or_init(|| {
        let scratch = Path::new(env!("CARGO_TARGET_TMPDIR"));
        // Renders left by earlier test processes that have ended.
        for e in std::fs::read_dir(scratch).into_iter().flatten().flatten() {
            let name = e.file_name().to_string_lossy().into_owned();
            if let Some(pid) = name.strip_prefix("replay_identical-") {
                if !Path::new("/proc").join(pid).exists() {
                    let _ = std::fs::remove_dir_all(e.path());
                }
            }
        }
        let out = scratch.join(format!("replay_identical-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&out);
        common::synth_short_run(&out, 11);
        out
    })
}

/// glibc fills every fresh allocation with this byte, so that memory the survey might read
/// without writing holds the same bytes in every run, and these tests fail only for what they
/// are about. Reading unwritten memory (the ring detector once did, through warp_polar's
/// untouched outliers) is pinned by `survey_log_does_not_depend_on_uninitialised_memory`.
const ALLOCATION_PATTERN: &str = "85";

fn survey(source: &Path, log: &Path, extra: &[&std::ffi::OsStr]) {
    survey_with_env(
        source,
        log,
        extra,
        &[("MALLOC_PERTURB_", ALLOCATION_PATTERN)],
    );
}

fn survey_with_env(source: &Path, log: &Path, extra: &[&std::ffi::OsStr], env: &[(&str, &str)]) {
    let res = Command::new(BIN)
        .envs(env.iter().copied())
        .args(["survey", "--headless", "--profile"])
        .arg(demo_profile())
        .arg("--source")
        .arg(source)
        .arg("--log")
        .arg(log)
        .args(extra)
        .output()
        .unwrap();
    assert!(
        res.status.success(),
        "survey of {}: {}\n{}",
        source.display(),
        res.status,
        String::from_utf8_lossy(&res.stderr)
    );
}

/// The log's header (as JSON, without the given fields) and the rest of its bytes.
fn split_log(log: &Path, drop: &[&str]) -> (serde_json::Value, String) {
    let text = std::fs::read_to_string(log).unwrap();
    let (head, rest) = text.split_once('\n').expect("a header line");
    let mut header: serde_json::Value = serde_json::from_str(head).unwrap();
    assert_eq!(
        header["type"],
        "header",
        "{}: first line {head}",
        log.display()
    );
    let started = header["started_at"]
        .as_str()
        .expect("started_at")
        .to_string();
    chrono::DateTime::parse_from_rfc3339(&started)
        .unwrap_or_else(|e| panic!("started_at {started:?} is not RFC 3339: {e}"));
    for k in drop {
        header.as_object_mut().unwrap().remove(*k);
    }
    // Defect snapshots are stored beside the log, in a folder named after it: the same
    // snapshot of two logs differs only in that folder's name.
    let stem = log.file_stem().unwrap().to_string_lossy();
    let rest = rest.replace(
        &format!("\"snapshot\":\"{stem}.defects/"),
        "\"snapshot\":\"LOG.defects/",
    );
    (header, rest)
}

fn assert_same_log(a: &Path, b: &Path, drop: &[&str]) {
    let (ha, ra) = split_log(a, drop);
    let (hb, rb) = split_log(b, drop);
    assert_eq!(ha, hb, "headers differ (apart from {drop:?})");
    if ra != rb {
        // Keep both logs (and what they came from) for a look.
        let keep = Path::new(env!("CARGO_TARGET_TMPDIR")).join("replay_identical-differs");
        let _ = std::fs::create_dir_all(&keep);
        let _ = std::fs::copy(a, keep.join("a.jsonl"));
        let _ = std::fs::copy(b, keep.join("b.jsonl"));
        let at = ra
            .lines()
            .zip(rb.lines())
            .position(|(x, y)| x != y)
            .unwrap_or(ra.lines().count().min(rb.lines().count()));
        panic!(
            "{} and {} differ from line {}:\n  {:?}\n  {:?}",
            a.display(),
            b.display(),
            at + 2,
            ra.lines().nth(at),
            rb.lines().nth(at)
        );
    }
}

/// `python3 ../shared/tools/check_survey_log.py LOG RUN`, when the shared tools are there.
fn contract_check(log: &Path, run: &Path) {
    let tool = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../shared/tools/check_survey_log.py"
    );
    if !Path::new(tool).exists() {
        eprintln!("note: {tool} is absent; skipping the shared contract check");
        return;
    }
    let res = Command::new("python3")
        .arg(tool)
        .arg(log)
        .arg(run)
        .output()
        .expect("python3 runs");
    assert!(
        res.status.success(),
        "check_survey_log.py {}: {}{}",
        log.display(),
        String::from_utf8_lossy(&res.stdout),
        String::from_utf8_lossy(&res.stderr)
    );
}

fn frame_files(run: &Path) -> Vec<(String, Vec<u8>)> {
    let mut files: Vec<(String, Vec<u8>)> = std::fs::read_dir(run.join("frames"))
        .unwrap()
        .map(|e| {
            let e = e.unwrap();
            (
                e.file_name().to_string_lossy().into_owned(),
                std::fs::read(e.path()).unwrap(),
            )
        })
        .collect();
    files.sort();
    files
}

#[test]
fn surveying_a_recorded_run_twice_gives_identical_logs() {
    let tmp = tempfile::tempdir().unwrap();
    let run = rendered_run();
    let (a, b) = (tmp.path().join("a.jsonl"), tmp.path().join("b.jsonl"));
    survey(run, &a, &[]);
    survey(run, &b, &[]);
    assert_same_log(&a, &b, &["started_at"]);
    contract_check(&a, run);

    // Our own reader takes it whole, and it holds more than poses.
    let contents = pipescout::surveylog::read_log(&a).unwrap();
    assert!(!contents.torn_tail);
    let text = std::fs::read_to_string(&a).unwrap();
    assert!(
        text.contains("\"type\":\"joint\""),
        "8 m of a 2 m-jointed pipe and not one joint counted"
    );
}

#[test]
fn recorded_survey_replays_to_the_same_log() {
    let tmp = tempfile::tempdir().unwrap();
    let run = rendered_run();
    let rec = tmp.path().join("recorded");
    let (live, replay) = (
        tmp.path().join("live.jsonl"),
        tmp.path().join("replay.jsonl"),
    );
    survey(run, &live, &["--record".as_ref(), rec.as_os_str()]);
    // The recording holds what was received: the same images, byte for byte, and rows.
    assert!(
        frame_files(&rec) == frame_files(run),
        "recorded frames differ"
    );
    let rows = |dir: &Path| pipescout::source::read_run_csv(&dir.join("run.csv")).unwrap();
    assert_eq!(rows(&rec), rows(run));
    assert!(
        !rec.join("truth.csv").exists(),
        "a recording cannot know the truth"
    );

    survey(&rec, &replay, &[]);
    // The header names the source, which is another directory on replay.
    assert_same_log(&live, &replay, &["started_at", "source"]);
    contract_check(&replay, &rec);
}

#[test]
fn survey_log_does_not_depend_on_uninitialised_memory() {
    // glibc's MALLOC_PERTURB_ fills fresh allocations with a byte pattern: a log that changes
    // with it was computed from memory nobody wrote, and replays only by luck.
    let tmp = tempfile::tempdir().unwrap();
    let run = rendered_run();
    let plain = tmp.path().join("plain.jsonl");
    survey_with_env(run, &plain, &[], &[]);
    for pattern in ["85", "170"] {
        let log = tmp.path().join(format!("perturbed-{pattern}.jsonl"));
        survey_with_env(run, &log, &[], &[("MALLOC_PERTURB_", pattern)]);
        assert_same_log(&plain, &log, &["started_at"]);
    }
}
