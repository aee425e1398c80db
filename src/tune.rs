//! `pipescout tune`: the paper's grid search took days because it re-ran the whole pipeline
//! per candidate. Here each run is perceived once with permissive thresholds and the
//! per-frame observations are cached; every candidate (ring coherence, Algorithm 2's n_w,
//! ζ, κ, the manhole window and lead) then replays only windowing and estimation, which is
//! microseconds a frame. The best candidate on the training runs is checked on a held-out
//! run and written as the profile's detection section.

use crate::eval::{evaluate_records, true_joints, EvalReport};
use crate::perception::model::Model;
use crate::perception::{FramePerception, Perceiver};
use crate::profile::{DetectorKind, Profile};
use crate::source::{read_truth, FrameSource, RunDirSource, TruthRow};
use crate::survey::{header, Pipeline};
use anyhow::Result;
use std::path::PathBuf;
use std::time::Instant;

struct CachedRun {
    name: String,
    frames: Vec<(u64, f64, Option<f64>, FramePerception)>,
    truth: Vec<TruthRow>,
    joints: Vec<f64>,
}

#[derive(Debug, Clone)]
pub struct Candidate {
    pub min_coherence: f64,
    pub n_w: u32,
    pub zeta: u32,
    pub kappa: u32,
    pub lead_m: f64,
}

pub struct TuneReport {
    pub profile: Profile,
    pub best: Candidate,
    pub train_score: f64,
    pub candidates: usize,
    pub cache_seconds: f64,
    pub search_seconds: f64,
    pub validation: Vec<(String, EvalReport)>,
    pub training: Vec<(String, EvalReport)>,
}

fn cache_run(profile: &Profile, model: Option<&Model>, run: &std::path::Path) -> Result<CachedRun> {
    let mut permissive = profile.clone();
    permissive.detection.ring.min_coherence = 0.0;
    let mut perceiver = Perceiver::new(&permissive, model, DetectorKind::Ring)?;
    let mut src = RunDirSource::open(run)?;
    let mut frames = Vec::new();
    while let Some(f) = src.next_frame() {
        let f = f?;
        let p = match &f.image {
            Some(img) => perceiver.perceive(img)?,
            None => FramePerception::default(),
        };
        frames.push((f.index, f.t_s, f.odometry_m, p));
    }
    Ok(CachedRun {
        name: run.display().to_string(),
        frames,
        truth: read_truth(&run.join("truth.csv"))?,
        joints: true_joints(run, profile)?,
    })
}

fn apply(profile: &Profile, c: &Candidate) -> Profile {
    let mut p = profile.clone();
    p.detection.ring.min_coherence = c.min_coherence;
    p.detection.window.n_w = c.n_w;
    p.detection.window.zeta = c.zeta;
    p.detection.window.kappa = c.kappa;
    p.detection.manhole.lead_m = c.lead_m;
    p
}

fn replay(profile: &Profile, run: &CachedRun) -> Result<EvalReport> {
    // Perception is cached; only windowing and estimation run, so no model is needed here.
    let mut pipeline = Pipeline::new(profile, None, DetectorKind::Hough)?;
    let perceiver_geometry = crate::perception::Geometry::for_profile(profile);
    let half_h = perceiver_geometry.height as f64 / 2.0;
    let band = profile.detection.ring.band_frac;
    let band_px = (band[0] * half_h, band[1] * half_h);
    let mut records = vec![header(profile, &run.name, DetectorKind::Ring, None)];
    for (frame, t, odo, p) in &run.frames {
        let mut p = p.clone();
        p.apply_rings(
            &perceiver_geometry,
            band_px,
            profile.detection.ring.min_coherence,
        );
        let out = pipeline.process_perception(*frame, *t, *odo, p, Vec::new());
        records.extend(out.records);
    }
    evaluate_records(profile, &run.truth, &run.joints, &records)
}

/// Lower is better: localization error in joint spacings plus missed/false joints.
fn score(r: &EvalReport) -> f64 {
    r.mae_over_l + (1.0 - r.f1) + (r.manholes_missed.len() + r.manholes_spurious) as f64 * 0.5
}

pub fn tune(
    profile: &Profile,
    model: Option<&Model>,
    runs: &[PathBuf],
    validate: &[PathBuf],
) -> Result<TuneReport> {
    let t0 = Instant::now();
    let cached: Vec<CachedRun> = runs
        .iter()
        .map(|r| cache_run(profile, model, r))
        .collect::<Result<_>>()?;
    let held: Vec<CachedRun> = validate
        .iter()
        .map(|r| cache_run(profile, model, r))
        .collect::<Result<_>>()?;
    let cache_seconds = t0.elapsed().as_secs_f64();
    let t1 = Instant::now();
    let mut best: Option<(f64, Candidate)> = None;
    let mut n = 0;
    for &min_coherence in &[0.25, 0.35, 0.45, 0.55, 0.7] {
        for &n_w in &[4u32, 6, 8] {
            for zeta in 1..n_w.min(5) {
                for kappa in 0..zeta.min(2) {
                    for &lead_m in &[0.3, 0.7, 1.1, 1.5] {
                        let c = Candidate {
                            min_coherence,
                            n_w,
                            zeta,
                            kappa,
                            lead_m,
                        };
                        let p = apply(profile, &c);
                        let mut total = 0.0;
                        for run in &cached {
                            total += replay(&p, run).map_or(f64::INFINITY, |r| score(&r));
                        }
                        n += 1;
                        if best.as_ref().is_none_or(|b| total < b.0) {
                            best = Some((total, c));
                        }
                    }
                }
            }
        }
    }
    let (train_score, best) = best.ok_or_else(|| anyhow::anyhow!("no candidate evaluated"))?;
    let search_seconds = t1.elapsed().as_secs_f64();
    let tuned = apply(profile, &best);
    let training = cached
        .iter()
        .map(|r| Ok((r.name.clone(), replay(&tuned, r)?)))
        .collect::<Result<_>>()?;
    let validation = held
        .iter()
        .map(|r| Ok((r.name.clone(), replay(&tuned, r)?)))
        .collect::<Result<_>>()?;
    Ok(TuneReport {
        profile: tuned,
        best,
        train_score: train_score / cached.len().max(1) as f64,
        candidates: n,
        cache_seconds,
        search_seconds,
        validation,
        training,
    })
}
