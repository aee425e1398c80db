//! `pipescout tune`: the paper's grid search took days because it re-ran the whole pipeline
//! per candidate. Here each run is perceived once with permissive thresholds and the
//! per-frame observations are cached; every candidate (ring coherence, Algorithm 2's n_w,
//! ζ, κ) then replays only windowing and estimation, which is microseconds a frame. Where
//! the manhole classifier's window rises before a manhole is not searched but measured on
//! the runs' truth (its mean and spread are the estimator's rise likelihood), and so is how
//! a ring looks under each of its causes ([`looks`]). The best
//! candidate on the training runs is checked on a held-out run and written as the
//! profile's detection section.

pub mod looks;
pub mod odometry;

use crate::estimate::window::WindowedManholeDetector;
use crate::eval::{evaluate_records, true_joints, EvalReport};
use crate::perception::model::Model;
use crate::perception::{FramePerception, Perceiver};
use crate::profile::{DetectorKind, Profile};
use crate::source::{read_truth, FrameSource, RunDirSource, TruthRow};
use crate::survey::{header, Pipeline};
use anyhow::Result;
use std::collections::HashMap;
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
}

pub struct TuneReport {
    pub profile: Profile,
    pub best: Candidate,
    /// The manhole lead measured on the training runs (mean, spread, rises), when they had
    /// enough rises before manholes.
    pub lead: Option<MeasuredLead>,
    /// How rings looked on the training runs, per cause seen often enough.
    pub looks: HashMap<looks::LookCause, looks::MeasuredLook>,
    /// How the training runs' odometry erred (None: too few frames with odometry).
    pub odometry: Option<odometry::MeasuredOdometry>,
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
    p
}

/// Fewer rises before manholes than this teach no lead: the profile's stays.
const MIN_LEADS: usize = 3;

/// How far before the manholes the classifier's window rose on the training runs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MeasuredLead {
    pub mean_m: f64,
    pub sd_m: f64,
    pub rises: usize,
}

/// The leads (manhole − camera) of the rises that are the camera starting to look into a
/// chamber: per manhole, the last rise within `lead_max_m` before it with the camera still
/// in the pipe (not past `half_m` before the manhole). Earlier rises there were false alarms
/// the window dropped again; rises inside the chamber are the window flickering. `rises`
/// are true chainages, in the order they happened.
fn leads_before_manholes(
    rises: &[f64],
    manholes: &[f64],
    half_m: f64,
    lead_max_m: f64,
) -> Vec<f64> {
    manholes
        .iter()
        .filter_map(|m| {
            rises
                .iter()
                .rev()
                .find(|x| **x >= m - lead_max_m && **x < m - half_m)
                .map(|x| m - x)
        })
        .collect()
}

/// The lead's mean and spread over the cached runs (the classifier's score per frame through
/// the profile's window; the camera's chainage from the runs' truth), or None with fewer
/// than [`MIN_LEADS`] rises before manholes (no classifier, or no manhole reached).
fn measured_lead(profile: &Profile, runs: &[CachedRun]) -> Option<MeasuredLead> {
    let manholes: Vec<f64> = profile.manholes.iter().map(|m| m.chainage_m).collect();
    let mut leads = Vec::new();
    for run in runs {
        let truth: HashMap<u64, f64> = run.truth.iter().map(|t| (t.frame, t.chainage_m)).collect();
        let mut window = WindowedManholeDetector::new(&profile.detection.manhole);
        let mut rises = Vec::new();
        for (frame, _, _, p) in &run.frames {
            let (_, rise, _) = window.update_from_score(p.manhole_score);
            if let (true, Some(x)) = (rise, truth.get(frame)) {
                rises.push(*x);
            }
        }
        leads.extend(leads_before_manholes(
            &rises,
            &manholes,
            profile.estimator.chamber_half_m,
            profile.detection.manhole.lead_max_m,
        ));
    }
    if leads.len() < MIN_LEADS {
        return None;
    }
    let n = leads.len() as f64;
    let mean_m = leads.iter().sum::<f64>() / n;
    let var = leads.iter().map(|l| (l - mean_m).powi(2)).sum::<f64>() / (n - 1.0);
    // A handful of rises can agree by chance: never claim the lead to better than 0.1 m.
    // Centimetres: the profile is read by people.
    let cm = |v: f64| (v * 100.0).round() / 100.0;
    Some(MeasuredLead {
        mean_m: cm(mean_m),
        sd_m: cm(var.sqrt().max(0.1)),
        rises: leads.len(),
    })
}

/// The rings in the counting band on the cached runs (at the profile's coherence), each with
/// what the truth says it was and how it looked.
fn rings_by_cause(profile: &Profile, runs: &[CachedRun]) -> Vec<(looks::LookCause, f64)> {
    let (geometry, band_px) = working_band(profile);
    let manholes: Vec<f64> = profile.manholes.iter().map(|m| m.chainage_m).collect();
    let half = profile.estimator.chamber_half_m;
    let mut rings = Vec::new();
    for run in runs {
        let truth: HashMap<u64, f64> = run.truth.iter().map(|t| (t.frame, t.chainage_m)).collect();
        for (frame, _, _, p) in &run.frames {
            let mut p = p.clone();
            p.apply_rings(&geometry, band_px, profile.detection.ring.min_coherence);
            let (Some(x), Some(d), Some(inside), true) =
                (truth.get(frame), p.ring_distance_m, p.ring_inside, p.joint)
            else {
                continue;
            };
            if let Some(cause) = looks::ring_cause(x + d, *x, &run.joints, &manholes, half) {
                rings.push((cause, inside));
            }
        }
    }
    rings
}

/// The runs' odometry against their truth, frame by frame ([`odometry`]).
fn measured_odometry(runs: &[CachedRun]) -> Option<odometry::MeasuredOdometry> {
    let aligned: Vec<(Vec<Option<f64>>, Vec<f64>)> = runs
        .iter()
        .map(|run| {
            let truth: HashMap<u64, f64> =
                run.truth.iter().map(|t| (t.frame, t.chainage_m)).collect();
            run.frames
                .iter()
                .filter_map(|(frame, _, odo, _)| Some((*odo, *truth.get(frame)?)))
                .unzip()
        })
        .collect();
    let views: Vec<odometry::OdometryRun> = aligned
        .iter()
        .map(|(o, x)| odometry::OdometryRun {
            odometry_m: o,
            chainage_m: x,
        })
        .collect();
    odometry::measure(&views)
}

/// The working image's geometry and the counting band's radii in its pixels, as the
/// perceiver applies them to a frame's rings.
fn working_band(profile: &Profile) -> (crate::perception::Geometry, (f64, f64)) {
    let geometry = crate::perception::Geometry::for_profile(profile);
    let half_h = geometry.height as f64 / 2.0;
    let band = profile.detection.ring.band_frac;
    (geometry, (band[0] * half_h, band[1] * half_h))
}

fn replay(profile: &Profile, run: &CachedRun) -> Result<EvalReport> {
    // Perception is cached; only windowing and estimation run, so no model is needed here.
    let mut pipeline = Pipeline::new(profile, None, DetectorKind::Hough)?;
    let (perceiver_geometry, band_px) = working_band(profile);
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
    let lead = measured_lead(profile, &cached);
    let mut profile = profile.clone();
    if let Some(l) = lead {
        profile.detection.manhole.lead_m = l.mean_m;
        profile.detection.manhole.lead_sd_m = Some(l.sd_m);
        profile.detection.manhole.lead_max_m = profile.detection.manhole.lead_max_m.max(l.mean_m);
    }
    let looks = looks::measured_looks(&rings_by_cause(&profile, &cached));
    for (cause, l) in &looks {
        let key = match cause {
            looks::LookCause::IntoChamber => &mut profile.estimator.ring_look_into_chamber,
            looks::LookCause::Joint => &mut profile.estimator.ring_look_joint,
            looks::LookCause::FromChamber => &mut profile.estimator.ring_look_from_chamber,
        };
        *key = [l.mean, l.sd];
    }
    let odometry = measured_odometry(&cached);
    if let Some(m) = &odometry {
        // Within the ranges the profile's validation accepts (profile/schema.rs), so the
        // tuned profile loads: one short slip may count less than its floor.
        let est = &mut profile.estimator;
        est.odometry_noise_frac = m.noise_frac.clamp(0.0, 1.0);
        est.slips_per_m = m.slips_per_m.clamp(0.0, 10.0);
        if let Some(len) = m.slip_length_m {
            est.slip_length_m = len.clamp(0.01, 10.0);
        }
        if let Some(sd) = m.scale_sd {
            est.odometry_scale_sd = sd.clamp(0.0, 0.5);
        }
    }
    let profile = &profile;
    let t1 = Instant::now();
    let mut best: Option<(f64, Candidate)> = None;
    let mut n = 0;
    for &min_coherence in &[0.25, 0.35, 0.45, 0.55, 0.7] {
        for &n_w in &[4u32, 6, 8] {
            for zeta in 1..n_w.min(5) {
                for kappa in 0..zeta.min(2) {
                    let c = Candidate {
                        min_coherence,
                        n_w,
                        zeta,
                        kappa,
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
        lead,
        looks,
        odometry,
        train_score: train_score / cached.len().max(1) as f64,
        candidates: n,
        cache_seconds,
        search_seconds,
        validation,
        training,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A run driving from 0 to 41 m at 2 cm a frame past the demo pipe's manholes (0, 20,
    /// 40 m) whose classifier says "manhole" from `lead` before each to 0.6 m past it, and
    /// once, for three frames, at 10 m (too few for the window to rise).
    fn run_with_classifier(lead: f64) -> CachedRun {
        let (mut frames, mut truth) = (Vec::new(), Vec::new());
        for k in 0..2050u64 {
            let x = k as f64 * 0.02;
            let at_chamber = [0.0, 20.0, 40.0]
                .iter()
                .any(|m| x > m - lead && x < m + 0.6);
            let blip = (10.0..10.06).contains(&x);
            let p = FramePerception {
                manhole_score: Some(if at_chamber || blip { 1.0 } else { -1.0 }),
                ..FramePerception::default()
            };
            frames.push((k, k as f64 * 0.1, None, p));
            truth.push(TruthRow {
                frame: k,
                chainage_m: x,
            });
        }
        CachedRun {
            name: format!("lead {lead}"),
            frames,
            truth,
            joints: Vec::new(),
        }
    }

    #[test]
    fn the_lead_is_measured_through_the_profiles_window_on_the_runs_truth() {
        let profile = Profile::demo();
        // The classifier's first frame lies 0–2 cm inside its span, and the window (7 of 10)
        // rises on its 7th: 0.14 m after the span starts, so leads of 0.86 and 1.06 m.
        let runs = [run_with_classifier(1.0), run_with_classifier(1.2)];
        let lead = measured_lead(&profile, &runs).expect("four rises before manholes");
        assert_eq!(lead.rises, 4, "{lead:?}");
        assert!((lead.mean_m - 0.96).abs() < 0.015, "{lead:?}");
        assert!((0.1..0.13).contains(&lead.sd_m), "{lead:?}");
        // One run: two rises, too few to say.
        assert_eq!(measured_lead(&profile, &runs[..1]), None);
    }

    #[test]
    fn the_lead_is_the_last_rise_before_each_chamber_from_the_pipe() {
        // A false alarm 7 m out (too far to be this manhole's), one 2 m out that the window
        // dropped again, the rise that held, and a flicker inside the chamber.
        let rises = [3.0, 8.0, 9.1, 10.2];
        let leads = leads_before_manholes(&rises, &[0.0, 10.0, 20.0], 0.6, 3.5);
        assert_eq!(leads.len(), 1, "{leads:?}");
        assert!((leads[0] - 0.9).abs() < 1e-9, "{leads:?}");
        // No rise before a manhole: no lead from it (the first manhole, where the run starts).
        assert!(leads_before_manholes(&[0.2, 5.0], &[0.0, 10.0], 0.6, 3.5).is_empty());
    }
}
