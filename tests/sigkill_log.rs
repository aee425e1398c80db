//! The survey log survives `kill -9`: a headless survey of a synthetic run is killed at
//! seeded random moments, and every log left behind must parse completely, end with a whole
//! line, be a prefix of the log of an uninterrupted survey, and have lost at most the last
//! second of processing. A log that exists is never overwritten.
//!
//! "A random moment" is a random point of the survey's progress (frames read, from
//! `/proc/PID/io`), and the loss is frames read minus poses logged, in seconds at the pace of
//! an uninterrupted survey: both hold on a loaded machine, where wall-clock delays would not.
//! The rendered 8 m run is stretched (each frame shown several times) until an uninterrupted
//! survey of it takes a couple of seconds, or every kill would fall within its first second.
//! Linux only (`/proc`), like the robot.

mod common;

use rand::{Rng, SeedableRng};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use common::{demo_profile, BIN};

/// Kills per run of the test.
const KILLS: usize = 25;
/// Kills running at once.
const KILL_THREADS: usize = 3;
/// The loss a kill may cause, in seconds of processing.
const MAX_LOSS_S: f64 = 1.0;

/// How long an uninterrupted survey of the stretched run should take (see
/// [`stretched_run`]): long enough that most kills come more than a second in, short enough
/// to kill it 25 times; and the least it may take for the test to mean anything.
const FULL_SURVEY_S: f64 = 2.0;
const MIN_FULL_SURVEY_S: f64 = 1.5;

/// The rendered run with every frame repeated `repeat` times (hard links; times and
/// odometry interpolated), as a camera at `repeat` times the frame rate would see it. The
/// survey is fast, so without this it would finish before "lost at most the last second"
/// could tell a crash-safe log from one written at the end.
fn stretched_run(rendered: &Path, out: &Path, repeat: usize) {
    let rows = pipescout::source::read_run_csv(&rendered.join("run.csv")).unwrap();
    let images = {
        let mut v: Vec<PathBuf> = std::fs::read_dir(rendered.join("frames"))
            .unwrap()
            .map(|e| e.unwrap().path())
            .collect();
        v.sort();
        v
    };
    assert_eq!(images.len(), rows.len());
    std::fs::create_dir_all(out.join("frames")).unwrap();
    let mut csv = String::from("frame,t_s,odometry_m\n");
    for (i, row) in rows.iter().enumerate() {
        let next = rows.get(i + 1);
        for r in 0..repeat {
            let n = i * repeat + r;
            let f = r as f64 / repeat as f64;
            let t = next.map_or(row.t_s + f * 0.1, |nx| row.t_s + f * (nx.t_s - row.t_s));
            let odo = match (row.odometry_m, next.and_then(|nx| nx.odometry_m)) {
                (Some(a), Some(b)) => format!("{:.5}", a + f * (b - a)),
                (Some(a), None) => format!("{a:.5}"),
                _ => String::new(),
            };
            csv.push_str(&format!("{n},{t:.5},{odo}\n"));
            std::fs::hard_link(&images[i], out.join("frames").join(format!("{n:06}.jpg"))).unwrap();
        }
    }
    std::fs::write(out.join("run.csv"), csv).unwrap();
}

/// Start a survey; its stderr goes to `LOG.stderr` (a pipe nobody reads could fill and
/// stall it).
fn spawn_survey(run: &Path, log: &Path) -> Child {
    let stderr = std::fs::File::create(log.with_extension("stderr")).unwrap();
    Command::new(BIN)
        // Fresh allocations hold a fixed byte, so that a read of unwritten memory (pinned in
        // replay_identical.rs) cannot make the killed logs differ from the full one.
        .env("MALLOC_PERTURB_", "85")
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

/// An uninterrupted survey: its lines, and when it started reading frames and when it ended
/// (timed by what it read, not by its log, which is what is under test).
struct FullRun {
    text: String,
    poses: usize,
    first_frame_s: f64,
    end_s: f64,
}

impl FullRun {
    fn lines(&self) -> Vec<&str> {
        self.text.lines().collect()
    }
    /// Seconds from reading the first frame to the end.
    fn processing_s(&self) -> f64 {
        (self.end_s - self.first_frame_s).max(1e-3)
    }
    /// Poses (frames) per second of processing.
    fn rate(&self) -> f64 {
        self.poses as f64 / self.processing_s()
    }
}

fn full_survey(run: &Path, log: &Path, startup_bytes: u64) -> FullRun {
    let progress = ReadProgress::of(run, startup_bytes);
    let start = Instant::now();
    let mut child = spawn_survey(run, log);
    let mut first_frame_s = None;
    let status = loop {
        if let Some(status) = child.try_wait().unwrap() {
            break status;
        }
        if first_frame_s.is_none()
            && read_rchar(child.id()).is_some_and(|r| progress.frames_read(r) > 0)
        {
            first_frame_s = Some(start.elapsed().as_secs_f64());
        }
        std::thread::sleep(Duration::from_millis(2));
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
        first_frame_s: first_frame_s.unwrap_or(0.0),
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

/// How many frames a survey has read, from the bytes it has read (`rchar` of
/// `/proc/PID/io`): the survey reads its shared libraries' headers and such, the profile,
/// run.csv, then each image whole, in order.
struct ReadProgress {
    before_frames: u64,
    /// Bytes read when frame `i` has been read: `cumulative[i]`.
    cumulative: Vec<u64>,
}

impl ReadProgress {
    fn of(run: &Path, startup_bytes: u64) -> ReadProgress {
        let size = |p: PathBuf| std::fs::metadata(p).unwrap().len();
        let mut names: Vec<PathBuf> = std::fs::read_dir(run.join("frames"))
            .unwrap()
            .map(|e| e.unwrap().path())
            .collect();
        names.sort();
        let mut total = 0;
        let cumulative = names
            .into_iter()
            .map(|p| {
                total += size(p);
                total
            })
            .collect();
        ReadProgress {
            before_frames: startup_bytes + size(run.join("run.csv")) + size(demo_profile()),
            cumulative,
        }
    }

    fn frames_read(&self, rchar: u64) -> usize {
        let in_frames = rchar.saturating_sub(self.before_frames);
        self.cumulative.partition_point(|&c| c <= in_frames)
    }
}

/// Bytes a survey reads before it reads its run, other than the profile: measured on a
/// survey that stops at an empty run.csv. (Start-up reads it does not make, such as OpenCV's
/// on the first image, then count as frames: the measure errs strict.)
fn startup_bytes(tmp: &Path) -> u64 {
    let run = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/bad_inputs/runs/empty_run_csv");
    let child = spawn_survey(&run, &tmp.join("startup.jsonl"));
    let pid = child.id();
    // Read its counters as a zombie, after it has done everything and before it is reaped.
    let started = Instant::now();
    while started.elapsed() < Duration::from_secs(10) {
        let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).unwrap_or_default();
        if stat
            .rsplit(')')
            .next()
            .and_then(|r| r.split_whitespace().next())
            == Some("Z")
        {
            break;
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    let rchar = read_rchar(pid).unwrap_or(0);
    let status = child.wait_with_output().unwrap().status;
    assert!(!status.success(), "a survey of an empty run.csv succeeded");
    rchar.saturating_sub(std::fs::metadata(demo_profile()).unwrap().len())
}

/// Stop the process (SIGSTOP), wait until it is stopped, and return its `rchar`.
fn stop_and_read_rchar(pid: u32) -> Option<u64> {
    // SAFETY: kill(2) on our own child's pid; no memory is shared.
    unsafe { libc::kill(pid as libc::pid_t, libc::SIGSTOP) };
    for _ in 0..200 {
        let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
        let state = stat.rsplit(')').next()?.split_whitespace().next()?;
        if state == "T" || state == "t" || state == "Z" {
            break;
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    read_rchar(pid)
}

/// Bytes the process has read so far (`rchar` of `/proc/PID/io`).
fn read_rchar(pid: u32) -> Option<u64> {
    let io = std::fs::read_to_string(format!("/proc/{pid}/io")).ok()?;
    io.lines()
        .find_map(|l| l.strip_prefix("rchar: "))
        .and_then(|n| n.trim().parse().ok())
}

#[test]
fn log_survives_sigkill_at_random_moments() {
    let tmp = tempfile::tempdir().unwrap();
    let rendered = tmp.path().join("rendered");
    common::synth_short_run(&rendered, 5);
    let startup = startup_bytes(tmp.path());
    // Stretch the run until an uninterrupted survey of it takes about FULL_SURVEY_S here.
    let quick = full_survey(&rendered, &tmp.path().join("rendered.jsonl"), startup);
    let mut repeat = (FULL_SURVEY_S / quick.processing_s())
        .ceil()
        .clamp(2.0, 64.0) as usize;
    let (run, full) = loop {
        let run = tmp.path().join(format!("run-x{repeat}"));
        stretched_run(&rendered, &run, repeat);
        let full = full_survey(
            &run,
            &tmp.path().join(format!("full-x{repeat}.jsonl")),
            startup,
        );
        // Unless kills come later than a second into the survey, losing everything would pass.
        if full.processing_s() >= MIN_FULL_SURVEY_S || repeat >= 64 {
            break (run, full);
        }
        repeat *= 2;
    };
    let progress = ReadProgress::of(&run, startup);
    eprintln!(
        "full survey of the run stretched x{repeat}: {} poses, first frame read after {:.2} s, done after {:.2} s ({:.0} poses/s)",
        full.poses,
        full.first_frame_s,
        full.end_s,
        full.rate()
    );
    assert!(
        full.processing_s() >= MIN_FULL_SURVEY_S,
        "the survey is too quick for this test even stretched x{repeat}"
    );

    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
    // Each kill comes when the survey has read a random number of frames, from none (still
    // starting) to a few past the end (it has finished): a random moment of its progress,
    // whatever else the machine is doing.
    let total = full.poses;
    let mut targets: Vec<usize> = (0..KILLS)
        .map(|_| rng.gen_range(0..total + total / 20))
        .collect();
    // And one the moment it starts, before there is a log.
    targets[0] = 0;
    let started = Instant::now();
    // Kills run a few at a time: the loss is measured against what each survey had read,
    // so sharing the CPU slows the surveys but does not skew the measure.
    let mut outcomes: Vec<(usize, Result<Kill, String>)> = std::thread::scope(|s| {
        let workers: Vec<_> = (0..KILL_THREADS)
            .map(|t| {
                let (run, tmp, full, progress, targets) =
                    (&run, tmp.path(), &full, &progress, &targets);
                s.spawn(move || {
                    (t..KILLS)
                        .step_by(KILL_THREADS)
                        .map(|i| {
                            (
                                i,
                                kill_once(
                                    run,
                                    &tmp.join(format!("killed-{i}.jsonl")),
                                    targets[i],
                                    full,
                                    progress,
                                ),
                            )
                        })
                        .collect::<Vec<_>>()
                })
            })
            .collect();
        workers
            .into_iter()
            .flat_map(|w| w.join().unwrap())
            .collect()
    });
    outcomes.sort_by_key(|(i, _)| *i);

    let mut problems = Vec::new();
    let mut worst_loss_s: f64 = 0.0;
    let mut late_kills = 0;
    for (i, outcome) in outcomes {
        let target = targets[i];
        match outcome {
            Err(e) => problems.push(format!("kill {i} at frame {target}: {e}")),
            Ok(Kill::EndedFirst) => {
                eprintln!("kill {i:2} at frame {target:4}: the survey had ended")
            }
            Ok(Kill::Killed {
                read,
                kept,
                after_s,
            }) => {
                let loss_s = read.saturating_sub(kept) as f64 / full.rate();
                worst_loss_s = worst_loss_s.max(loss_s);
                if read as f64 > MAX_LOSS_S * full.rate() {
                    late_kills += 1;
                }
                eprintln!(
                    "kill {i:2} at frame {target:4} after {after_s:.3} s: {read:4} frames read, {kept:4} poses kept, loss {loss_s:.2} s"
                );
                if loss_s > MAX_LOSS_S {
                    problems.push(format!(
                        "kill {i} after {after_s:.3} s: {read} frames read but {kept} poses kept: lost {loss_s:.2} s > {MAX_LOSS_S} s"
                    ));
                }
            }
        }
    }
    eprintln!(
        "{KILLS} kills in {:.1} s ({late_kills} more than {MAX_LOSS_S} s into the frames), worst loss {worst_loss_s:.2} s",
        started.elapsed().as_secs_f64()
    );
    assert!(problems.is_empty(), "\n{}", problems.join("\n"));
    assert!(
        late_kills >= KILLS / 5,
        "only {late_kills} kills came late enough to catch a lost second"
    );
}

enum Kill {
    /// The survey finished before the kill (and its log was complete).
    EndedFirst,
    /// Killed `after_s` from its start with `read` frames read and `kept` pose lines logged.
    Killed {
        read: usize,
        kept: usize,
        after_s: f64,
    },
}

/// Start a survey, SIGKILL it once it has read `target` frames, and check the log it left.
fn kill_once(
    run: &Path,
    log: &Path,
    target: usize,
    full: &FullRun,
    progress: &ReadProgress,
) -> Result<Kill, String> {
    let started = Instant::now();
    let mut child = spawn_survey(run, log);
    let pid = child.id();
    let rchar = loop {
        if child.try_wait().unwrap().is_some() {
            break None;
        }
        let read = read_rchar(pid).map_or(0, |r| progress.frames_read(r));
        if read >= target || started.elapsed() > Duration::from_secs(20) {
            break stop_and_read_rchar(pid);
        }
        std::thread::sleep(Duration::from_millis(2));
    };
    let after_s = started.elapsed().as_secs_f64();
    child.kill().unwrap(); // SIGKILL on Unix
    let status = child.wait().unwrap();
    let kept = check_killed_log(log, full)?;
    if status.code().is_some() {
        // It ended on its own before the kill: then the log must be complete.
        if !status.success() || kept != full.poses {
            return Err(format!(
                "survey ended by itself ({status}) with {kept} of {} poses",
                full.poses
            ));
        }
        return Ok(Kill::EndedFirst);
    }
    let rchar = rchar.ok_or("could not read /proc/PID/io")?;
    Ok(Kill::Killed {
        read: progress.frames_read(rchar),
        kept,
        after_s,
    })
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
