//! Malformed profiles and recorded runs, run through the real binary: each must fail with a
//! message that names the file and the place (`file:line:col:` for TOML, `file:line` for CSV),
//! never with a panic. The cases and their expected messages are in
//! `tests/bad_inputs/expected.tsv` (described in `tests/bad_inputs/README.md`).

mod common;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use common::{demo_profile, BIN};

fn cases_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/bad_inputs")
}

#[derive(Debug)]
struct Case {
    line: usize,
    kind: String,
    path: PathBuf,
    ok: bool,
    fragments: Vec<String>,
}

impl Case {
    fn expand(&self, fragment: &str) -> String {
        fragment.replace("{path}", &self.path.display().to_string())
    }
}

fn split_fragments(s: &str) -> Vec<String> {
    s.split(" | ")
        .map(str::trim)
        .filter(|f| !f.is_empty())
        .map(str::to_string)
        .collect()
}

fn cases() -> Vec<Case> {
    let table = cases_dir().join("expected.tsv");
    let text = std::fs::read_to_string(&table).unwrap();
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate() {
        if line.trim().is_empty() || line.starts_with('#') {
            continue;
        }
        let cols: Vec<&str> = line.split('\t').collect();
        assert!(
            (3..=4).contains(&cols.len()),
            "{}:{}: expected 3 or 4 tab-separated columns, found {}",
            table.display(),
            i + 1,
            cols.len()
        );
        let outcome = cols[2];
        assert!(
            outcome == "ok" || outcome == "fail",
            "{}:{}: outcome must be ok or fail, found {outcome:?}",
            table.display(),
            i + 1
        );
        let path = cases_dir().join(cols[1]);
        assert!(
            path.exists(),
            "{}:{}: {} does not exist",
            table.display(),
            i + 1,
            path.display()
        );
        out.push(Case {
            line: i + 1,
            kind: cols[0].to_string(),
            path,
            ok: outcome == "ok",
            fragments: split_fragments(cols.get(3).copied().unwrap_or("")),
        });
    }
    out
}

fn cases_of(kind: &str) -> Vec<Case> {
    let all = cases();
    assert!(
        all.iter().all(|c| c.kind == "profile" || c.kind == "run"),
        "kind must be profile or run"
    );
    all.into_iter().filter(|c| c.kind == kind).collect()
}

fn check_profile(case: &Case) -> Output {
    Command::new(BIN)
        .args(["profile", "check"])
        .arg(&case.path)
        .output()
        .unwrap()
}

fn survey(case: &Case, log: &Path) -> Output {
    Command::new(BIN)
        .args(["survey", "--headless", "--profile"])
        .arg(demo_profile())
        .arg("--source")
        .arg(&case.path)
        .arg("--log")
        .arg(log)
        .output()
        .unwrap()
}

/// Every way a failing case can go wrong, collected so one run reports all of them.
fn failures_of(case: &Case, out: &Output, fragments: &[String]) -> Vec<String> {
    let stderr = String::from_utf8_lossy(&out.stderr);
    let mut problems = Vec::new();
    let name = format!("expected.tsv:{} {}", case.line, case.path.display());
    if stderr.contains("panicked") || out.status.code().is_none() {
        problems.push(format!("{name}: crashed ({}):\n{stderr}", out.status));
        return problems;
    }
    if out.status.success() {
        problems.push(format!("{name}: exited 0, expected a failure"));
    }
    for f in fragments {
        let f = case.expand(f);
        if !stderr.contains(&f) {
            problems.push(format!("{name}: stderr lacks {f:?}; stderr was:\n{stderr}"));
        }
    }
    problems
}

/// Check every case on a few threads (each starts a process, which spends most of its
/// time loading OpenCV); the problems come back in table order.
fn check_all(cases: &[Case], check: impl Fn(usize, &Case) -> Vec<String> + Sync) -> Vec<String> {
    const THREADS: usize = 4;
    let mut found: Vec<(usize, Vec<String>)> = std::thread::scope(|s| {
        let workers: Vec<_> = (0..THREADS)
            .map(|t| {
                let check = &check;
                s.spawn(move || {
                    (t..cases.len())
                        .step_by(THREADS)
                        .map(|i| (i, check(i, &cases[i])))
                        .collect::<Vec<_>>()
                })
            })
            .collect();
        workers
            .into_iter()
            .flat_map(|w| w.join().unwrap())
            .collect()
    });
    found.sort_by_key(|(i, _)| *i);
    found.into_iter().flat_map(|(_, p)| p).collect()
}

#[test]
fn malformed_profiles_fail_naming_file_line_col_and_key() {
    let cases = cases_of("profile");
    assert!(cases.len() >= 20, "only {} profile cases", cases.len());
    assert!(cases.iter().all(|c| !c.ok), "a bad profile cannot be ok");
    let problems = check_all(&cases, |_, case| {
        let out = check_profile(case);
        let mut problems = failures_of(case, &out, &case.fragments);
        // The place comes first, as `file:` at least, so editors can jump to it.
        let stderr = String::from_utf8_lossy(&out.stderr);
        let prefix = format!("{}:", case.path.display());
        if !stderr.starts_with(&prefix) {
            problems.push(format!("{prefix} does not start stderr:\n{stderr}"));
        }
        if !out.stdout.is_empty() {
            problems.push(format!(
                "{}: printed to stdout for a bad profile",
                case.path.display()
            ));
        }
        problems
    });
    assert!(problems.is_empty(), "\n{}", problems.join("\n"));
}

#[test]
fn profile_check_reports_every_bad_file_and_still_checks_the_good_ones() {
    let cases = cases_of("profile");
    let out = Command::new(BIN)
        .args(["profile", "check"])
        .arg(&cases[0].path)
        .arg(demo_profile())
        .arg(&cases[1].path)
        .output()
        .unwrap();
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        stderr.contains(&format!("{}:", cases[0].path.display())),
        "{stderr}"
    );
    assert!(
        stderr.contains(&format!("{}:", cases[1].path.display())),
        "{stderr}"
    );
    assert!(
        stdout.contains(&format!("{}: OK", demo_profile().display())),
        "{stdout}"
    );
}

#[test]
fn malformed_runs_are_rejected_by_the_run_reader_with_file_and_line() {
    // The library-level half of the run cases: what `survey` must pass on to the operator.
    let mut problems = Vec::new();
    for case in cases_of("run") {
        let opened = pipescout::source::RunDirSource::open(&case.path);
        match (case.ok, opened) {
            (true, Ok(_)) => {}
            (true, Err(e)) => problems.push(format!("{}: {e}", case.path.display())),
            (false, Ok(_)) => problems.push(format!(
                "{}: opened, expected an error",
                case.path.display()
            )),
            (false, Err(e)) => {
                let msg = e.to_string();
                for f in &case.fragments {
                    let f = case.expand(f);
                    if !msg.contains(&f) {
                        problems.push(format!(
                            "expected.tsv:{}: error lacks {f:?}: {msg}",
                            case.line
                        ));
                    }
                }
            }
        }
    }
    assert!(problems.is_empty(), "\n{}", problems.join("\n"));
}

#[test]
fn corrupt_image_comes_through_as_a_frame_without_image() {
    use pipescout::source::FrameSource;
    let run = cases_dir().join("runs/corrupt_jpeg_among_good");
    let mut src = pipescout::source::RunDirSource::open(&run).unwrap();
    let mut seen = Vec::new();
    while let Some(frame) = src.next_frame() {
        let frame = frame.unwrap();
        seen.push((frame.index, frame.image.is_some(), frame.problem.clone()));
    }
    assert_eq!(seen.len(), 4);
    for (index, has_image, problem) in &seen {
        let bad = *index == 1 || *index == 3;
        assert_eq!(*has_image, !bad, "frame {index}: {problem:?}");
        if bad {
            let p = problem.as_deref().unwrap_or("");
            assert!(p.contains(&format!("{index:06}.jpg")), "frame {index}: {p}");
        }
    }
}

#[test]
fn malformed_runs_fail_the_survey_naming_the_file_and_line() {
    let tmp = tempfile::tempdir().unwrap();
    let cases: Vec<Case> = cases_of("run").into_iter().filter(|c| !c.ok).collect();
    assert!(cases.len() >= 10, "only {} bad run cases", cases.len());
    let problems = check_all(&cases, |i, case| {
        let log = tmp.path().join(format!("{i}.jsonl"));
        let out = survey(case, &log);
        let mut problems = failures_of(case, &out, &case.fragments);
        // A run rejected at the start leaves no log, so the same --log can be used again.
        if log.exists() {
            problems.push(format!(
                "expected.tsv:{}: a rejected run left a log behind",
                case.line
            ));
        }
        problems
    });
    assert!(problems.is_empty(), "\n{}", problems.join("\n"));
}

/// Parse a log into its JSON records (each line one object with a string `type`).
fn records(log: &Path) -> Vec<serde_json::Value> {
    let text = std::fs::read_to_string(log).unwrap();
    text.lines()
        .map(|l| {
            let v: serde_json::Value = serde_json::from_str(l)
                .unwrap_or_else(|e| panic!("{}: bad line {l:?}: {e}", log.display()));
            assert!(v["type"].is_string(), "{}: no type in {l}", log.display());
            v
        })
        .collect()
}

#[test]
fn runs_with_unreadable_frames_survey_to_the_end_logging_the_skips() {
    let tmp = tempfile::tempdir().unwrap();
    for case in cases_of("run").into_iter().filter(|c| c.ok) {
        let log = tmp.path().join(format!("{}.jsonl", case.line));
        let out = survey(&case, &log);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(
            out.status.success() && !stderr.contains("panicked"),
            "{}: {}\n{stderr}",
            case.path.display(),
            out.status
        );
        let skipped: Vec<u64> = case
            .fragments
            .iter()
            .filter_map(|f| f.strip_prefix("skipped="))
            .flat_map(|s| s.split(',').map(|n| n.parse::<u64>().unwrap()))
            .collect();
        let recs = records(&log);
        assert_eq!(recs[0]["type"], "header", "{}", log.display());
        let rows = std::fs::read_to_string(case.path.join("run.csv"))
            .unwrap()
            .lines()
            .count()
            - 1;
        let pose_frames: Vec<u64> = recs
            .iter()
            .filter(|r| r["type"] == "pose")
            .map(|r| r["frame"].as_u64().unwrap())
            .collect();
        assert_eq!(
            pose_frames,
            (0..rows as u64).collect::<Vec<_>>(),
            "{}: one pose per frame, skipped frames included",
            case.path.display()
        );
        let skip_records: Vec<&serde_json::Value> = recs
            .iter()
            .filter(|r| r["type"] == "frame_skipped")
            .collect();
        let skip_frames: Vec<u64> = skip_records
            .iter()
            .map(|r| r["frame"].as_u64().unwrap())
            .collect();
        assert_eq!(skip_frames, skipped, "{}", case.path.display());
        for r in skip_records {
            let reason = r["reason"].as_str().unwrap_or("");
            let name = format!("{:06}.jpg", r["frame"].as_u64().unwrap());
            assert!(reason.contains(&name), "reason {reason:?} lacks {name}");
        }
    }
}

/// A video file cut off before its index (an `.mp4` whose `moov` box never came): FFmpeg's
/// own complaint ("moov atom not found") must not precede pipescout's one message, and the
/// message names the file.
#[test]
fn truncated_video_fails_with_pipescouts_message_alone() {
    let tmp = tempfile::tempdir().unwrap();
    let video = tmp.path().join("cut.mp4");
    // An `ftyp` box, then an `mdat` box whose data stops early; no `moov` ever follows.
    let mut bytes =
        b"\x00\x00\x00\x18ftypmp42\x00\x00\x00\x00mp42isom\x00\x00\x10\x00mdat".to_vec();
    bytes.extend((0..4000u32).map(|i| (i.wrapping_mul(2_654_435_761) >> 24) as u8));
    std::fs::write(&video, bytes).unwrap();
    let out = Command::new(BIN)
        .args(["survey", "--headless", "--profile"])
        .arg(demo_profile())
        .arg("--source")
        .arg(&video)
        .arg("--log")
        .arg(tmp.path().join("log.jsonl"))
        .env_remove("OPENCV_FFMPEG_LOGLEVEL")
        .env_remove("OPENCV_FFMPEG_DEBUG")
        .env_remove("OPENCV_LOG_LEVEL")
        .output()
        .unwrap();
    assert!(!out.status.success());
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        !stdout.contains("moov") && !stderr.contains("moov"),
        "FFmpeg spoke:\nstdout: {stdout}\nstderr: {stderr}"
    );
    let lines: Vec<&str> = stderr.lines().collect();
    assert_eq!(lines.len(), 1, "one message only:\n{stderr}");
    assert!(
        lines[0].starts_with("pipescout: error: ") && lines[0].contains("cut.mp4"),
        "{stderr}"
    );
}
