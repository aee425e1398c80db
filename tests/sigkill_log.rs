//! The survey log survives `kill -9`: a headless survey of a synthetic run is killed at
//! seeded random moments, and every log left behind must parse completely, end with a whole
//! line, be a prefix of the log of an uninterrupted survey, and have lost at most the last
//! second of processing. A log that exists is never overwritten.

use rand::{Rng, SeedableRng};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

const BIN: &str = env!("CARGO_BIN_EXE_pipescout");

/// Kills per run of the test, and the most wall time they may take together.
const KILLS: usize = 25;
const KILL_BUDGET_S: f64 = 40.0;
/// The loss a kill may cause, in seconds of processing.
const MAX_LOSS_S: f64 = 1.0;

fn demo_profile() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("profiles/demo.toml")
}

fn synth(out: &Path) {
    let res = Command::new(BIN)
        .args([
            "synth",
            "--max-length",
            "8",
            "--seed",
            "5",
            "--fps",
            "10",
            "--out",
        ])
        .arg(out)
        .output()
        .unwrap();
    assert!(
        res.status.success(),
        "synth: {}",
        String::from_utf8_lossy(&res.stderr)
    );
}

/// Start a survey; its stderr goes to `LOG.stderr` (a pipe nobody reads could fill and
/// stall it).
fn spawn_survey(run: &Path, log: &Path) -> Child {
    let stderr = std::fs::File::create(log.with_extension("stderr")).unwrap();
    Command::new(BIN)
        .args(["survey", "--headless", "--profile"])
        .arg(demo_profile())
        .arg("--source")
        .arg(run)
        .arg("--log")
        .arg(log)
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(stderr)
        .spawn()
        .unwrap()
}

/// The header line without `started_at`, which is the only thing allowed to differ.
fn header_sans_time(line: &str) -> serde_json::Value {
    let mut v: serde_json::Value = serde_json::from_str(line).unwrap();
    v.as_object_mut().unwrap().remove("started_at");
    v
}

fn pose_count(lines: &[&str]) -> usize {
    lines
        .iter()
        .filter(|l| l.starts_with("{\"type\":\"pose\""))
        .count()
}

/// An uninterrupted survey: its lines, and when poses started to appear and when it ended.
struct FullRun {
    text: String,
    poses: usize,
    first_pose_s: f64,
    end_s: f64,
}

impl FullRun {
    fn lines(&self) -> Vec<&str> {
        self.text.lines().collect()
    }
    /// Poses per second of processing.
    fn rate(&self) -> f64 {
        self.poses as f64 / (self.end_s - self.first_pose_s).max(1e-3)
    }
}

fn full_survey(run: &Path, log: &Path) -> FullRun {
    let start = Instant::now();
    let mut child = spawn_survey(run, log);
    let mut first_pose_s = None;
    let status = loop {
        if let Some(status) = child.try_wait().unwrap() {
            break status;
        }
        if first_pose_s.is_none() {
            let text = std::fs::read_to_string(log).unwrap_or_default();
            if text.contains("\"type\":\"pose\"") {
                first_pose_s = Some(start.elapsed().as_secs_f64());
            }
        }
        std::thread::sleep(Duration::from_millis(5));
    };
    let end_s = start.elapsed().as_secs_f64();
    let stderr = std::fs::read_to_string(log.with_extension("stderr")).unwrap();
    assert!(status.success(), "full survey failed: {status}\n{stderr}");
    let text = std::fs::read_to_string(log).unwrap();
    let poses = pose_count(&text.lines().collect::<Vec<_>>());
    let frames = std::fs::read_to_string(run.join("run.csv"))
        .unwrap()
        .lines()
        .count()
        - 1;
    assert_eq!(poses, frames, "the full survey logs one pose per frame");
    FullRun {
        text,
        poses,
        first_pose_s: first_pose_s.unwrap_or(end_s),
        end_s,
    }
}

/// Check what a kill left behind; returns the number of pose lines kept.
fn check_killed_log(log: &Path, full: &FullRun) -> Result<usize, String> {
    let name = log.display();
    let bytes = match std::fs::read(log) {
        Ok(b) => b,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(0),
        Err(e) => return Err(format!("{name}: {e}")),
    };
    if bytes.is_empty() {
        return Ok(0);
    }
    if bytes.last() != Some(&b'\n') {
        return Err(format!("{name}: ends in the middle of a line"));
    }
    let text = String::from_utf8(bytes).map_err(|e| format!("{name}: not UTF-8: {e}"))?;
    let lines: Vec<&str> = text.lines().collect();
    for (i, l) in lines.iter().enumerate() {
        let v: serde_json::Value =
            serde_json::from_str(l).map_err(|e| format!("{name}:{}: {e}: {l}", i + 1))?;
        if !v["type"].is_string() {
            return Err(format!("{name}:{}: no string type: {l}", i + 1));
        }
    }
    pipescout::surveylog::parse_log(text.as_bytes(), &name.to_string())
        .map_err(|e| e.to_string())?;
    let full_lines = full.lines();
    if header_sans_time(lines[0]) != header_sans_time(full_lines[0]) {
        return Err(format!("{name}: header differs: {}", lines[0]));
    }
    if lines.len() > full_lines.len() || lines[1..] != full_lines[1..lines.len()] {
        let at = (1..lines.len())
            .find(|&i| full_lines.get(i) != Some(&lines[i]))
            .unwrap_or(lines.len());
        return Err(format!(
            "{name}:{}: not a prefix of the full survey's log: {:?} vs {:?}",
            at + 1,
            lines.get(at),
            full_lines.get(at)
        ));
    }
    Ok(pose_count(&lines))
}

#[test]
fn log_survives_sigkill_at_random_moments() {
    let tmp = tempfile::tempdir().unwrap();
    let run = tmp.path().join("run");
    synth(&run);
    let full = full_survey(&run, &tmp.path().join("full.jsonl"));
    eprintln!(
        "full survey: {} poses, first after {:.2} s, done after {:.2} s ({:.0} poses/s)",
        full.poses,
        full.first_pose_s,
        full.end_s,
        full.rate()
    );

    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
    // Kill anywhere from before the log exists to a little after the survey would end,
    // within the time budget.
    let max_delay = (full.end_s * 1.1).min(2.0 * KILL_BUDGET_S / KILLS as f64);
    let started = Instant::now();
    let mut problems = Vec::new();
    let mut worst_loss_s: f64 = 0.0;
    for i in 0..KILLS {
        let delay = rng.gen_range(0.0..max_delay);
        let log = tmp.path().join(format!("killed-{i}.jsonl"));
        let spawned = Instant::now();
        let mut child = spawn_survey(&run, &log);
        std::thread::sleep(Duration::from_secs_f64(delay));
        let finished_first = child.try_wait().unwrap();
        child.kill().unwrap(); // SIGKILL on Unix
        let status = child.wait().unwrap();
        let alive_s = spawned.elapsed().as_secs_f64();
        let kept = match check_killed_log(&log, &full) {
            Ok(k) => k,
            Err(e) => {
                problems.push(format!("kill {i} after {delay:.3} s: {e}"));
                continue;
            }
        };
        if let Some(st) = finished_first {
            // It ended on its own before the kill: then the log must be complete.
            if !st.success() || kept != full.poses {
                problems.push(format!(
                    "kill {i}: survey ended by itself ({st}) with {kept} of {} poses",
                    full.poses
                ));
            }
            continue;
        }
        assert!(
            status.code().is_none(),
            "kill {i}: the survey was not killed"
        );
        // How far the survey should have got, by the full run's pace.
        let expected = ((delay - full.first_pose_s) * full.rate()).clamp(0.0, full.poses as f64);
        let loss_s = (expected - kept as f64) / full.rate();
        worst_loss_s = worst_loss_s.max(loss_s);
        eprintln!(
            "kill {i:2} after {delay:.3} s (alive {alive_s:.3} s): {kept:4} poses kept, ~{expected:4.0} expected, loss {loss_s:+.2} s"
        );
        if loss_s > MAX_LOSS_S {
            problems.push(format!(
                "kill {i} after {delay:.3} s: {kept} poses kept, about {expected:.0} processed: lost {loss_s:.2} s > {MAX_LOSS_S} s"
            ));
        }
    }
    eprintln!(
        "{KILLS} kills in {:.1} s, worst loss {worst_loss_s:.2} s",
        started.elapsed().as_secs_f64()
    );
    assert!(problems.is_empty(), "\n{}", problems.join("\n"));
}

#[test]
fn existing_log_is_never_overwritten() {
    let tmp = tempfile::tempdir().unwrap();
    let run = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/bad_inputs/runs/good");
    let log = tmp.path().join("survey.jsonl");
    let first = spawn_survey(&run, &log).wait().unwrap();
    let first_err = std::fs::read_to_string(log.with_extension("stderr")).unwrap();
    assert!(first.success(), "first survey: {first_err}");
    let before = std::fs::read(&log).unwrap();
    assert!(!before.is_empty());

    let second = spawn_survey(&run, &log).wait().unwrap();
    let stderr = std::fs::read_to_string(log.with_extension("stderr")).unwrap();
    assert!(!second.success(), "second survey to the same log succeeded");
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert!(
        stderr.contains(&log.display().to_string()) && stderr.contains("exists"),
        "the message must name the log and say it exists: {stderr}"
    );
    assert!(
        std::fs::read(&log).unwrap() == before,
        "the first log was changed"
    );

    // Nor is a file that merely happens to be there (an empty one, say).
    let other = tmp.path().join("empty.jsonl");
    std::fs::write(&other, b"").unwrap();
    let third = spawn_survey(&run, &other).wait().unwrap();
    assert!(
        !third.success(),
        "survey into an existing empty file succeeded"
    );
    assert!(std::fs::read(&other).unwrap().is_empty());
}
