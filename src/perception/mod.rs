//! Perception: one frame in, what it shows out — is a joint ring in the counting band
//! (J_k of Evans et al.) and where, does it look like a manhole chamber. Features are
//! computed once per frame and shared by the joint and manhole stages. Knows nothing of
//! chainage, odometry, logs or screens.

pub mod defects;
pub mod features;
pub mod flow;
pub mod geometry;
pub mod hough;
pub mod keypoints;
pub mod manhole;
pub mod model;
pub mod ring;
pub mod ring_prior;

use crate::profile::{DetectorKind, Profile};
use features::{FeatureExtractor, Features};
use model::Model;
use opencv::core::{Mat, Size};
use opencv::prelude::*;
pub use ring::Circle;
use std::time::{Duration, Instant};

/// Where a [`Perceiver`]'s time went, summed over the frames it perceived (a handful of
/// clock reads a frame, so it is always kept; `pipescout bench --run` reports it).
#[derive(Debug, Clone, Copy, Default)]
pub struct PerceptionTimes {
    /// Grey conversion, resize to the working size, undistortion.
    pub grey: Duration,
    /// Keypoint features (ORB by default), when a manhole model or the keypoints detector
    /// needs them.
    pub features: Duration,
    /// The joint detector (ring, Hough or keypoints).
    pub joint: Duration,
    /// The manhole classifier: nearest-visual-word search of every feature, then the SVM.
    pub manhole: Duration,
    /// Visual odometry: corners, Lucas–Kanade tracks, the step from the wall.
    pub flow: Duration,
}

/// Everything perception says about one frame.
#[derive(Debug, Clone, Default)]
pub struct FramePerception {
    /// J_k: a joint ring lies in the counting band.
    pub joint: bool,
    /// The ring or fitted circle, in the working image's pixels (also when outside the band).
    pub circle: Option<Circle>,
    /// Distance ahead of the camera of the seen ring, from its radius (f·R/r), m.
    pub ring_distance_m: Option<f64>,
    pub features_kept: usize,
    pub features_total: usize,
    /// Linear SVM decision value (positive: manhole), when a manhole model is loaded.
    pub manhole_score: Option<f64>,
    /// The ring detector's own figures, when it ran: the ring in the band, and the next
    /// one further away.
    pub ring: Option<ring::RingObservation>,
    pub ring_far: Option<ring::RingObservation>,
    /// The reported ring's inside over outside grey level (a chamber's mouth reads dark).
    pub ring_inside: Option<f64>,
    /// How far the camera moved since the previous frame, from the wall's image motion.
    pub visual_step: Option<flow::VisualStep>,
}

impl FramePerception {
    /// Fill J_k, the circle and the ring distance from the ring observations, keeping rings
    /// of at least `min_coherence`. `tune` re-applies this to cached observations.
    pub fn apply_rings(&mut self, g: &Geometry, band_px: (f64, f64), min_coherence: f64) {
        let keep = |o: Option<ring::RingObservation>| o.filter(|o| o.coherence >= min_coherence);
        let (near, far) = (keep(self.ring), keep(self.ring_far));
        let (lo, hi) = band_px;
        self.joint = near.is_some_and(|n| n.circle.r >= lo && n.circle.r <= hi);
        self.circle = near.or(far).map(|o| o.circle);
        self.ring_inside = near.or(far).and_then(|o| o.inside_ratio);
        self.ring_distance_m = self
            .circle
            .filter(|c| c.r > 1.0)
            .map(|c| g.fy * g.radius_m / c.r);
    }
}

/// Where the ring search starts, × half-height: from half the counting band's inner edge
/// (where the next joint shows first), or, when a model learned from labelled boxes where
/// real rings appear, from the smallest of them (never inside the band).
fn ring_search_from(band_lo_frac: f64, prior: Option<&ring_prior::RingPrior>) -> f64 {
    match prior {
        Some(p) => p.radius_frac[0].clamp(0.1, band_lo_frac * 0.9),
        None => band_lo_frac * 0.5,
    }
}

/// Image geometry at the working scale.
#[derive(Debug, Clone, Copy)]
pub struct Geometry {
    pub width: i32,
    pub height: i32,
    pub fy: f64,
    pub radius_m: f64,
}

impl Geometry {
    /// The profile camera scaled down to `detection.working_width` (frames from a PAL
    /// camera are analysed at 320 wide: joints are large rings, and it is 5× less work).
    pub fn for_profile(profile: &Profile) -> Geometry {
        let cam = &profile.camera;
        let ww = profile.detection.working_width;
        let s = if ww > 0 && ww < cam.width {
            ww as f64 / cam.width as f64
        } else {
            1.0
        };
        Geometry {
            width: (cam.width as f64 * s).round() as i32,
            height: (cam.height as f64 * s).round() as i32,
            fy: cam.fy * s,
            radius_m: profile.pipe.diameter_mm / 2000.0,
        }
    }
}

/// Grey at the working size `width × height` (the profile camera's), via `scratch`.
pub fn to_working_grey(
    image: &Mat,
    width: i32,
    height: i32,
    scratch: &mut Mat,
    grey: &mut Mat,
) -> opencv::Result<()> {
    if image.channels() == 3 {
        opencv::imgproc::cvt_color_def(image, scratch, opencv::imgproc::COLOR_BGR2GRAY)?;
    } else {
        image.copy_to(scratch)?;
    }
    let want = Size::new(width, height);
    if scratch.size()? != want {
        opencv::imgproc::resize(scratch, grey, want, 0.0, 0.0, opencv::imgproc::INTER_AREA)?;
    } else {
        std::mem::swap(grey, scratch);
    }
    Ok(())
}

pub struct Perceiver {
    detector: DetectorKind,
    geometry: Geometry,
    band_px: (f64, f64),
    /// Rings are searched from this radius up (the next joint coming shows first there).
    far_from_px: f64,
    ring: ring::RingDetector,
    extractor: Option<FeatureExtractor>,
    keypoints: Option<keypoints::KeypointJointDetector>,
    hough: hough::HoughDetector,
    manhole: Option<manhole::ManholeClassifier>,
    flow: flow::VisualOdometry,
    /// Whether this frame's visual step is wanted (see [`Perceiver::want_visual_step`]).
    visual_step_wanted: bool,
    grey: Mat,
    work: Mat,
    undistort: Option<(Mat, Mat)>,
    centre_mask_frac: f64,
    min_coherence: f64,
    manhole_every: u32,
    frame_counter: u64,
    last_manhole_score: Option<f64>,
    times: PerceptionTimes,
}

#[derive(Debug, thiserror::Error)]
pub enum PerceptionError {
    #[error("model {model}: {message}")]
    Model { model: String, message: String },
    #[error("opencv: {0}")]
    OpenCv(#[from] opencv::Error),
    #[error("defect detector: {0}")]
    Defects(String),
}

impl Perceiver {
    pub fn new(
        profile: &Profile,
        model: Option<&Model>,
        detector: DetectorKind,
    ) -> Result<Perceiver, PerceptionError> {
        let cam = &profile.camera;
        let d = &profile.detection;
        if let Some(m) = model {
            m.check_compatible(profile)?;
        }
        let needs_features =
            detector == DetectorKind::Keypoints || model.is_some_and(|m| m.manhole.is_some());
        let extractor = if needs_features {
            let ext = model.map_or(d.features.extractor, |m| m.extractor);
            Some(FeatureExtractor::new(ext, d.features.max_features)?)
        } else {
            None
        };
        let keypoints = if detector == DetectorKind::Keypoints {
            let m = model.ok_or_else(|| PerceptionError::Model {
                model: "(none)".into(),
                message: "the keypoints detector needs a trained model (--model); train one with `pipescout train`".into(),
            })?;
            Some(keypoints::KeypointJointDetector::new(
                &d.keypoints,
                &m.joint_keypoints,
                m.extractor,
            ))
        } else {
            None
        };
        let manhole = model
            .and_then(|m| m.manhole.as_ref())
            .map(manhole::ManholeClassifier::new);
        let geometry = Geometry::for_profile(profile);
        let half_h = geometry.height as f64 / 2.0;
        let prior = model.and_then(|m| m.ring_prior.as_ref());
        let undistort = if d.features.undistort && cam.dist.iter().any(|v| *v != 0.0) {
            let s = geometry.width as f64 / cam.width as f64;
            let scaled = crate::profile::Camera {
                fx: cam.fx * s,
                fy: cam.fy * s,
                cx: cam.cx * s,
                cy: cam.cy * s,
                width: geometry.width as u32,
                height: geometry.height as u32,
                ..cam.clone()
            };
            Some(features::undistort_maps(&scaled)?)
        } else {
            None
        };
        let usual_centre = prior.map_or((geometry.width as f64 / 2.0, half_h), |p| {
            (
                geometry.width as f64 / 2.0 + p.centre_offset_frac[0] * half_h,
                half_h + p.centre_offset_frac[1] * half_h,
            )
        });
        let flow = flow::VisualOdometry::new(
            flow::FlowParams::default(),
            geometry.fy * geometry.radius_m,
            half_h,
            usual_centre,
        );
        Ok(Perceiver {
            detector,
            geometry,
            band_px: (d.ring.band_frac[0] * half_h, d.ring.band_frac[1] * half_h),
            far_from_px: ring_search_from(d.ring.band_frac[0], prior) * half_h,
            ring: ring::RingDetector::new(&d.ring).with_usual_centre(prior.map(|_| usual_centre)),
            extractor,
            keypoints,
            hough: hough::HoughDetector::new(&d.hough),
            manhole,
            flow,
            visual_step_wanted: true,
            grey: Mat::default(),
            work: Mat::default(),
            undistort,
            centre_mask_frac: d.features.centre_mask_frac,
            min_coherence: d.ring.min_coherence,
            manhole_every: d.manhole.every_n_frames,
            frame_counter: 0,
            last_manhole_score: None,
            times: PerceptionTimes::default(),
        })
    }

    /// Forget what earlier frames told the detectors (the next image is unrelated).
    pub fn reset(&mut self) {
        self.ring.reset();
        self.flow.reset();
        self.last_manhole_score = None;
        self.frame_counter = 0;
    }

    /// Whether the next frames' visual step is wanted. The estimator ignores it where wheel
    /// odometry is read (unless `estimator.visual_with_odometry`), and it is the costliest
    /// stage after the ring detector, so the survey turns it off for such frames. Off, the
    /// tracker forgets its previous frame: the first step after turning it on again is None,
    /// never a step across the frames it did not see.
    pub fn want_visual_step(&mut self, wanted: bool) {
        if !wanted {
            self.flow.reset();
        }
        self.visual_step_wanted = wanted;
    }

    pub fn geometry(&self) -> Geometry {
        self.geometry
    }

    pub fn band_px(&self) -> (f64, f64) {
        self.band_px
    }

    /// Time spent in each stage so far.
    pub fn times(&self) -> PerceptionTimes {
        self.times
    }

    /// Grey image at the working size (so intrinsics and thresholds apply).
    pub fn prepare(&mut self, image: &Mat) -> opencv::Result<&Mat> {
        to_working_grey(
            image,
            self.geometry.width,
            self.geometry.height,
            &mut self.work,
            &mut self.grey,
        )?;
        if let Some((m1, m2)) = &self.undistort {
            opencv::imgproc::remap(
                &self.grey,
                &mut self.work,
                m1,
                m2,
                opencv::imgproc::INTER_LINEAR,
                opencv::core::BORDER_CONSTANT,
                opencv::core::Scalar::default(),
            )?;
            std::mem::swap(&mut self.grey, &mut self.work);
        }
        Ok(&self.grey)
    }

    /// Features of the prepared image (centre-masked), when this perceiver uses any.
    fn features(&mut self) -> opencv::Result<Option<Features>> {
        match &mut self.extractor {
            Some(ext) => Ok(Some(ext.extract(&self.grey, self.centre_mask_frac)?)),
            None => Ok(None),
        }
    }

    pub fn perceive(&mut self, image: &Mat) -> Result<FramePerception, PerceptionError> {
        let t0 = Instant::now();
        self.prepare(image)?;
        let t1 = Instant::now();
        self.times.grey += t1 - t0;
        // A chamber fills many frames and its window spans ten: classifying every n-th frame
        // (and carrying the score between) halves the cost of features at n = 2. The paper's
        // keypoint detector needs features every frame.
        self.frame_counter += 1;
        let every = u64::from(self.manhole_every.max(1));
        let manhole_due = self.frame_counter % every == 1 || every == 1;
        let feats = if self.detector == DetectorKind::Keypoints
            || (self.manhole.is_some() && manhole_due)
        {
            self.features()?
        } else {
            None
        };
        let t2 = Instant::now();
        self.times.features += t2 - t1;
        let mut out = FramePerception::default();
        if let Some(f) = &feats {
            out.features_total = f.len();
        }
        match self.detector {
            DetectorKind::Ring => {
                // Search from well inside the band so the next ring is seen early (for
                // interpolation); only a ring inside the band counts as J_k.
                let (lo, hi) = self.band_px;
                let (mut near, mut far) =
                    self.ring
                        .detect_pair(&self.grey, self.far_from_px, lo, hi)?;
                for o in [&mut near, &mut far].into_iter().flatten() {
                    o.inside_ratio = ring::inside::inside_ratio(&self.grey, &o.circle)?;
                }
                out.ring = near;
                out.ring_far = far;
                out.apply_rings(&self.geometry, self.band_px, self.min_coherence);
            }
            DetectorKind::Keypoints => {
                if let (Some(det), Some(f)) = (&self.keypoints, &feats) {
                    let (w, h) = (self.geometry.width as f64, self.geometry.height as f64);
                    let r = det.detect(f, w, h);
                    out.joint = r.joint;
                    out.circle = r.circle;
                    out.features_kept = r.kept;
                }
            }
            DetectorKind::Hough => {
                let (lo, hi) = self.band_px;
                if let Some(c) = self.hough.detect(&self.grey, lo, hi)? {
                    out.circle = Some(c);
                    out.joint = true;
                }
            }
        }
        if let Some(c) = out.circle {
            if c.r > 1.0 {
                out.ring_distance_m = Some(self.geometry.fy * self.geometry.radius_m / c.r);
            }
        }
        let t3 = Instant::now();
        self.times.joint += t3 - t2;
        if let Some(m) = &self.manhole {
            if manhole_due {
                if let Some(f) = &feats {
                    self.last_manhole_score = Some(m.score(f, &self.grey)?);
                }
            }
            out.manhole_score = self.last_manhole_score;
        }
        let t4 = Instant::now();
        self.times.manhole += t4 - t3;
        let centre = out.ring.map(|o| (o.circle.cx, o.circle.cy));
        if self.visual_step_wanted {
            out.visual_step = self.flow.step(&self.grey, centre)?;
        }
        self.times.flow += t4.elapsed();
        Ok(out)
    }
}
