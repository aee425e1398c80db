//! `pipescout relocalize --log LOG --out LOG2`: re-estimate a finished survey with all its
//! evidence. The log's pose lines carry what perception told the estimator at each frame
//! (`seen`), so the forward filter is re-run from the log alone — and checked against the
//! logged chainages, so a log made with another profile or estimator is refused — then
//! smoothed backwards (FFBSm, `estimate::smooth`). Poses get the smoothed chainage and σ;
//! joints, manholes and defects move with the pose of their frame. LOG2 is a new survey log
//! (never overwritten) with a `smoothed` line after the header saying so.

use crate::estimate::map::PipeMap;
use crate::estimate::{round3, smooth, Estimator};
use crate::profile::Profile;
use crate::survey::observation_of;
use crate::surveylog::{read_log, Record, SurveyLogWriter};
use anyhow::{bail, Context, Result};
use std::collections::HashMap;
use std::path::Path;

/// What relocalizing changed.
#[derive(Debug, Clone, PartialEq)]
pub struct RelocalizeReport {
    pub frames: u64,
    pub mean_shift_m: f64,
    pub max_shift_m: f64,
}

/// A logged chainage this far from the re-run filter's means the log was made otherwise.
const REPLAY_TOLERANCE_M: f64 = 0.002;

/// Re-run and smooth the estimation of `log` under `profile`; write the result to `out`.
pub fn relocalize(profile: &Profile, log: &Path, out: &Path) -> Result<RelocalizeReport> {
    let contents = read_log(log)?;
    let records = contents.records;
    // A survey that took the camera size from its frames says so in its header.
    let adopted = records.iter().find_map(|r| match r {
        Record::Header {
            frame_size: Some([w, h]),
            ..
        } => profile.adopting_frame_size((*w, *h)),
        _ => None,
    });
    let profile = adopted.as_ref().unwrap_or(profile);
    let mut est = Estimator::new(profile);
    est.keep_history();
    let mut frames = Vec::new();
    for r in &records {
        let Record::Pose {
            frame,
            t_s,
            chainage_m,
            odometry_m,
            seen,
            ..
        } = r
        else {
            continue;
        };
        let Some(seen) = seen else {
            bail!(
                "{}: the pose of frame {frame} does not say what was seen (`seen`); the log \
                 was written by an older pipescout and cannot be relocalized",
                log.display()
            );
        };
        let (e, _) = est.update(&observation_of(*frame, *t_s, *odometry_m, seen));
        if (round3(e.chainage_m) - chainage_m).abs() > REPLAY_TOLERANCE_M {
            bail!(
                "{}: frame {frame} was logged at {chainage_m:.3} m but re-estimates at \
                 {:.3} m: the log was made with another profile or estimator than {}",
                log.display(),
                e.chainage_m,
                profile.pipe.name
            );
        }
        frames.push((*frame, *chainage_m));
    }
    if frames.is_empty() {
        bail!("{}: no pose lines to relocalize", log.display());
    }
    let smoothed = smooth::smooth(&est.take_history());
    let map = PipeMap::from_profile(profile);
    let shift: HashMap<u64, (f64, f64)> = frames
        .iter()
        .zip(&smoothed)
        .map(|((f, old), s)| (*f, (s.chainage_m - old, s.sigma_m)))
        .collect();
    let shifts: Vec<f64> = shift.values().map(|s| s.0.abs()).collect();
    let report = RelocalizeReport {
        frames: frames.len() as u64,
        mean_shift_m: shifts.iter().sum::<f64>() / shifts.len() as f64,
        max_shift_m: shifts.iter().copied().fold(0.0, f64::max),
    };
    let mut w = SurveyLogWriter::create(out).with_context(|| format!("{}", out.display()))?;
    for r in &records {
        w.write_unsynced(&moved(r, &shift, &map))?;
        if matches!(r, Record::Header { .. }) {
            w.write_unsynced(&Record::Smoothed {
                from_log: log.display().to_string(),
                method: "ffbsm".into(),
                frames: report.frames,
                mean_shift_m: round3(report.mean_shift_m),
                max_shift_m: round3(report.max_shift_m),
            })?;
        }
    }
    w.sync()?;
    Ok(report)
}

/// A record with its chainage moved by the smoothing at its frame.
fn moved(r: &Record, shift: &HashMap<u64, (f64, f64)>, map: &PipeMap) -> Record {
    let mut r = r.clone();
    let frame_of = |f: &u64| shift.get(f).copied();
    match &mut r {
        Record::Pose {
            frame,
            chainage_m,
            sigma_m,
            segment,
            from_upstream_m,
            ..
        } => {
            if let Some((d, sd)) = frame_of(frame) {
                *chainage_m = round3(*chainage_m + d);
                *sigma_m = Some(round3(sd));
                if let Some(s) = map.segment_index(*chainage_m).map(|i| &map.segments[i]) {
                    *segment = Some(format!("{}-{}", s.upstream, s.downstream));
                    *from_upstream_m = Some(round3(*chainage_m - s.start_m));
                }
            }
        }
        Record::Joint {
            frame, chainage_m, ..
        }
        | Record::Manhole {
            frame, chainage_m, ..
        }
        | Record::Defect {
            frame, chainage_m, ..
        } => {
            if let Some((d, _)) = frame_of(frame) {
                *chainage_m = round3(*chainage_m + d);
            }
        }
        _ => {}
    }
    r
}
