//! `pipescout eval`: score a survey log against a run's truth (the only place truth is
//! read). Localization: MAE and the share of frames within L (Evans et al. eq. 8–10).
//! Joints: precision, recall, F1 under this matching rule — a counted joint at frame k
//! matches the first true joint not yet matched that lies ahead of the camera's true
//! position x_k by at most the counting band's far distance plus a tolerance of L/4, and
//! behind it by at most L/4; one-to-one, in order. Manholes: recognised when a `manhole`
//! line names it while the camera is truly within 3 m of it; else missed; other manhole
//! lines are spurious. The manhole the survey starts in is known, not recognised, and is
//! not scored. Defects, when the run's truth lists them: [`defects`].

pub mod defects;
pub mod rings;

use crate::profile::Profile;
use crate::source::read_truth;
use crate::surveylog::{read_log, Record};
use serde::Serialize;
use std::path::Path;

#[derive(Debug, Clone, Serialize)]
pub struct EvalReport {
    pub frames: usize,
    pub joint_spacing_m: f64,
    pub mae_m: f64,
    pub mae_over_l: f64,
    pub within_l_pct: f64,
    pub max_error_m: f64,
    /// σ calibration: the share of frames whose pose carries a σ with |error| ≤ 1σ and
    /// ≤ 2σ, % (68 and 95 for a calibrated Gaussian); None when no pose has a σ.
    pub within_1sigma_pct: Option<f64>,
    pub within_2sigma_pct: Option<f64>,
    pub joints_true: usize,
    pub joints_counted: usize,
    pub joint_tp: usize,
    pub precision: f64,
    pub recall: f64,
    pub f1: f64,
    pub manholes_passed: usize,
    pub manholes_recognised: usize,
    pub manholes_missed: Vec<String>,
    pub manholes_spurious: usize,
    /// The `defect` lines against the run's `truth_defects.csv`, when it has one.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub defects: Option<defects::DefectScore>,
}

pub fn true_joints(run: &Path, profile: &Profile) -> anyhow::Result<Vec<f64>> {
    let p = run.join("truth_joints.csv");
    if p.exists() {
        let mut rdr = csv::Reader::from_path(&p)?;
        let mut v = Vec::new();
        for (i, r) in rdr.records().enumerate() {
            let r = r?;
            let z: f64 = r
                .get(1)
                .and_then(|s| s.trim().parse().ok())
                .ok_or_else(|| anyhow::anyhow!("{}:{}: bad chainage_m", p.display(), i + 2))?;
            v.push(z);
        }
        return Ok(v);
    }
    // Without a joint list, assume the profile's convention: every L from each manhole.
    let mut rng = rand::rngs::mock::StepRng::new(0, 0);
    Ok(crate::synth::joint_chainages(profile, 0.0, &mut rng))
}

pub fn evaluate(profile: &Profile, run: &Path, log: &Path) -> anyhow::Result<EvalReport> {
    let truth = read_truth(&run.join("truth.csv"))?;
    let contents = read_log(log)?;
    let joints = true_joints(run, profile)?;
    let mut report = evaluate_records(profile, &truth, &joints, &contents.records)
        .map_err(|e| anyhow::anyhow!("{}: {e}", log.display()))?;
    if let Some(true_defects) = defects::read_true_defects(&run.join("truth_defects.csv"))? {
        let logged: Vec<(String, f64)> = contents
            .records
            .iter()
            .filter_map(|r| match r {
                Record::Defect {
                    class, chainage_m, ..
                } => Some((class.clone(), *chainage_m)),
                _ => None,
            })
            .collect();
        report.defects = Some(defects::score(
            &true_defects,
            &logged,
            report.joint_spacing_m,
        ));
    }
    Ok(report)
}

/// Score records against truth already in memory (`tune` scores thousands of candidates).
pub fn evaluate_records(
    profile: &Profile,
    truth: &[crate::source::TruthRow],
    true_joint_chainages: &[f64],
    records: &[Record],
) -> anyhow::Result<EvalReport> {
    let l = profile.pipe.joint_spacing_m.unwrap_or(1.0);
    let mut est = vec![None; truth.len()];
    let mut sigma: Vec<Option<f64>> = vec![None; truth.len()];
    let mut joints = Vec::new();
    let mut manholes = Vec::new();
    for r in records {
        match r {
            Record::Pose {
                frame,
                chainage_m,
                sigma_m,
                ..
            } => {
                if let Some(e) = est.get_mut(*frame as usize) {
                    *e = Some(*chainage_m);
                    sigma[*frame as usize] = *sigma_m;
                }
            }
            Record::Joint { frame, .. } => joints.push(*frame as usize),
            Record::Manhole { frame, id, .. } => manholes.push((*frame as usize, id.clone())),
            _ => {}
        }
    }
    let mut errs = Vec::new();
    for (t, e) in truth.iter().zip(&est) {
        if let Some(e) = e {
            errs.push((t.chainage_m - e).abs());
        }
    }
    if errs.is_empty() {
        anyhow::bail!("no pose lines match the frames of the run");
    }
    let mae = errs.iter().sum::<f64>() / errs.len() as f64;
    let within = errs.iter().filter(|e| **e <= l).count() as f64 / errs.len() as f64 * 100.0;
    let max_err = errs.iter().cloned().fold(0.0, f64::max);
    let (within_1sigma_pct, within_2sigma_pct) = sigma_calibration(truth, &est, &sigma);

    let x_min = truth.first().map_or(0.0, |t| t.chainage_m);
    let x_max = truth
        .iter()
        .map(|t| t.chainage_m)
        .fold(f64::NEG_INFINITY, f64::max);
    let half_h = profile.camera.height as f64 / 2.0;
    let band_far = profile.camera.fy * (profile.pipe.diameter_mm / 2000.0)
        / (profile.detection.ring.band_frac[0] * half_h);
    let tj: Vec<f64> = true_joint_chainages
        .iter()
        .copied()
        .filter(|j| *j - band_far <= x_max && *j > x_min)
        .collect();
    let tol = 0.25 * l;
    let mut next = 0;
    let mut tp = 0;
    for &f in &joints {
        let Some(x) = truth.get(f).map(|t| t.chainage_m) else {
            continue;
        };
        while next < tj.len() && tj[next] < x - tol {
            next += 1;
        }
        if next < tj.len() && tj[next] - x <= band_far + tol {
            tp += 1;
            next += 1;
        }
    }
    // Only joints the camera actually brought into the band count as true.
    let joints_true = tj.iter().filter(|j| **j - band_far <= x_max).count();
    let precision = if joints.is_empty() {
        0.0
    } else {
        tp as f64 / joints.len() as f64
    };
    let recall = if joints_true == 0 {
        1.0
    } else {
        tp as f64 / joints_true as f64
    };
    let f1 = if precision + recall > 0.0 {
        2.0 * precision * recall / (precision + recall)
    } else {
        0.0
    };

    let passed: Vec<&crate::profile::Manhole> = profile
        .manholes
        .iter()
        .filter(|m| m.chainage_m > x_min + 1.0 && m.chainage_m <= x_max + 0.5)
        .collect();
    let mut recognised = 0;
    let mut missed = Vec::new();
    let mut used = vec![false; manholes.len()];
    for m in &passed {
        let hit = manholes.iter().enumerate().position(|(i, (f, id))| {
            !used[i]
                && *id == m.id
                && truth
                    .get(*f)
                    .is_some_and(|t| (t.chainage_m - m.chainage_m).abs() <= 3.0)
        });
        match hit {
            Some(i) => {
                used[i] = true;
                recognised += 1;
            }
            None => missed.push(m.id.clone()),
        }
    }
    let spurious = used.iter().filter(|u| !**u).count();
    Ok(EvalReport {
        frames: truth.len(),
        joint_spacing_m: l,
        mae_m: mae,
        mae_over_l: mae / l,
        within_l_pct: within,
        max_error_m: max_err,
        within_1sigma_pct,
        within_2sigma_pct,
        joints_true,
        joints_counted: joints.len(),
        joint_tp: tp,
        precision,
        recall,
        f1,
        manholes_passed: passed.len(),
        manholes_recognised: recognised,
        manholes_missed: missed,
        manholes_spurious: spurious,
        defects: None,
    })
}

/// The share of frames with a σ whose error lies within 1σ and within 2σ, %.
fn sigma_calibration(
    truth: &[crate::source::TruthRow],
    est: &[Option<f64>],
    sigma: &[Option<f64>],
) -> (Option<f64>, Option<f64>) {
    let z: Vec<f64> = truth
        .iter()
        .zip(est.iter().zip(sigma))
        .filter_map(|(t, (e, s))| Some((t.chainage_m - (*e)?).abs() / s.filter(|s| *s > 0.0)?))
        .collect();
    if z.is_empty() {
        return (None, None);
    }
    let pct = |k: f64| Some(z.iter().filter(|v| **v <= k).count() as f64 / z.len() as f64 * 100.0);
    (pct(1.0), pct(2.0))
}

impl EvalReport {
    /// A table in the layout of the paper's Table 2.
    pub fn table(&self, name: &str) -> String {
        format!(
            "| run | frames | recall | precision | F1 | MAE (m) | MAE/L | time within L (%) | max error (m) | manholes recognised / missed / spurious |\n|---|---|---|---|---|---|---|---|---|---|\n| {name} | {} | {:.2} | {:.2} | {:.2} | {:.2} | {:.2} | {:.1} | {:.2} | {} / {} / {} |\n",
            self.frames,
            self.recall,
            self.precision,
            self.f1,
            self.mae_m,
            self.mae_over_l,
            self.within_l_pct,
            self.max_error_m,
            self.manholes_recognised,
            self.manholes_missed.len(),
            self.manholes_spurious
        ) + &match (self.within_1sigma_pct, self.within_2sigma_pct) {
            (Some(a), Some(b)) => format!("\nσ calibration: {a:.1} % of frames within 1σ, {b:.1} % within 2σ\n"),
            _ => String::new(),
        } + &match &self.defects {
            Some(d) => format!(
                "\ndefects: {} of {} seen found (recall {:.2}), {} spurious{}{}; {} never in view (under water, behind debris or past the run's end){}\n",
                d.found,
                d.true_seen,
                d.recall(),
                d.spurious.len(),
                list(" — missed: ", &d.missed),
                list(" — spurious: ", &d.spurious),
                d.true_hidden,
                if d.hidden_found > 0 {
                    format!(" ({} of them logged)", d.hidden_found)
                } else {
                    String::new()
                }
            ),
            None => String::new(),
        }
    }
}

/// `head` and the items joined, or nothing for none.
fn list(head: &str, items: &[String]) -> String {
    if items.is_empty() {
        String::new()
    } else {
        format!("{head}{}", items.join(", "))
    }
}

/// Per-frame detection scores (Algorithm 1 level, no windowing), as in the paper's Table 1.
#[derive(Debug, Clone, Serialize)]
pub struct FrameDetectionScore {
    pub detector: String,
    pub setting: String,
    pub accuracy: f64,
    pub precision: Option<f64>,
    pub recall: f64,
    pub f1: Option<f64>,
}

fn score_frames(
    detector: &str,
    setting: String,
    pred: &[bool],
    truth: &[bool],
) -> FrameDetectionScore {
    let (mut tp, mut fp, mut tn, mut fn_) = (0usize, 0usize, 0usize, 0usize);
    for (p, t) in pred.iter().zip(truth) {
        match (p, t) {
            (true, true) => tp += 1,
            (true, false) => fp += 1,
            (false, false) => tn += 1,
            (false, true) => fn_ += 1,
        }
    }
    let n = (tp + fp + tn + fn_).max(1) as f64;
    let precision = (tp + fp > 0).then(|| tp as f64 / (tp + fp) as f64);
    let recall = if tp + fn_ > 0 {
        tp as f64 / (tp + fn_) as f64
    } else {
        0.0
    };
    let f1 = precision
        .filter(|p| p + recall > 0.0)
        .map(|p| 2.0 * p * recall / (p + recall));
    FrameDetectionScore {
        detector: detector.into(),
        setting,
        accuracy: (tp + tn) as f64 / n,
        precision,
        recall,
        f1,
    }
}

/// Score single-frame joint detection against labels.csv: the given detector, and OpenCV
/// Hough circles over a sweep of edge threshold and sensitivity (the paper's Table 1).
pub fn frame_detection_table(
    profile: &Profile,
    model: Option<&crate::perception::model::Model>,
    detector: crate::profile::DetectorKind,
    run: &Path,
) -> anyhow::Result<Vec<FrameDetectionScore>> {
    use crate::perception::hough::HoughDetector;
    use crate::perception::{to_working_grey, Perceiver};
    use crate::source::{read_labels, FrameSource, RunDirSource};
    let labels = read_labels(&run.join("labels.csv"))?;
    let mut perceiver = Perceiver::new(profile, model, detector)?;
    let band = perceiver.band_px();
    // The sweep: Canny upper threshold ("edge threshold") × accumulator threshold (inverse
    // sensitivity), as the paper varied imfindcircles' edge threshold and sensitivity.
    let sweep: Vec<(f64, f64)> = [30.0, 60.0, 100.0, 150.0]
        .iter()
        .flat_map(|e| [15.0, 25.0, 40.0, 60.0].iter().map(move |s| (*e, *s)))
        .collect();
    let mut houghs: Vec<HoughDetector> = sweep
        .iter()
        .map(|(e, s)| {
            HoughDetector::new(&crate::profile::HoughParams {
                param1: *e,
                param2: *s,
                dp: profile.detection.hough.dp,
            })
        })
        .collect();
    let mut ours = Vec::new();
    let mut hough_pred = vec![Vec::new(); sweep.len()];
    let mut truth = Vec::new();
    let mut src = RunDirSource::open(run)?;
    let (mut scratch, mut grey) = (opencv::core::Mat::default(), opencv::core::Mat::default());
    while let Some(f) = src.next_frame() {
        let f = f?;
        let Some(img) = &f.image else { continue };
        truth.push(labels.joint.get(f.index as usize).copied().unwrap_or(false));
        ours.push(perceiver.perceive(img)?.joint);
        to_working_grey(
            img,
            crate::perception::Geometry::for_profile(profile).width,
            crate::perception::Geometry::for_profile(profile).height,
            &mut scratch,
            &mut grey,
        )?;
        for (h, pred) in houghs.iter_mut().zip(hough_pred.iter_mut()) {
            pred.push(h.detect(&grey, band.0, band.1)?.is_some());
        }
    }
    let mut out = vec![score_frames(
        &format!("{detector:?}").to_lowercase(),
        "profile".into(),
        &ours,
        &truth,
    )];
    for ((e, s), pred) in sweep.iter().zip(&hough_pred) {
        out.push(score_frames(
            "hough",
            format!("edge {e}, accumulator {s}"),
            pred,
            &truth,
        ));
    }
    Ok(out)
}

#[cfg(test)]
mod sigma_tests {
    use super::*;
    use crate::source::TruthRow;

    #[test]
    fn sigma_calibration_counts_errors_within_one_and_two_sigma() {
        let truth: Vec<TruthRow> = (0..4)
            .map(|i| TruthRow {
                frame: i,
                chainage_m: i as f64,
            })
            .collect();
        // Errors 0.05, 0.15, 0.3 with σ 0.1, and a pose without σ (not counted).
        let est = vec![Some(0.05), Some(1.15), Some(2.3), Some(3.0)];
        let sigma = vec![Some(0.1), Some(0.1), Some(0.1), None];
        let (one, two) = sigma_calibration(&truth, &est, &sigma);
        assert!((one.unwrap() - 100.0 / 3.0).abs() < 1e-9);
        assert!((two.unwrap() - 200.0 / 3.0).abs() < 1e-9);
        assert_eq!(sigma_calibration(&truth, &est, &[None; 4]), (None, None));
    }
}
