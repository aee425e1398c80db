//! The recorded-run directory of CONTRACT section 1: `frames/`, `run.csv`, and the optional
//! `labels.csv` and `truth.csv` (truth is for `eval` only; the survey never opens it).

use super::{decode_image, decode_image_as, Frame, FrameSource, SourceError};
use serde::Deserialize;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct RunRow {
    pub frame: u64,
    pub t_s: f64,
    pub odometry_m: Option<f64>,
}

#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct LabelRow {
    pub frame: u64,
    pub joint: u8,
    pub manhole: u8,
}

#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct TruthRow {
    pub frame: u64,
    pub chainage_m: f64,
}

/// Labels by frame index.
#[derive(Debug, Clone, Default)]
pub struct Labels {
    pub joint: Vec<bool>,
    pub manhole: Vec<bool>,
}

fn csv_err(path: &Path, line: u64, message: impl Into<String>) -> SourceError {
    SourceError::Csv {
        path: path.display().to_string(),
        line,
        message: message.into(),
    }
}

/// Read a CSV with a fixed leading header into rows, checking that `frame` counts 0, 1, 2...
fn read_csv<T: for<'de> Deserialize<'de>>(
    path: &Path,
    expected_header: &[&str],
    frame_of: impl Fn(&T) -> u64,
) -> Result<Vec<T>, SourceError> {
    let bytes = std::fs::read(path).map_err(|e| SourceError::Run {
        path: path.display().to_string(),
        message: format!("cannot read: {e}"),
    })?;
    if bytes.is_empty() {
        return Err(csv_err(
            path,
            1,
            format!(
                "empty file; expected header `{}`",
                expected_header.join(",")
            ),
        ));
    }
    let mut rdr = csv::ReaderBuilder::new()
        .trim(csv::Trim::All)
        .from_reader(bytes.as_slice());
    let header = rdr
        .headers()
        .map_err(|e| csv_err(path, 1, format!("unreadable header: {e}")))?
        .clone();
    let got: Vec<&str> = header.iter().collect();
    if got.len() < expected_header.len() || got[..expected_header.len()] != *expected_header {
        return Err(csv_err(
            path,
            1,
            format!(
                "header must start `{}`, found `{}`",
                expected_header.join(","),
                got.join(",")
            ),
        ));
    }
    let mut rows = Vec::new();
    for (i, rec) in rdr.records().enumerate() {
        let line = i as u64 + 2;
        let rec = rec.map_err(|e| csv_err(path, line, e.to_string()))?;
        let row: T = rec.deserialize(Some(&header)).map_err(|e| {
            // Name the column and quote the text: "t_s: cannot read "abc": invalid float literal".
            let named = match e.kind() {
                csv::ErrorKind::Deserialize { err, .. } => err.field().and_then(|f| {
                    let f = f as usize;
                    Some(format!(
                        "{}: cannot read {:?}: {}",
                        header.get(f)?,
                        rec.get(f)?,
                        err.kind()
                    ))
                }),
                _ => None,
            };
            csv_err(path, line, named.unwrap_or_else(|| e.to_string()))
        })?;
        let f = frame_of(&row);
        if f != i as u64 {
            return Err(csv_err(
                path,
                line,
                format!("frame must be {i} (rows in order, one per image), found {f}"),
            ));
        }
        rows.push(row);
    }
    Ok(rows)
}

/// run.csv: `frame,t_s,odometry_m`, times monotonic, odometry finite or empty.
pub fn read_run_csv(path: &Path) -> Result<Vec<RunRow>, SourceError> {
    let rows: Vec<RunRow> = read_csv(path, &["frame", "t_s", "odometry_m"], |r: &RunRow| r.frame)?;
    let mut last_t = f64::NEG_INFINITY;
    for (i, r) in rows.iter().enumerate() {
        let line = i as u64 + 2;
        if !r.t_s.is_finite() || r.t_s < 0.0 {
            return Err(csv_err(
                path,
                line,
                format!("t_s must be a finite, non-negative time, found {}", r.t_s),
            ));
        }
        if r.t_s < last_t {
            return Err(csv_err(
                path,
                line,
                format!("t_s goes backwards ({} after {last_t})", r.t_s),
            ));
        }
        last_t = r.t_s;
        if let Some(o) = r.odometry_m {
            if !o.is_finite() || o.abs() > 1.0e6 {
                return Err(csv_err(
                    path,
                    line,
                    format!("odometry_m must be a finite distance, found {o}"),
                ));
            }
        }
    }
    Ok(rows)
}

pub fn read_labels(path: &Path) -> Result<Labels, SourceError> {
    let rows: Vec<LabelRow> =
        read_csv(path, &["frame", "joint", "manhole"], |r: &LabelRow| r.frame)?;
    let mut labels = Labels::default();
    for (i, r) in rows.iter().enumerate() {
        if r.joint > 1 || r.manhole > 1 {
            return Err(csv_err(
                path,
                i as u64 + 2,
                "joint and manhole must be 0 or 1",
            ));
        }
        labels.joint.push(r.joint == 1);
        labels.manhole.push(r.manhole == 1);
    }
    Ok(labels)
}

pub fn read_truth(path: &Path) -> Result<Vec<TruthRow>, SourceError> {
    let rows: Vec<TruthRow> = read_csv(path, &["frame", "chainage_m"], |r: &TruthRow| r.frame)?;
    for (i, r) in rows.iter().enumerate() {
        if !r.chainage_m.is_finite() {
            return Err(csv_err(path, i as u64 + 2, "chainage_m must be finite"));
        }
    }
    Ok(rows)
}

/// The sorted image names of `frames/` (names only; images are read one at a time).
pub fn list_frames(dir: &Path) -> Result<Vec<PathBuf>, SourceError> {
    let frames_dir = dir.join("frames");
    let rd = std::fs::read_dir(&frames_dir).map_err(|e| SourceError::Run {
        path: frames_dir.display().to_string(),
        message: format!("cannot list frames: {e}"),
    })?;
    let mut names: Vec<PathBuf> = rd
        .filter_map(|e| e.ok())
        .map(|e| e.path())
        .filter(|p| {
            p.extension()
                .and_then(|x| x.to_str())
                .is_some_and(|x| matches!(x.to_ascii_lowercase().as_str(), "png" | "jpg" | "jpeg"))
        })
        .collect();
    names.sort();
    Ok(names)
}

pub struct RunDirSource {
    dir: PathBuf,
    rows: std::vec::IntoIter<RunRow>,
    images: Vec<PathBuf>,
    total: u64,
    times: ReadDecodeTimes,
    /// How frames are decoded (`imdecode` flag): colour, or grey (reduced when that still
    /// holds the working width) when asked.
    decode_flag: i32,
}

/// A recorded run's time so far: reading the image files, decoding them.
#[derive(Debug, Clone, Copy, Default)]
pub struct ReadDecodeTimes {
    pub read: Duration,
    pub decode: Duration,
}

impl RunDirSource {
    pub fn open(dir: &Path) -> Result<RunDirSource, SourceError> {
        let rows = read_run_csv(&dir.join("run.csv"))?;
        let images = list_frames(dir)?;
        if images.len() != rows.len() {
            return Err(SourceError::Run {
                path: dir.display().to_string(),
                message: format!(
                    "run.csv has {} rows but frames/ holds {} images; each row needs its image",
                    rows.len(),
                    images.len()
                ),
            });
        }
        let total = rows.len() as u64;
        Ok(RunDirSource {
            dir: dir.to_path_buf(),
            rows: rows.into_iter(),
            images,
            total,
            times: ReadDecodeTimes::default(),
            decode_flag: opencv::imgcodecs::IMREAD_COLOR,
        })
    }

    /// Time spent reading and decoding frames so far.
    pub fn times(&self) -> ReadDecodeTimes {
        self.times
    }
}

impl FrameSource for RunDirSource {
    fn frame_size(&self) -> Option<(u32, u32)> {
        // The first image's size (decoded once; a run's frames share one size).
        let first = self.images.first()?;
        let bytes = std::fs::read(first).ok()?;
        let img = decode_image(&bytes).ok()?;
        use opencv::prelude::*;
        Some((img.cols() as u32, img.rows() as u32))
    }

    fn next_frame(&mut self) -> Option<Result<Frame, SourceError>> {
        let row = self.rows.next()?;
        let path = &self.images[row.frame as usize];
        let ext: &'static str = if path
            .extension()
            .and_then(|x| x.to_str())
            .is_some_and(|x| x.eq_ignore_ascii_case("png"))
        {
            "png"
        } else {
            "jpg"
        };
        let started = Instant::now();
        let read = std::fs::read(path);
        let read_done = Instant::now();
        self.times.read += read_done - started;
        let (image, encoded, problem) = match read {
            Ok(bytes) => {
                let decoded = decode_image_as(&bytes, self.decode_flag);
                self.times.decode += read_done.elapsed();
                match decoded {
                    Ok(m) => (Some(m), Some((bytes, ext)), None),
                    Err(e) => (
                        None,
                        Some((bytes, ext)),
                        Some(format!("{}: {e}", path.display())),
                    ),
                }
            }
            Err(e) => (
                None,
                None,
                Some(format!("{}: cannot read: {e}", path.display())),
            ),
        };
        if let Some(p) = &problem {
            tracing::warn!(frame = row.frame, "skipping frame image: {p}");
        }
        Some(Ok(Frame {
            index: row.frame,
            t_s: row.t_s,
            odometry_m: row.odometry_m,
            image,
            encoded,
            problem,
        }))
    }

    fn len_hint(&self) -> Option<u64> {
        Some(self.total)
    }

    fn want_grey_at_least(&mut self, width: u32) {
        if let Some((w, _)) = self.frame_size() {
            self.decode_flag = super::grey_decode_flag(w, width);
        }
    }

    fn describe(&self) -> String {
        self.dir.display().to_string()
    }
}
