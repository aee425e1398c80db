//! `pipescout survey --headless --source A --source B ... --log-dir DIR`: many recorded runs
//! or videos surveyed at once, one log per run (`DIR/<run name>.jsonl`), on a pool of
//! `--jobs` workers (default: every core). Each survey stays single-threaded inside (OpenCV
//! set to one thread), so N workers use N cores without fighting over them. A run that
//! fails (a bad run.csv, a log that already exists, a panic) is reported by name; the other
//! runs go on and keep their logs.

use super::survey::{SurveyArgs, SURVEY_COMPLETE};
use super::DefectModel;
use crate::profile::{DetectorKind, Profile};
use crate::survey::SurveySummary;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;
use std::time::Instant;

/// What a batch surveys, and how.
pub struct BatchArgs<'a> {
    pub profile: &'a Profile,
    pub model: Option<&'a Path>,
    pub detector: Option<DetectorKind>,
    pub sources: &'a [String],
    pub log_dir: &'a Path,
    /// Worker threads; 0 means one per available core.
    pub jobs: usize,
    pub defects: DefectModel,
}

/// One run's outcome.
pub struct RunOutcome {
    pub source: String,
    pub log: PathBuf,
    /// The summary, or what went wrong (with its causes).
    pub result: Result<SurveySummary, String>,
}

/// A finished batch: every run's outcome in the order given, and the batch's wall time.
pub struct BatchReport {
    pub runs: Vec<RunOutcome>,
    pub seconds: f64,
    pub jobs: usize,
}

impl BatchReport {
    pub fn failed(&self) -> impl Iterator<Item = &RunOutcome> {
        self.runs.iter().filter(|r| r.result.is_err())
    }

    pub fn frames(&self) -> u64 {
        self.runs
            .iter()
            .filter_map(|r| r.result.as_ref().ok())
            .map(|s| s.frames)
            .sum()
    }
}

/// The name a run's log is given: the run directory's or the video file's name.
pub fn run_name(source: &str) -> String {
    let p = Path::new(source.trim_end_matches('/'));
    let stem = if p.is_file() {
        p.file_stem()
    } else {
        p.file_name()
    };
    let name = stem.map(|s| s.to_string_lossy().into_owned());
    // `camera:0` and the like: keep the name, without what a file name must not hold.
    name.unwrap_or_else(|| source.to_string())
        .replace([':', '/', '\\'], "_")
}

/// Each source's log path, refusing two runs that would write the same log.
pub fn log_paths(sources: &[String], log_dir: &Path) -> anyhow::Result<Vec<PathBuf>> {
    let mut seen: std::collections::HashMap<String, &str> = Default::default();
    let mut out = Vec::with_capacity(sources.len());
    for s in sources {
        let name = run_name(s);
        if let Some(first) = seen.insert(name.clone(), s) {
            anyhow::bail!(
                "--source {first} and --source {s} would both log to {}: give the runs \
                 different names, or survey them separately with --log",
                log_dir.join(format!("{name}.jsonl")).display()
            );
        }
        out.push(log_dir.join(format!("{name}.jsonl")));
    }
    Ok(out)
}

/// Survey every source; `Err` only when the batch cannot start (names, the log directory).
pub fn run(args: &BatchArgs) -> anyhow::Result<BatchReport> {
    if let Some(s) = args.sources.iter().find(|s| s.starts_with("camera:")) {
        anyhow::bail!("--source {s}: a live camera cannot be surveyed in a batch; survey it alone");
    }
    let logs = log_paths(args.sources, args.log_dir)?;
    std::fs::create_dir_all(args.log_dir)
        .map_err(|e| anyhow::anyhow!("--log-dir {}: {e}", args.log_dir.display()))?;
    let jobs = match args.jobs {
        0 => std::thread::available_parallelism().map_or(1, |n| n.get()),
        n => n,
    }
    .min(args.sources.len())
    .max(1);
    // One OpenCV thread per survey: the workers are the parallelism.
    opencv::core::set_num_threads(1)?;
    let next = AtomicUsize::new(0);
    let results: Mutex<Vec<Option<RunOutcome>>> =
        Mutex::new((0..args.sources.len()).map(|_| None).collect());
    let started = Instant::now();
    std::thread::scope(|scope| {
        for _ in 0..jobs {
            scope.spawn(|| loop {
                let i = next.fetch_add(1, Ordering::Relaxed);
                let Some(source) = args.sources.get(i) else {
                    break;
                };
                let outcome = survey_one(args, source, &logs[i]);
                report_one(&outcome);
                results.lock().unwrap_or_else(|p| p.into_inner())[i] = Some(outcome);
            });
        }
    });
    let runs = results
        .into_inner()
        .unwrap_or_else(|p| p.into_inner())
        .into_iter()
        .flatten()
        .collect();
    Ok(BatchReport {
        runs,
        seconds: started.elapsed().as_secs_f64(),
        jobs,
    })
}

/// One run of the batch, a panic included as its failure (the other runs go on).
fn survey_one(args: &BatchArgs, source: &str, log: &Path) -> RunOutcome {
    let attempt = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        super::survey::run(SurveyArgs {
            profile: args.profile,
            model: args.model,
            detector: args.detector,
            source,
            log: Some(log.to_path_buf()),
            log_dir: args.log_dir.to_path_buf(),
            record: None,
            record_overlay: false,
            drive_m_s: None,
            inject: None,
            defects: args.defects.clone(),
            progress: false,
        })
    }));
    let result = match attempt {
        Ok(Ok((summary, _))) => Ok(summary),
        Ok(Err(e)) => Err(crate::error_line(&e)),
        Err(panic) => Err(format!("the survey panicked: {}", panic_text(&panic))),
    };
    RunOutcome {
        source: source.to_string(),
        log: log.to_path_buf(),
        result,
    }
}

fn panic_text(p: &Box<dyn std::any::Any + Send>) -> String {
    p.downcast_ref::<&str>()
        .map(|s| s.to_string())
        .or_else(|| p.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "(no message)".into())
}

/// A line on stderr as each run ends, named by its run.
fn report_one(o: &RunOutcome) {
    let name = run_name(&o.source);
    match &o.result {
        Ok(s) => eprintln!(
            "{name}: {SURVEY_COMPLETE}: {}; log {}",
            super::survey::summary_words(s),
            o.log.display()
        ),
        Err(e) => eprintln!("{name}: survey FAILED ({}): {e}", o.source),
    }
}

/// The batch's last lines: totals, and every failed run by name.
pub fn print_report(r: &BatchReport) {
    let failed: Vec<&RunOutcome> = r.failed().collect();
    eprintln!(
        "batch: {} runs on {} workers, {} frames in {:.1} s ({:.0} frames/s in all), {} failed",
        r.runs.len(),
        r.jobs,
        r.frames(),
        r.seconds,
        r.frames() as f64 / r.seconds.max(1e-9),
        failed.len()
    );
    for f in failed {
        eprintln!(
            "  failed: {} ({}): {}",
            run_name(&f.source),
            f.source,
            f.result.as_ref().err().map_or("", |e| e.as_str())
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn runs_are_named_by_their_directory_or_video() {
        assert_eq!(run_name("/data/pipe1/"), "pipe1");
        assert_eq!(run_name("runs/MH1-MH2"), "MH1-MH2");
        assert_eq!(run_name("camera:0"), "camera_0");
    }

    #[test]
    fn two_runs_of_one_name_are_refused_before_anything_starts() {
        let s = vec!["a/run".to_string(), "b/run".to_string()];
        let e = log_paths(&s, Path::new("logs")).unwrap_err().to_string();
        assert!(e.contains("a/run") && e.contains("b/run") && e.contains("logs/run.jsonl"));
    }
}
