//! `pipescout bench`: how fast the vision pipeline runs on one core.
//!
//! With `--run RUN` ([`run_recorded`]) it times what `survey --headless` does on that
//! recorded run — the same [`RunDirSource`] reading and decoding each file from disk, the
//! same [`run_headless`] session and pipeline, a log written and fsynced to a temporary file
//! — with the share of each stage from the timers the real path keeps, and beside it the
//! wall time of an actual `survey --headless` subprocess. Without it ([`run`]), per-stage
//! time per frame and whole-pipeline frames/s at the profile camera's size and at PAL CCTV
//! size (720×576), on frames the synthesiser renders and holds in memory (disk speed does not
//! count; decoding does), with a pipeline driven frame by frame outside any session.

use crate::perception::features::FeatureExtractor;
use crate::perception::model::Model;
use crate::perception::ring::RingDetector;
use crate::perception::{to_working_grey, Perceiver};
use crate::profile::{DetectorKind, Extractor, Profile};
use crate::source::{decode_image, Frame, FrameSource, RunDirSource};
use crate::survey::{run_headless, HeadlessOptions, Pipeline};
use crate::synth::{synthesize, SynthOptions};
use anyhow::{Context, Result};
use opencv::core::Mat;
use std::fmt::Write;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

fn scaled(profile: &Profile, width: u32, height: u32) -> Profile {
    let mut p = profile.clone();
    let s = width as f64 / p.camera.width as f64;
    p.camera.fx *= s;
    p.camera.fy *= s;
    p.camera.cx = width as f64 / 2.0;
    p.camera.cy = height as f64 / 2.0;
    p.camera.width = width;
    p.camera.height = height;
    p
}

fn per_frame_ms<T>(frames: &[T], mut f: impl FnMut(&T) -> Result<()>) -> Result<f64> {
    // One warm-up pass, then the timed pass.
    for x in frames.iter().take(3) {
        f(x)?;
    }
    let t = Instant::now();
    for x in frames {
        f(x)?;
    }
    Ok(t.elapsed().as_secs_f64() * 1000.0 / frames.len().max(1) as f64)
}

pub fn run(profile: &Profile, models: &[Model], frames_per_size: usize) -> Result<String> {
    opencv::core::set_num_threads(1)?;
    let mut report = String::new();
    let _ = writeln!(report, "one core (OpenCV threads = 1), {frames_per_size} synthetic frames per size, times per frame\n");
    let _ = writeln!(
        report,
        "| size | stage | ms/frame | frames/s |\n|---|---|---|---|"
    );
    for (w, h) in [(profile.camera.width, profile.camera.height), (720, 576)] {
        let p = scaled(profile, w, h);
        let sample = Sample::render(&p, frames_per_size)?;
        let size = format!("{w}×{h}");
        stage_rows(&mut report, &size, &p, &sample)?;
        whole_rows(&mut report, &size, &p, models, &sample)?;
    }
    Ok(report)
}

/// Frames of a synthetic 30 m run at one size, as files and decoded.
struct Sample {
    jpegs: Vec<Vec<u8>>,
    decoded: Vec<Mat>,
}

impl Sample {
    fn render(p: &Profile, frames_per_size: usize) -> Result<Sample> {
        let dir = tempfile_dir()?;
        let opts = SynthOptions {
            seed: 5,
            max_length_m: Some(30.0),
            ..SynthOptions::default()
        };
        synthesize(p, &dir, &opts)?;
        let mut jpegs = Vec::new();
        let mut names: Vec<_> = std::fs::read_dir(dir.join("frames"))?
            .filter_map(|e| e.ok())
            .map(|e| e.path())
            .collect();
        names.sort();
        for (i, n) in names.iter().enumerate() {
            // Spread the sample along the run so joints, chambers and plain pipe all count.
            if i % (names.len() / frames_per_size).max(1) == 0 && jpegs.len() < frames_per_size {
                jpegs.push(std::fs::read(n)?);
            }
        }
        let _ = std::fs::remove_dir_all(&dir);
        let decoded: Vec<Mat> = jpegs
            .iter()
            .map(|b| decode_image(b).map_err(anyhow::Error::msg))
            .collect::<Result<_>>()?;
        Ok(Sample { jpegs, decoded })
    }
}

/// One row per stage: decoding, grey + resize, ring and Hough detectors, each extractor.
fn stage_rows(report: &mut String, size: &str, p: &Profile, sample: &Sample) -> Result<()> {
    let (jpegs, decoded) = (&sample.jpegs, &sample.decoded);
    let g = crate::perception::Geometry::for_profile(p);
    let (gw, gh) = (g.width, g.height);
    row(
        report,
        size,
        "JPEG decode",
        per_frame_ms(jpegs, |b| {
            decode_image(b).map(|_| ()).map_err(anyhow::Error::msg)
        })?,
    );
    let (mut scratch, mut grey) = (Mat::default(), Mat::default());
    row(
        report,
        size,
        "grey + resize",
        per_frame_ms(decoded, |m| {
            Ok(to_working_grey(m, gw, gh, &mut scratch, &mut grey)?)
        })?,
    );
    let greys: Vec<Mat> = decoded
        .iter()
        .map(|m| {
            let (mut s, mut g) = (Mat::default(), Mat::default());
            to_working_grey(m, gw, gh, &mut s, &mut g).map(|_| g)
        })
        .collect::<opencv::Result<_>>()?;
    let half_h = gh as f64 / 2.0;
    let band = p.detection.ring.band_frac;
    let mut ring = RingDetector::new(&p.detection.ring);
    row(
        report,
        size,
        "ring detector (ours)",
        per_frame_ms(&greys, |g| {
            Ok(ring
                .detect_pair(
                    g,
                    band[0] * half_h * 0.5,
                    band[0] * half_h,
                    band[1] * half_h,
                )
                .map(|_| ())?)
        })?,
    );
    let mut hough = crate::perception::hough::HoughDetector::new(&p.detection.hough);
    row(
        report,
        size,
        "Hough circles (baseline)",
        per_frame_ms(&greys, |g| {
            Ok(hough
                .detect(g, band[0] * half_h, band[1] * half_h)
                .map(|_| ())?)
        })?,
    );
    for ext in [
        Extractor::Orb,
        Extractor::Akaze,
        Extractor::Sift,
        Extractor::Kaze,
    ] {
        let mut fe = FeatureExtractor::new(ext, p.detection.features.max_features)?;
        row(
            report,
            size,
            &format!("features: {}", ext.name()),
            per_frame_ms(&greys, |g| Ok(fe.extract(g, 0.12).map(|_| ())?))?,
        );
    }
    Ok(())
}

/// The whole pipeline, decode to log records: without a model, with each manhole model,
/// and the Hough baseline.
fn whole_rows(
    report: &mut String,
    size: &str,
    p: &Profile,
    models: &[Model],
    sample: &Sample,
) -> Result<()> {
    let (jpegs, decoded) = (&sample.jpegs, &sample.decoded);
    let frames: Vec<Frame> = decoded
        .iter()
        .zip(jpegs)
        .enumerate()
        .map(|(i, (m, b))| Frame {
            index: i as u64,
            t_s: i as f64 * 0.1,
            odometry_m: Some(i as f64 * 0.03),
            image: Some(m.clone()),
            encoded: Some((b.clone(), "jpg")),
            problem: None,
        })
        .collect();
    let whole =
        |report: &mut String, name: &str, det: DetectorKind, model: Option<&Model>| -> Result<()> {
            let mut pipe = Pipeline::new(p, model, det)?;
            let ms = per_frame_ms(&jpegs.iter().zip(&frames).collect::<Vec<_>>(), |(b, f)| {
                let img = decode_image(b).map_err(anyhow::Error::msg)?;
                let f = Frame {
                    index: f.index,
                    t_s: f.t_s,
                    odometry_m: f.odometry_m,
                    image: Some(img),
                    encoded: None,
                    problem: None,
                };
                pipe.process(&f)?;
                Ok(())
            })?;
            let _ = writeln!(
            report,
            "| {size} | **whole pipeline: {name}** (decode → log records) | {ms:.3} | **{:.0}** |",
            1000.0 / ms
        );
            Ok(())
        };
    whole(report, "ring, no model", DetectorKind::Ring, None)?;
    for m in models {
        model_rows(report, size, p, m, sample)?;
    }
    whole(report, "Hough baseline", DetectorKind::Hough, None)
}

/// The whole pipeline with one manhole model, and its perception alone.
fn model_rows(
    report: &mut String,
    size: &str,
    p: &Profile,
    m: &Model,
    sample: &Sample,
) -> Result<()> {
    let mut pm = p.clone();
    pm.detection.features.extractor = m.extractor;
    let mut pipe = Pipeline::new(&pm, Some(m), DetectorKind::Ring)?;
    let ms = per_frame_ms(&sample.jpegs, |b| {
        let img = decode_image(b).map_err(anyhow::Error::msg)?;
        pipe.process(&Frame {
            index: 0,
            t_s: 0.0,
            odometry_m: None,
            image: Some(img),
            encoded: None,
            problem: None,
        })?;
        Ok(())
    })?;
    let default = if m.extractor == crate::profile::Extractor::Orb {
        " (default)"
    } else {
        ""
    };
    let _ = writeln!(report, "| {size} | **whole pipeline: ring + {} BoW/SVM manholes{default}** | {ms:.3} | **{:.0}** |", m.extractor.name(), 1000.0 / ms);
    if m.manhole.is_some() {
        let mut perceiver = Perceiver::new(&pm, Some(m), DetectorKind::Ring)?;
        row(
            report,
            size,
            &format!("perception incl. {} features + BoW/SVM", m.extractor.name()),
            per_frame_ms(&sample.decoded, |d| {
                Ok(perceiver.perceive(d).map(|_| ())?)
            })?,
        );
    }
    Ok(())
}

fn row(report: &mut String, size: &str, stage: &str, ms: f64) {
    let _ = writeln!(
        report,
        "| {size} | {stage} | {ms:.3} | {:.0} |",
        1000.0 / ms
    );
}

fn tempfile_dir() -> Result<std::path::PathBuf> {
    let d = std::env::temp_dir().join(format!(
        "pipescout-bench-{}-{}",
        std::process::id(),
        Instant::now().elapsed().as_nanos()
    ));
    let _ = std::fs::remove_dir_all(&d);
    Ok(d)
}

/// What `bench --run` times.
pub struct RecordedBench<'a> {
    pub profile: &'a Profile,
    /// The profile's file, handed to the `survey --headless` subprocess (a temporary copy
    /// of `profile` is written when there is none).
    pub profile_path: Option<&'a Path>,
    pub model: Option<(&'a Model, &'a Path)>,
    pub detector: Option<DetectorKind>,
    pub run: &'a Path,
    /// The pipescout binary to run `survey --headless` with; `None` skips that comparison.
    pub survey_exe: Option<PathBuf>,
}

/// CPU seconds (user + system) of this process's threads, or of its finished children.
fn cpu_s(who: libc::c_int) -> f64 {
    // SAFETY: getrusage only writes the struct it is given; a zeroed rusage is valid.
    let mut u: libc::rusage = unsafe { std::mem::zeroed() };
    // SAFETY: as above; `who` is RUSAGE_SELF or RUSAGE_CHILDREN.
    if unsafe { libc::getrusage(who, &mut u) } != 0 {
        return f64::NAN;
    }
    let tv = |t: libc::timeval| t.tv_sec as f64 + t.tv_usec as f64 / 1e6;
    tv(u.ru_utime) + tv(u.ru_stime)
}

/// `bench --run`: the whole headless survey of a recorded run on one core, stage by stage,
/// and an actual `survey --headless` of the same run beside it. Returns the report (Markdown).
pub fn run_recorded(b: &RecordedBench) -> Result<String> {
    let default_threads = opencv::core::get_num_threads()?;
    let detector = b.detector.unwrap_or(b.profile.detection.detector);
    let mut profile = b.profile.clone();
    if let Some((m, _)) = b.model {
        profile.detection.features.extractor = m.extractor;
    }
    let tmp = TempDir::new()?;
    let mut report = recorded_header(b, &profile, detector)?;

    // The real command first (it also brings the run into the page cache for the bench).
    let survey = match &b.survey_exe {
        Some(exe) => Some(survey_subprocess(b, exe, detector, tmp.path())?),
        None => None,
    };

    opencv::core::set_num_threads(1)?;
    let timed = time_in_process(b, &profile, detector, tmp.path());
    opencv::core::set_num_threads(default_threads)?;
    let timed = timed?;
    command_rows(&mut report, &timed, survey.as_ref(), default_threads);
    recorded_stage_rows(&mut report, b, &profile, detector, &timed);
    Ok(report)
}

/// The report's first line: the run, its frame size and working size, detector and model.
fn recorded_header(b: &RecordedBench, profile: &Profile, detector: DetectorKind) -> Result<String> {
    let (w, h) = first_frame_size(b.run)?;
    let geometry = crate::perception::Geometry::for_profile(profile);
    let model_name = b.model.map(|(m, p)| {
        format!(
            "{} ({} features{})",
            p.display(),
            m.extractor.name(),
            if m.manhole.is_some() {
                ", BoW/SVM manholes"
            } else {
                ""
            }
        )
    });
    Ok(format!(
        "recorded run {}: frames {w}×{h}, worked at {}×{}; detector {}; model {}\n\n",
        b.run.display(),
        geometry.width,
        geometry.height,
        format!("{detector:?}").to_lowercase(),
        model_name
            .as_deref()
            .unwrap_or("none (no manhole recognition)")
    ))
}

/// What `run_headless` in this process took, with its stage timers.
struct InProcess {
    summary: crate::survey::SurveySummary,
    wall_s: f64,
    cpu_s: f64,
    writer: Duration,
    lines: u64,
    io: crate::source::ReadDecodeTimes,
}

/// The survey's own path on the recorded run: its source, session, pipeline and a log
/// written and fsynced to a temporary file.
fn time_in_process(
    b: &RecordedBench,
    profile: &Profile,
    detector: DetectorKind,
    tmp: &Path,
) -> Result<InProcess> {
    let mut source = RunDirSource::open(b.run)?;
    let log_path = tmp.join("bench.jsonl");
    let log =
        crate::surveylog::LogHandle::spawn(crate::surveylog::SurveyLogWriter::create(&log_path)?)?;
    let model_label = b.model.map(|(_, p)| p.display().to_string());
    let cpu0 = cpu_s(libc::RUSAGE_SELF);
    let wall = Instant::now();
    let summary = run_headless(
        profile,
        b.model.map(|(m, _)| m).zip(model_label.as_deref()),
        detector,
        &mut source,
        &log,
        HeadlessOptions::default(),
    )?;
    let wall_s = wall.elapsed().as_secs_f64();
    let cpu_s = cpu_s(libc::RUSAGE_SELF) - cpu0;
    Ok(InProcess {
        summary,
        wall_s,
        cpu_s,
        writer: log.writer_busy(),
        lines: log.lines_written(),
        io: source.times(),
    })
}

/// The table of commands: this process's run, and the `survey --headless` subprocess's.
fn command_rows(
    report: &mut String,
    timed: &InProcess,
    survey: Option<&SurveyTimes>,
    default_threads: i32,
) {
    let frames = timed.summary.frames;
    let _ = writeln!(
        report,
        "| command | threads | frames | wall s | frames/s | CPU s |\n|---|---|---|---|---|---|"
    );
    let _ = writeln!(
        report,
        "| `bench --run` (run_headless in this process) | survey thread, OpenCV 1, log writer | {frames} | {:.2} | **{:.0}** | {:.2} |",
        timed.wall_s,
        frames.max(1) as f64 / timed.wall_s.max(1e-9),
        timed.cpu_s
    );
    if let Some(s) = survey {
        let _ = writeln!(
            report,
            "| `survey --headless` (subprocess: process wall, start-up included) | survey thread, OpenCV {default_threads} (its default), log writer | {} | {:.2} | **{:.0}** | {:.2} |",
            s.frames,
            s.wall_s,
            s.frames as f64 / s.wall_s.max(1e-9),
            s.cpu_s
        );
        if let Some(own) = s.own_s {
            let _ = writeln!(
                report,
                "| `survey --headless` (its own figure: the session, as it prints it) | same | {} | {own:.2} | **{:.0}** | |",
                s.frames,
                s.frames as f64 / own.max(1e-9)
            );
        }
    }
}

/// The table of stages of the in-process run, from the timers the real path keeps.
fn recorded_stage_rows(
    report: &mut String,
    b: &RecordedBench,
    profile: &Profile,
    detector: DetectorKind,
    timed: &InProcess,
) {
    let n = timed.summary.frames.max(1) as f64;
    let _ = writeln!(
        report,
        "\nstages of `bench --run`, on the survey thread (the writer thread's time is beside it, not in the sum); {} log lines\n",
        timed.lines
    );
    let _ = writeln!(
        report,
        "| stage | ms/frame | share of wall |\n|---|---|---|"
    );
    let st = &timed.summary.stages;
    let p = &st.perception;
    let io = &timed.io;
    let joint_name = match detector {
        DetectorKind::Ring => "ring detector",
        DetectorKind::Hough => "Hough circles",
        DetectorKind::Keypoints => "keypoint joint detector",
    };
    let features_name = format!(
        "features: {}",
        b.model
            .map_or(profile.detection.features.extractor, |(m, _)| m.extractor)
            .name()
    );
    // Rows for the stages this pipeline runs (no features without a manhole model or the
    // keypoints detector); the source's csv row and frame assembly fall in "rest".
    let uses_features =
        detector == DetectorKind::Keypoints || b.model.is_some_and(|(m, _)| m.manhole.is_some());
    let uses_manhole = b.model.is_some_and(|(m, _)| m.manhole.is_some());
    let rows: Vec<(&str, Duration)> = [
        ("read frame file (disk / page cache)", io.read, true),
        ("decode (JPEG/PNG)", io.decode, true),
        ("grey + resize to working size", p.grey, true),
        (features_name.as_str(), p.features, uses_features),
        (joint_name, p.joint, true),
        (
            "manhole: nearest-word search + SVM",
            p.manhole,
            uses_manhole,
        ),
        ("windowing + estimator + records", st.estimator, true),
        ("log: queueing records to the writer", st.log_queue, true),
    ]
    .into_iter()
    .filter(|r| r.2)
    .map(|(n, d, _)| (n, d))
    .collect();
    let mut counted = Duration::ZERO;
    let total = Duration::from_secs_f64(timed.wall_s);
    for (name, d) in rows {
        counted += d;
        stage_row(report, name, d, n, total);
    }
    stage_row(
        report,
        "rest (csv row, session loop, header, summary, final fsync)",
        total.saturating_sub(counted),
        n,
        total,
    );
    let _ = writeln!(
        report,
        "| **whole survey** | **{:.3}** | 100 % |",
        timed.wall_s * 1000.0 / n
    );
    stage_row(
        report,
        "(log writer thread: serialise, write, fsync)",
        timed.writer,
        n,
        total,
    );
}

fn stage_row(report: &mut String, name: &str, d: Duration, frames: f64, total: Duration) {
    let _ = writeln!(
        report,
        "| {name} | {:.3} | {:.1} % |",
        d.as_secs_f64() * 1000.0 / frames,
        100.0 * d.as_secs_f64() / total.as_secs_f64().max(1e-9)
    );
}

/// The size of the run's first decodable frame.
fn first_frame_size(run: &Path) -> Result<(i32, i32)> {
    use opencv::prelude::*;
    let mut src = RunDirSource::open(run)?;
    while let Some(f) = src.next_frame() {
        if let Some(img) = f?.image {
            return Ok((img.cols(), img.rows()));
        }
    }
    anyhow::bail!("{}: no decodable frame", run.display())
}

/// What an actual `survey --headless` took.
struct SurveyTimes {
    /// Pose lines in its log.
    frames: u64,
    /// The process's wall time, start-up and model loading included.
    wall_s: f64,
    /// User + system CPU of the process, all threads.
    cpu_s: f64,
    /// The seconds its own summary line reports (the session only).
    own_s: Option<f64>,
}

/// Run `survey --headless` on the run.
fn survey_subprocess(
    b: &RecordedBench,
    exe: &Path,
    detector: DetectorKind,
    tmp: &Path,
) -> Result<SurveyTimes> {
    let profile_path = match b.profile_path {
        Some(p) => p.to_path_buf(),
        None => {
            let p = tmp.join("profile.toml");
            std::fs::write(&p, b.profile.to_toml_string())?;
            p
        }
    };
    let log = tmp.join("survey.jsonl");
    let mut cmd = std::process::Command::new(exe);
    cmd.arg("survey")
        .arg("--headless")
        .arg("--profile")
        .arg(&profile_path)
        .arg("--source")
        .arg(b.run)
        .arg("--log")
        .arg(&log)
        // What the in-process run times: localization, no defect detector.
        .arg("--no-defects")
        .arg("--detector")
        .arg(format!("{detector:?}").to_lowercase());
    if let Some((_, m)) = b.model {
        cmd.arg("--model").arg(m);
    }
    let cpu0 = cpu_s(libc::RUSAGE_CHILDREN);
    let wall = Instant::now();
    let out = cmd
        .output()
        .with_context(|| format!("bench: running {} survey --headless", exe.display()))?;
    let secs = wall.elapsed().as_secs_f64();
    let cpu = cpu_s(libc::RUSAGE_CHILDREN) - cpu0;
    if !out.status.success() {
        anyhow::bail!(
            "bench: survey --headless of {} failed: {}",
            b.run.display(),
            String::from_utf8_lossy(&out.stderr).trim()
        );
    }
    let contents = crate::surveylog::read_log(&log)?;
    let frames = contents
        .records
        .iter()
        .filter(|r| matches!(r, crate::surveylog::Record::Pose { .. }))
        .count() as u64;
    // "survey complete: N frames in 3.1 s (…)".
    let stderr = String::from_utf8_lossy(&out.stderr);
    let own_s = stderr
        .split_once(" frames in ")
        .and_then(|(_, rest)| rest.split_once(" s")?.0.trim().parse().ok());
    Ok(SurveyTimes {
        frames,
        wall_s: secs,
        cpu_s: cpu,
        own_s,
    })
}

/// A scratch directory for the logs, removed when dropped.
struct TempDir(PathBuf);

impl TempDir {
    fn new() -> Result<TempDir> {
        let d = tempfile_dir()?;
        std::fs::create_dir_all(&d)
            .with_context(|| format!("bench: cannot create {}", d.display()))?;
        Ok(TempDir(d))
    }

    fn path(&self) -> &Path {
        &self.0
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}
