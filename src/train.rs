//! `pipescout train`: learn from labelled recorded runs. K-means joint keypoints from
//! joint-labelled frames (unsupervised, as Evans et al.), a visual vocabulary by K-means
//! over all sampled features, and a linear soft-margin SVM on bag-of-words histograms
//! (OpenCV's kmeans and SVM), scored by 10-fold cross-validation. Runs without
//! manhole-labelled frames still give a joint model; the manhole classifier is skipped.
//! Runs labelled with YOLO boxes (`boxes/`, class 0 = joint) instead of, or besides,
//! labels.csv give joint labels (a ring boxed in the counting band) and the ring prior:
//! where real rings' radii and centres lie, which the ring detector then searches.

use crate::perception::features::FeatureExtractor;
use crate::perception::manhole::frame_vector;
use crate::perception::model::{Centres, ClassifierMetrics, ManholeModel, Model, MODEL_FORMAT};
use crate::perception::to_working_grey;
use crate::profile::{Detection, Profile};
use crate::source::boxes::{read_boxes, YoloBox, JOINT_CLASS};
use crate::source::{list_frames, read_labels, FrameSource, Labels, RunDirSource};
use anyhow::{bail, Context, Result};
use opencv::core::{Mat, TermCriteria};
use opencv::ml::{SVMTrait, SVMTraitConst, StatModelTrait};
use opencv::prelude::*;
use rand::seq::SliceRandom;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use std::path::PathBuf;

pub struct TrainReport {
    pub model: Model,
    pub messages: Vec<String>,
}

/// Cap on descriptors fed to K-means (a sample is plenty, and it keeps training in seconds).
const MAX_KMEANS_ROWS: usize = 40_000;

fn kmeans(rows: &[f32], dim: usize, k: usize, seed: u64) -> Result<Centres> {
    let n = rows.len() / dim;
    if n < k {
        bail!("only {n} descriptors for {k} clusters");
    }
    let mut idx: Vec<usize> = (0..n).collect();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    idx.shuffle(&mut rng);
    idx.truncate(MAX_KMEANS_ROWS);
    let mut data = Vec::with_capacity(idx.len() * dim);
    for i in idx {
        data.extend_from_slice(&rows[i * dim..(i + 1) * dim]);
    }
    let samples = Mat::from_slice(&data)?
        .reshape(1, (data.len() / dim) as i32)?
        .try_clone()?;
    let mut labels = Mat::default();
    let mut centres = Mat::default();
    // OpenCV's kmeans seeds its RNG from the global state: fix it so training is repeatable.
    opencv::core::set_rng_seed(seed as i32)?;
    opencv::core::kmeans(
        &samples,
        k as i32,
        &mut labels,
        TermCriteria::new(
            opencv::core::TermCriteria_COUNT + opencv::core::TermCriteria_EPS,
            50,
            1e-4,
        )?,
        3,
        opencv::core::KMEANS_PP_CENTERS,
        &mut centres,
    )?;
    let mut out = Vec::with_capacity(k * dim);
    for r in 0..centres.rows() {
        out.extend_from_slice(centres.at_row::<f32>(r)?);
    }
    Ok(Centres { k, dim, data: out })
}

fn train_svm(x: &[Vec<f32>], y: &[i32], c: f64) -> Result<(Vec<f64>, f64)> {
    let dim = x[0].len();
    let flat: Vec<f32> = x.iter().flatten().copied().collect();
    let samples = Mat::from_slice(&flat)?
        .reshape(1, x.len() as i32)?
        .try_clone()?;
    let labels = Mat::from_slice(y)?
        .reshape(1, y.len() as i32)?
        .try_clone()?;
    let mut svm = opencv::ml::SVM::create()?;
    svm.set_type(opencv::ml::SVM_Types::C_SVC as i32)?;
    svm.set_kernel(opencv::ml::SVM_KernelTypes::LINEAR as i32)?;
    svm.set_c(c)?;
    svm.set_term_criteria(TermCriteria::new(
        opencv::core::TermCriteria_COUNT + opencv::core::TermCriteria_EPS,
        10_000,
        1e-6,
    )?)?;
    svm.train(&samples, opencv::ml::ROW_SAMPLE, &labels)?;
    let sv = svm.get_support_vectors()?;
    let mut alpha = Mat::default();
    let mut svidx = Mat::default();
    let rho = svm.get_decision_function(0, &mut alpha, &mut svidx)?;
    let mut w = vec![0f64; dim];
    // A linear SVM is compressed by OpenCV to one support vector: w itself (times alpha).
    for i in 0..sv.rows() {
        let a = if alpha.rows() * alpha.cols() > i {
            *alpha.at::<f64>(i)?
        } else {
            1.0
        };
        for (j, v) in sv.at_row::<f32>(i)?.iter().enumerate() {
            w[j] += a * *v as f64;
        }
    }
    let mut b = -rho;
    // OpenCV's sign convention depends on label order: orient w so positive means manhole.
    let agree = x
        .iter()
        .zip(y)
        .filter(|(xi, yi)| {
            let f: f64 = xi.iter().zip(&w).map(|(a, b)| *a as f64 * b).sum::<f64>() + b;
            (f > 0.0) == (**yi > 0)
        })
        .count();
    if agree * 2 < x.len() {
        w.iter_mut().for_each(|v| *v = -*v);
        b = -b;
    }
    Ok((w, b))
}

fn standardise(x: &[Vec<f32>]) -> (Vec<f64>, Vec<f64>) {
    let dim = x[0].len();
    let n = x.len() as f64;
    let mut mean = vec![0f64; dim];
    for xi in x {
        for (m, v) in mean.iter_mut().zip(xi) {
            *m += *v as f64 / n;
        }
    }
    let mut var = vec![0f64; dim];
    for xi in x {
        for ((s, v), m) in var.iter_mut().zip(xi).zip(&mean) {
            *s += (*v as f64 - m).powi(2) / n;
        }
    }
    let inv = var.iter().map(|v| 1.0 / v.sqrt().max(1e-6)).collect();
    (mean, inv)
}

fn apply_std(x: &[Vec<f32>], mean: &[f64], inv: &[f64]) -> Vec<Vec<f32>> {
    x.iter()
        .map(|xi| {
            xi.iter()
                .zip(mean)
                .zip(inv)
                .map(|((v, m), s)| ((*v as f64 - m) * s) as f32)
                .collect()
        })
        .collect()
}

fn metrics(tp: usize, fp: usize, tn: usize, fn_: usize, folds: usize) -> ClassifierMetrics {
    let n = tp + fp + tn + fn_;
    let p = if tp + fp > 0 {
        tp as f64 / (tp + fp) as f64
    } else {
        0.0
    };
    let r = if tp + fn_ > 0 {
        tp as f64 / (tp + fn_) as f64
    } else {
        0.0
    };
    ClassifierMetrics {
        folds,
        samples: n,
        accuracy: (tp + tn) as f64 / n.max(1) as f64,
        precision: p,
        recall: r,
        f1: if p + r > 0.0 {
            2.0 * p * r / (p + r)
        } else {
            0.0
        },
    }
}

fn has_any_boxes(runs: &[PathBuf]) -> bool {
    runs.iter().any(|r| r.join("boxes").is_dir())
}

/// What the training runs' frames give: descriptors of joint frames (for the joint
/// keypoints), of the balanced manhole set (for the vocabulary), those frames themselves,
/// and every labelled ring box.
struct Samples {
    joint_rows: Vec<f32>,
    all_rows: Vec<f32>,
    samples: Vec<(crate::perception::features::Features, Mat, bool)>,
    dim: usize,
    joint_frames: usize,
    ring_boxes: Vec<(YoloBox, u32, u32)>,
}

/// Read every run's frames and labels into [`Samples`].
fn collect_samples(
    profile: &Profile,
    runs: &[PathBuf],
    rng: &mut ChaCha8Rng,
    messages: &mut Vec<String>,
) -> Result<Samples> {
    let d = &profile.detection;
    let mut ext = FeatureExtractor::new(d.features.extractor, d.features.max_features)?;
    let mut joint_rows: Vec<f32> = Vec::new();
    let mut all_rows: Vec<f32> = Vec::new();
    let mut samples: Vec<(crate::perception::features::Features, Mat, bool)> = Vec::new();
    let mut dim = 0;
    let mut joint_frames = 0;
    let mut grey = Mat::default();
    let mut scratch = Mat::default();
    let mut ring_boxes: Vec<(YoloBox, u32, u32)> = Vec::new();
    let band = (d.ring.band_frac[0], d.ring.band_frac[1]);
    for run in runs {
        let has_boxes = run.join("boxes").is_dir();
        let labels = if run.join("labels.csv").exists() || !has_boxes {
            read_labels(&run.join("labels.csv")).with_context(|| {
                format!(
                    "{}: training needs labels.csv or boxes/ (CONTRACT section 1)",
                    run.display()
                )
            })?
        } else {
            // Joint labels from the boxes alone; no manhole labels.
            messages.push(format!(
                "{}: no labels.csv, joints labelled from boxes/ (no manhole labels)",
                run.display()
            ));
            Labels::default()
        };
        let names = list_frames(run)?;
        let mut src = RunDirSource::open(run)?;
        let positives = labels.manhole.iter().filter(|b| **b).count();
        // Balanced manhole set: every positive frame and about as many negatives.
        let neg_rate = if positives == 0 {
            0.0
        } else {
            (positives as f64 * 1.5 / (labels.manhole.len() - positives).max(1) as f64).min(1.0)
        };
        while let Some(f) = src.next_frame() {
            let f = f?;
            let i = f.index as usize;
            let Some(img) = &f.image else { continue };
            let boxes = match (has_boxes, names.get(i)) {
                (true, Some(name)) => read_boxes(run, name)?.unwrap_or_default(),
                _ => Vec::new(),
            };
            let (w, h) = (img.cols() as u32, img.rows() as u32);
            // A joint ring boxed in the counting band labels the frame as a joint frame
            // when labels.csv does not say.
            let boxed_joint = boxes.iter().any(|b| {
                let r = b.ring_radius_px(w as f64, h as f64) / (h as f64 / 2.0);
                b.class == JOINT_CLASS && r >= band.0 && r <= band.1
            });
            ring_boxes.extend(boxes.iter().map(|b| (*b, w, h)));
            let is_joint = labels.joint.get(i).copied().unwrap_or(boxed_joint);
            let is_mh = labels.manhole.get(i).copied().unwrap_or(false);
            let take_mh = is_mh || rand::Rng::gen_bool(rng, neg_rate);
            // Joint frames are many and alike: every other one is plenty.
            let take_joint = is_joint && !is_mh && i.is_multiple_of(2);
            if !take_mh && !take_joint {
                continue;
            }
            to_working_grey(
                img,
                crate::perception::Geometry::for_profile(profile).width,
                crate::perception::Geometry::for_profile(profile).height,
                &mut scratch,
                &mut grey,
            )?;
            let feats = ext.extract(&grey, d.features.centre_mask_frac)?;
            if feats.dim > 0 {
                dim = feats.dim;
            }
            if take_joint {
                joint_rows.extend_from_slice(&feats.descriptors);
                joint_frames += 1;
            }
            if take_mh {
                all_rows.extend_from_slice(&feats.descriptors);
                samples.push((feats, grey.try_clone()?, is_mh));
            }
        }
        messages.push(format!(
            "{}: {} frames, {positives} manhole-labelled",
            run.display(),
            names.len()
        ));
    }
    Ok(Samples {
        joint_rows,
        all_rows,
        samples,
        dim,
        joint_frames,
        ring_boxes,
    })
}

/// The manhole classifier (bag of visual words + linear SVM, cross-validated), or None when
/// the runs label too few manholes or too few other frames.
fn train_manhole(
    samples: &[(crate::perception::features::Features, Mat, bool)],
    all_rows: &[f32],
    dim: usize,
    d: &Detection,
    seed: u64,
    rng: &mut ChaCha8Rng,
    messages: &mut Vec<String>,
) -> Result<Option<ManholeModel>> {
    let n_pos = samples.iter().filter(|s| s.2).count();
    if n_pos < 5 || samples.len() - n_pos < 5 {
        messages.push("no (or too few) manhole-labelled frames: skipped the manhole classifier; surveys will run on joints and odometry alone".into());
        return Ok(None);
    }
    let k = d.manhole.vocabulary as usize;
    let vocab = kmeans(all_rows, dim, k, seed + 1)?;
    let maxf = d.features.max_features as usize;
    let search = crate::perception::features::SearchCentres::new(vocab.k, vocab.dim, &vocab.data);
    let x: Vec<Vec<f32>> = samples
        .iter()
        .map(|(f, g, _)| frame_vector(f, g, &search, maxf))
        .collect::<opencv::Result<_>>()?;
    let y: Vec<i32> = samples.iter().map(|s| if s.2 { 1 } else { -1 }).collect();
    let cv = cross_validate(&x, &y, &vocab, maxf, d.manhole.svm_c, rng)?;
    let (mean, inv) = standardise(&x);
    let (w, b) = train_svm(&apply_std(&x, &mean, &inv), &y, d.manhole.svm_c)?;
    messages.push(format!(
        "manhole SVM: {} samples ({n_pos} manhole), 10-fold CV accuracy {:.1} %, precision {:.3}, recall {:.3}, F1 {:.3}",
        cv.samples,
        cv.accuracy * 100.0,
        cv.precision,
        cv.recall,
        cv.f1
    ));
    Ok(Some(ManholeModel {
        vocabulary: vocab,
        max_features: maxf,
        mean,
        inv_std: inv,
        w,
        b,
        cross_validation: cv,
    }))
}

/// 10-fold cross-validation of the manhole SVM, folds drawn with the seeded generator.
fn cross_validate(
    x: &[Vec<f32>],
    y: &[i32],
    vocab: &Centres,
    maxf: usize,
    svm_c: f64,
    rng: &mut ChaCha8Rng,
) -> Result<ClassifierMetrics> {
    let mut order: Vec<usize> = (0..x.len()).collect();
    order.shuffle(rng);
    let folds = 10;
    let (mut tp, mut fp, mut tn, mut fn_) = (0, 0, 0, 0);
    for fold in 0..folds {
        let test: Vec<usize> = order.iter().copied().skip(fold).step_by(folds).collect();
        let trainset: Vec<usize> = order
            .iter()
            .copied()
            .filter(|i| !test.contains(i))
            .collect();
        let xt: Vec<Vec<f32>> = trainset.iter().map(|&i| x[i].clone()).collect();
        let yt: Vec<i32> = trainset.iter().map(|&i| y[i]).collect();
        let (mean, inv) = standardise(&xt);
        let (w, b) = train_svm(&apply_std(&xt, &mean, &inv), &yt, svm_c)?;
        let m = ManholeModel {
            vocabulary: vocab.clone(),
            max_features: maxf,
            mean,
            inv_std: inv,
            w,
            b,
            cross_validation: Default::default(),
        };
        for &i in &test {
            let pred = m.decide(&x[i]) > 0.0;
            match (pred, y[i] > 0) {
                (true, true) => tp += 1,
                (true, false) => fp += 1,
                (false, false) => tn += 1,
                (false, true) => fn_ += 1,
            }
        }
    }
    Ok(metrics(tp, fp, tn, fn_, folds))
}

pub fn train(profile: &Profile, runs: &[PathBuf], seed: u64) -> Result<TrainReport> {
    // A profile without a camera size takes the training frames'.
    let adopted = match runs.first() {
        Some(r) => RunDirSource::open(r)?
            .frame_size()
            .and_then(|s| profile.adopting_frame_size(s)),
        None => None,
    };
    let profile = adopted.as_ref().unwrap_or(profile);
    let d = &profile.detection;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut messages = Vec::new();
    let found = collect_samples(profile, runs, &mut rng, &mut messages)?;
    if found.dim == 0 || found.joint_rows.is_empty() {
        bail!("no features found in joint-labelled frames of the training runs");
    }
    let joint_keypoints = kmeans(
        &found.joint_rows,
        found.dim,
        d.keypoints.clusters as usize,
        seed,
    )?;
    messages.push(format!(
        "joint keypoints: {} clusters from {} features in {} frames",
        joint_keypoints.k,
        found.joint_rows.len() / found.dim,
        found.joint_frames
    ));

    let manhole = train_manhole(
        &found.samples,
        &found.all_rows,
        found.dim,
        d,
        seed,
        &mut rng,
        &mut messages,
    )?;
    let ring_prior = crate::perception::ring_prior::learn(&found.ring_boxes);
    match &ring_prior {
        Some(p) => messages.push(format!(
            "ring prior from {} labelled rings: radii {:.2}–{:.2} of the half-height, centres {:+.2}, {:+.2} (sd {:.2}) from the image centre",
            p.rings, p.radius_frac[0], p.radius_frac[1], p.centre_offset_frac[0], p.centre_offset_frac[1], p.centre_sd_frac
        )),
        None if has_any_boxes(runs) => messages.push(format!(
            "fewer than {} whole joint rings boxed: no ring prior learned",
            crate::perception::ring_prior::MIN_RINGS
        )),
        None => {}
    }
    let model = Model {
        format: MODEL_FORMAT.into(),
        tool_version: env!("CARGO_PKG_VERSION").into(),
        extractor: d.features.extractor,
        max_features: d.features.max_features,
        centre_mask_frac: d.features.centre_mask_frac,
        joint_keypoints,
        manhole,
        trained_on: runs.iter().map(|r| r.display().to_string()).collect(),
        joint_frames: found.joint_frames,
        notes: Vec::new(),
        ring_prior,
    };
    Ok(TrainReport { model, messages })
}
