//! A defect's 3-D position from two views of it, as the SCR paper (Xiong et al., section 3):
//! Canny edges inside the defect's box, ORB keypoints on that edge image, Hamming matching
//! (ratio test and cross check), a RANSAC fundamental matrix, E = KᵀFK, `recoverPose`,
//! `triangulatePoints`; the unit translation is scaled by the distance the camera travelled
//! between the views, which makes the points metric. The defect's place is the median of the
//! triangulated inliers. Every way this can fail is a [`TwoViewFailure`]; there is no fallback
//! position.

use nalgebra::{Matrix3, Vector3};
use opencv::calib3d;
use opencv::core::{self, DMatch, KeyPoint, Mat, Point2f, Scalar, Vector};
use opencv::features2d::{BFMatcher, ORB};
use opencv::imgproc;
use opencv::prelude::*;

use super::{CameraModel, PixelBox};

/// Tuning of the two-view measurement. The defaults suit the 320×240 working frames.
#[derive(Debug, Clone, PartialEq)]
pub struct TwoViewParams {
    /// Canny hysteresis thresholds on the grey frame, when [`Self::canny_relative`] is off.
    pub canny_low: f64,
    pub canny_high: f64,
    /// Canny's thresholds follow the contrast inside the box: the high one is the
    /// [`Self::canny_percentile`] of the box's gradient magnitudes (never below
    /// [`Self::canny_min_high`]), the low one 0.4 of it. A defect 2 m ahead, in the lamp's
    /// fall-off, has a tenth of the contrast of one at 0.5 m; fixed thresholds see nothing.
    pub canny_relative: bool,
    pub canny_percentile: f64,
    /// Floor of the relative high threshold: below it a box is bare wall and sensor noise.
    pub canny_min_high: f64,
    /// Fewest edge pixels a box must hold to describe anything.
    pub min_edge_px: usize,
    /// ORB keypoints kept per view (inside the box).
    pub orb_features: i32,
    /// Lowe's ratio: a match is kept when its distance is below this fraction of the
    /// second-best candidate's.
    pub ratio: f32,
    /// RANSAC distance of a point to its epipolar line, pixels.
    pub ransac_px: f64,
    pub min_matches: usize,
    /// Fewest RANSAC inliers (and triangulated points in front of both cameras).
    pub min_inliers: usize,
    /// Rays of a point from the two views must differ by at least this median angle after the
    /// rotation is taken out, degrees: below it depth is noise (the camera barely moved, or
    /// moved straight at the defect).
    pub min_parallax_deg: f64,
    /// With no box in the second view, the first view's box grown by this fraction of its size
    /// on every side is searched (the defect grows and drifts outwards as the camera nears it).
    pub search_grow_frac: f64,
    /// Largest rotation between the views the robot can have made, degrees. A robot driving
    /// a straight pipe turns a degree or two over the distances triangulated from; a larger
    /// rotation out of E means the motion was not recovered (on a small wall patch rotation
    /// and translation trade off) and the position would be wrong, so it is refused.
    pub max_rotation_deg: f64,
    /// Refine matched keypoints to the sub-pixel corner (`cornerSubPix`) before fitting.
    pub subpixel: bool,
    /// Refine each match's second-view point by correlating the first view's patch around
    /// it a few pixels about the ORB match (sub-pixel, and along an edge, where a corner
    /// detector slides); a weak correlation keeps the ORB place.
    pub klt_refine: bool,
    /// With [`MotionModel::Translation`]: the camera's motion may point at most this far off
    /// its optical axis, forwards or backwards, degrees (a camera tilted in its mount).
    pub max_off_axis_deg: f64,
    /// What RANSAC fits to the matches (see [`MotionModel`]).
    pub model: MotionModel,
    /// Which matches the fundamental matrix is fitted to (see [`PoseSupport`]).
    pub pose_support: PoseSupport,
    /// How the box's points are matched between the views (see [`BoxMatching`]).
    pub matching: BoxMatching,
    /// [`BoxMatching::Epipolar`]: least normalised cross-correlation of a point's patch at
    /// its best place along the ray, and by how much it must beat any other peak there.
    pub epipolar_min_ncc: f64,
    pub epipolar_uniqueness: f64,
    /// One edge point per cell of this many pixels, at most `epipolar_points` of them.
    pub epipolar_cell_px: i32,
    pub epipolar_points: usize,
    /// Least |cos| between a point's gradient and its ray: along-ray texture locates it.
    pub epipolar_min_cos: f64,
    /// Depths searched along the ray, metres from the first camera.
    pub epipolar_near_m: f64,
    pub epipolar_far_m: f64,
    /// [`BoxMatching::Epipolar`]: the motion is fitted to Lucas–Kanade tracks of the whole
    /// frame's corners ([`super::motion::frame_flow`], at most `flow_corners` of them)
    /// rather than to ORB matches of the frame and the box.
    pub frame_flow: bool,
    pub flow_corners: i32,
    /// The bore's radius, metres, when known: the frame's tracks start where the pipe's
    /// wall predicts each point moves ([`super::motion::WallZoom`]). None: they start in
    /// place.
    pub bore_radius_m: Option<f64>,
    /// [`MotionModel::Translation`]: fit a small rotation of the camera (its sway) with the
    /// direction of travel ([`super::motion::fit_sway`]), each axis regularised towards none
    /// with this prior, degrees; refused above [`Self::max_rotation_deg`]. Off: R = I.
    pub sway: bool,
    pub sway_prior_deg: f64,
    /// Refuse a measurement whose direction of travel is too uncertain: its standard
    /// deviation (from the sway fit) moves the epipole by f·σ pixels, which moves a point
    /// r pixels from it by f·σ / r of its range; above this fraction (the box's median r)
    /// the data cannot give the range.
    pub max_range_sd_frac: f64,
    /// [`BoxMatching::Epipolar`] with frames between the views ([`measure_through`]): the
    /// motion is composed of steps of at most this many metres through them
    /// ([`super::chain`]); a pair no farther apart than this is one step.
    pub chain_step_m: f64,
    /// The frame's tracks that lie on a joint ring in view are dropped before the motion
    /// is fitted ([`super::motion::off_joint_ring`]); the ring is looked for with these
    /// parameters (the profile's `detection.ring`). None: every track is kept.
    pub joint_mask: Option<crate::profile::RingParams>,
}

/// How the box's points are put in correspondence.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BoxMatching {
    /// The direction of travel is fitted from the whole frame's ORB matches first; each edge
    /// point of the first view's box is then searched along its epipolar line in the second
    /// view by normalised cross-correlation ([`super::epipolar`]). Many more points than
    /// ORB finds inside a small box, each placed to a fraction of a pixel.
    Epipolar,
    /// The paper's: ORB keypoints on the box's edge image, Hamming matching (ratio test and
    /// cross check), each match refined by correlation.
    Orb,
}

/// The model RANSAC fits to the matches before E is decomposed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MotionModel {
    /// What the robot knows: between two frames a few decimetres apart it drives along the
    /// pipe without turning, so E = [t]× (R = I) and only the direction of travel (the
    /// epipole, 2 degrees of freedom) is fitted, by 2-point RANSAC and a least-squares refit
    /// on the inliers. The 5- and 7-point fits trade rotation against translation on the
    /// pipe's tunnel view (2–20° of rotation recovered where there is none, measured in
    /// docs/defects-geometry.md); this fit cannot.
    Translation,
    /// The paper's: a fundamental matrix (8-point RANSAC, 7 degrees of freedom), then
    /// E = KᵀFK.
    Fundamental,
    /// Nistér's five-point essential matrix with K known (5 degrees of freedom): the same E,
    /// fitted with the intrinsics used as constraints, which is better conditioned on the
    /// nearly flat patch of wall a defect's box covers.
    Essential,
}

/// The matches the camera's motion is estimated from. The defect's own position always
/// comes from the box's matches alone.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PoseSupport {
    /// Only the box's (the paper's way). A defect's box covers a small, nearly flat patch
    /// of wall: few points, narrow field, so rotation and translation trade off and F is
    /// poorly conditioned (measured in docs/defects-geometry.md).
    Box,
    /// The whole frame's edge features as well: the pipe wall around the defect spans the
    /// field of view and many depths, which pins the motion down.
    Frame,
}

impl Default for TwoViewParams {
    fn default() -> Self {
        TwoViewParams {
            canny_low: 40.0,
            canny_high: 120.0,
            canny_relative: true,
            canny_percentile: 0.85,
            canny_min_high: 12.0,
            min_edge_px: 30,
            orb_features: 500,
            ratio: 0.85,
            ransac_px: 1.0,
            min_matches: 15,
            min_inliers: 10,
            min_parallax_deg: 1.0,
            search_grow_frac: 0.6,
            max_rotation_deg: 2.0,
            subpixel: false,
            klt_refine: true,
            max_off_axis_deg: 25.0,
            model: MotionModel::Translation,
            pose_support: PoseSupport::Frame,
            matching: BoxMatching::Epipolar,
            epipolar_min_ncc: 0.85,
            epipolar_uniqueness: 0.03,
            epipolar_cell_px: 3,
            epipolar_points: 200,
            epipolar_min_cos: 0.5,
            epipolar_near_m: 0.15,
            epipolar_far_m: 8.0,
            frame_flow: true,
            flow_corners: 400,
            bore_radius_m: None,
            sway: true,
            sway_prior_deg: 0.5,
            max_range_sd_frac: 0.05,
            chain_step_m: 0.15,
            joint_mask: Some(crate::profile::RingParams::default()),
        }
    }
}

/// Why no position was measured.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TwoViewFailure {
    #[error("bad input: {0}")]
    BadInput(String),
    #[error("no distance travelled between the views ({travelled_m} m): the scale is unknown")]
    NoBaseline { travelled_m: f64 },
    #[error("too few edges in the box of view {view}: {found} edge pixels, need {needed}")]
    TooFewEdges {
        view: u8,
        found: usize,
        needed: usize,
    },
    #[error("too few matches between the views: {found}, need {needed}")]
    TooFewMatches { found: usize, needed: usize },
    #[error("too few inliers to the camera's motion: {found} of {matches} matches, need {needed}")]
    TooFewInliers {
        found: usize,
        matches: usize,
        needed: usize,
    },
    #[error("degenerate motion: {0}")]
    DegenerateMotion(String),
    #[error("the defect triangulates behind the camera: {in_front} of {total} points in front of both views, need {needed}")]
    BehindCamera {
        in_front: usize,
        total: usize,
        needed: usize,
    },
    #[error("OpenCV failed: {0}")]
    OpenCv(String),
}

impl From<opencv::Error> for TwoViewFailure {
    fn from(e: opencv::Error) -> Self {
        TwoViewFailure::OpenCv(e.to_string())
    }
}

/// One view of the defect: a grey 8-bit frame and, when the detector gave one, its box.
#[derive(Clone, Copy)]
pub struct View<'a> {
    pub grey: &'a Mat,
    pub bbox: Option<PixelBox>,
}

/// A measured defect position.
#[derive(Debug, Clone, PartialEq)]
pub struct DefectPosition {
    /// In the first view's camera frame (x right, y down, z forward), metres: the median of
    /// the triangulated points.
    pub position_m: Vector3<f64>,
    /// Camera to defect in the first view, metres.
    pub range_m: f64,
    /// The same point in the second view's camera frame, and its range there.
    pub position_second_m: Vector3<f64>,
    pub range_second_m: f64,
    /// Every triangulated inlier, first view's camera frame, metres.
    pub points_m: Vec<Vector3<f64>>,
    pub matches: usize,
    pub inliers: usize,
    /// The camera's motion from the first view to the second, in the first view's frame
    /// (unit; metric length is the distance travelled), and its rotation, degrees.
    pub motion_dir: Vector3<f64>,
    pub rotation_deg: f64,
    /// Median angle between a point's two rays once the rotation is removed, degrees.
    pub parallax_deg: f64,
    /// The range's relative standard deviation from the direction of travel's uncertainty
    /// alone (see [`TwoViewParams::max_range_sd_frac`]); NaN when the fit gives none.
    pub range_sd_frac: f64,
}

/// A frame taken on the way from the first view to the second, `from_first_m` metres after
/// the first (no box needed: only the camera's motion is fitted through it).
#[derive(Clone, Copy)]
pub struct Waypoint<'a> {
    pub grey: &'a Mat,
    pub from_first_m: f64,
}

/// Measure the defect boxed in `first` from it and `second`, taken `travelled_m` apart.
/// `second.bbox` may be None: the first box, grown, is searched there.
pub fn measure(
    first: View<'_>,
    second: View<'_>,
    cam: &CameraModel,
    travelled_m: f64,
    params: &TwoViewParams,
) -> Result<DefectPosition, TwoViewFailure> {
    measure_through((first, &[], second), cam, travelled_m, params)
}

/// [`measure`], with the frames taken between the two views (`between`, any order): with
/// [`BoxMatching::Epipolar`] the camera's motion is composed of steps through them
/// ([`super::chain`], [`TwoViewParams::chain_step_m`]); the ORB chain ignores them.
pub fn measure_through(
    (first, between, second): (View<'_>, &[Waypoint<'_>], View<'_>),
    cam: &CameraModel,
    travelled_m: f64,
    params: &TwoViewParams,
) -> Result<DefectPosition, TwoViewFailure> {
    check_baseline(travelled_m)?;
    let box1 = first
        .bbox
        .ok_or_else(|| TwoViewFailure::BadInput("the first view has no box".into()))?;
    check_frame(first.grey, "first")?;
    check_frame(second.grey, "second")?;
    match params.matching {
        BoxMatching::Orb => measure_orb(first, second, box1, cam, travelled_m, params),
        BoxMatching::Epipolar => {
            for w in between {
                check_frame(w.grey, "in-between")?;
                if w.grey.size()? != first.grey.size()? {
                    return Err(TwoViewFailure::BadInput(format!(
                        "a frame between the views ({} m after the first) is {}×{}, the first {}×{}",
                        w.from_first_m,
                        w.grey.cols(),
                        w.grey.rows(),
                        first.grey.cols(),
                        first.grey.rows()
                    )));
                }
            }
            measure_epipolar((first, between, second), box1, cam, (travelled_m, params))
        }
    }
}

/// The whole frame's ORB matches (undistorted pixels): what the motion is fitted to.
fn frame_matches(
    g1: &Mat,
    g2: &Mat,
    cam: &CameraModel,
    params: &TwoViewParams,
) -> Result<(Vec<Point2f>, Vec<Point2f>), TwoViewFailure> {
    let whole = |g: &Mat| PixelBox::new(0.0, 0.0, g.cols() as f64, g.rows() as f64);
    let f1 = box_features(g1, whole(g1), 1, params)?;
    let f2 = box_features(g2, whole(g2), 2, params)?;
    let (q1, q2) = mutual_matches(&f1, &f2, params.ratio)?;
    Ok((undistorted(&q1, cam)?, undistorted(&q2, cam)?))
}

/// The box's ORB matches (edge keypoints, Hamming, ratio and cross check), refined; pixels
/// as in the frames (not undistorted).
fn box_orb_matches(
    first: View<'_>,
    second: View<'_>,
    box1: PixelBox,
    params: &TwoViewParams,
) -> Result<(Vec<Point2f>, Vec<Point2f>), TwoViewFailure> {
    let (w, h) = (second.grey.cols(), second.grey.rows());
    let box2 = second
        .bbox
        .unwrap_or_else(|| box1.grown(params.search_grow_frac, w, h));
    let f1 = box_features(first.grey, box1, 1, params)?;
    let f2 = box_features(second.grey, box2, 2, params)?;
    let (p1, p2) = mutual_matches(&f1, &f2, params.ratio)?;
    let (p1, p2) = if params.subpixel {
        (refined(first.grey, &p1)?, refined(second.grey, &p2)?)
    } else {
        (p1, p2)
    };
    let p2 = if params.klt_refine {
        tracked(first.grey, second.grey, &p1, &p2)?
    } else {
        p2
    };
    Ok((p1, p2))
}

/// [`BoxMatching::Orb`]: the box's ORB matches, refined, then [`from_matches`].
fn measure_orb(
    first: View<'_>,
    second: View<'_>,
    box1: PixelBox,
    cam: &CameraModel,
    travelled_m: f64,
    params: &TwoViewParams,
) -> Result<DefectPosition, TwoViewFailure> {
    let (p1, p2) = box_orb_matches(first, second, box1, params)?;
    if p1.len() < params.min_matches {
        return Err(TwoViewFailure::TooFewMatches {
            found: p1.len(),
            needed: params.min_matches,
        });
    }
    let (p1, p2) = (undistorted(&p1, cam)?, undistorted(&p2, cam)?);
    let support = match params.pose_support {
        PoseSupport::Box => None,
        PoseSupport::Frame => Some(frame_matches(first.grey, second.grey, cam, params)?),
    };
    from_matches(&p1, &p2, support.as_ref(), cam, travelled_m, params)
}

/// [`BoxMatching::Epipolar`]: the direction of travel from the whole frame (and the box's
/// ORB matches), the box's edge points searched along their epipolar lines, triangulated
/// with that motion. Frames with lens distortion are undistorted first, so that epipolar
/// lines are straight.
fn measure_epipolar(
    (first, between, second): (View<'_>, &[Waypoint<'_>], View<'_>),
    box1: PixelBox,
    cam: &CameraModel,
    (travelled_m, params): (f64, &TwoViewParams),
) -> Result<DefectPosition, TwoViewFailure> {
    let lens = *cam;
    let (g1, cam) = undistorted_frame(first.grey, &lens)?;
    let (g2, _) = undistorted_frame(second.grey, &lens)?;
    let mut ways: Vec<&Waypoint<'_>> = between
        .iter()
        .filter(|w| w.from_first_m > 0.0 && w.from_first_m < travelled_m)
        .collect();
    ways.sort_by(|a, b| a.from_first_m.total_cmp(&b.from_first_m));
    let at_m: Vec<f64> = ways.iter().map(|w| w.from_first_m).collect();
    let stops = super::chain::stops(&at_m, travelled_m, params.chain_step_m);
    let f_pose = if stops.is_empty() {
        direct_motion(
            (&g1, first.bbox),
            (&g2, second.bbox),
            box1,
            &cam,
            (travelled_m, params),
        )?
    } else {
        // The route: the first view, every frame on the way, the second view; the plan
        // steps through the chosen stops (indices shifted past the first view).
        let mut frames: Vec<(&Mat, f64)> = vec![(&g1, 0.0)];
        frames.extend(ways.iter().map(|w| (w.grey, w.from_first_m)));
        frames.push((&g2, travelled_m));
        let mut plan: Vec<usize> = stops.iter().map(|i| i + 1).collect();
        plan.push(frames.len() - 1);
        let route = Route { frames, plan };
        chained_motion(&route, &lens, &cam, params)?
    };
    let (fitted_f, pose) = f_pose;
    // x₂ = R x₁ + t: the epipole of the second view is the image of −t.
    let d = -pose.t;
    let ep = super::epipolar::Epipolar::of(
        &cam,
        &d,
        travelled_m,
        params.epipolar_near_m,
        params.epipolar_far_m,
    )
    .ok_or_else(|| {
        TwoViewFailure::DegenerateMotion(format!(
            "the direction of travel ({:.2}, {:.2}, {:.2}) does not point into the view",
            d.x, d.y, d.z
        ))
    })?
    .rotated(&cam, &pose.r);
    let rect = box1.rect(g1.cols(), g1.rows());
    let canny = if params.canny_relative {
        relative_thresholds(&g1, rect, params)?
    } else {
        (params.canny_low, params.canny_high)
    };
    let (p1, p2) = super::epipolar::box_matches(&g1, &g2, box1, canny, &ep, params)?;
    if p1.len() < params.min_matches {
        return Err(TwoViewFailure::TooFewMatches {
            found: p1.len(),
            needed: params.min_matches,
        });
    }
    // The box's points lie on the epipolar lines of this motion by construction: they are
    // triangulated with it, not refitted (their own fit would follow their few errors).
    locate(&p1, &p2, &fitted_f, pose, &cam, travelled_m, params)
}

/// A frame with the lens's distortion taken out (epipolar lines straight), and the camera
/// that then describes it; a copy when there is none.
fn undistorted_frame(grey: &Mat, cam: &CameraModel) -> Result<(Mat, CameraModel), TwoViewFailure> {
    if !cam.distorted() {
        return Ok((grey.try_clone()?, *cam));
    }
    let k = cam.k_mat()?;
    let d = Mat::from_slice(&cam.dist)?;
    let mut out = Mat::default();
    calib3d::undistort(grey, &mut out, &k, &d, &k)?;
    let pinhole = CameraModel {
        dist: [0.0; 5],
        ..*cam
    };
    Ok((out, pinhole))
}

/// The motion between the two views fitted from them alone: the whole frame's ORB
/// matches and the box's (refined by correlation; on the pipe's repetitive wall few of the
/// frame's alone meet the 1 px threshold, measured), and with `frame_flow` the frame's
/// Lucas–Kanade tracks, which pin the direction down where they follow the wall. Returns
/// the fundamental matrix of the motion and the motion.
fn direct_motion(
    (g1, bbox1): (&Mat, Option<PixelBox>),
    (g2, bbox2): (&Mat, Option<PixelBox>),
    box1: PixelBox,
    cam: &CameraModel,
    (travelled_m, params): (f64, &TwoViewParams),
) -> Result<(Matrix3<f64>, Pose), TwoViewFailure> {
    let (mut s1, mut s2) = frame_matches(g1, g2, cam, params)?;
    let views = |g, b| View { grey: g, bbox: b };
    if let Ok((b1, b2)) = box_orb_matches(views(g1, bbox1), views(g2, bbox2), box1, params) {
        s1.extend(b1);
        s2.extend(b2);
    }
    if params.frame_flow {
        let zoom = params
            .bore_radius_m
            .and_then(|r| super::motion::WallZoom::of(cam, r, travelled_m));
        let flow = super::motion::frame_flow(g1, g2, params.flow_corners, zoom.as_ref())?;
        let (f1, f2) = match &params.joint_mask {
            Some(ring) => super::motion::off_joint_ring(g1, flow, ring)?,
            None => flow,
        };
        s1.extend(f1);
        s2.extend(f2);
    }
    let (fitted, pose) = translation_motion(&s1, &s2, cam, params)?;
    Ok((fitted.f, pose))
}

/// The frames a chained motion may step through: the first view, the frames kept on the
/// way and the second view, each with its distance from the first (ascending); the way
/// frames as taken (distorted), the two views already undistorted.
struct Route<'a> {
    frames: Vec<(&'a Mat, f64)>,
    /// Indices into `frames` of the planned stops, ascending, the second view last.
    plan: Vec<usize>,
}

/// How many other frames a step whose planned end cannot be fitted tries in its place.
const STEP_ALTERNATIVES: usize = 4;

/// The motion from the route's first view to its last, composed of steps
/// ([`super::chain`]): each fitted to the whole frame's Lucas–Kanade tracks (zoomed by the
/// wall's prediction for the step's length) as [`translation_motion`] fits a pair. A step
/// whose planned end gives no motion (a blurred or splashed frame, a wall with nothing to
/// track) ends instead at another frame on the way, the nearest to the planned stop first,
/// up to the stop after it; only when none fits does the pair fail, with the planned step's
/// reason.
fn chained_motion(
    route: &Route<'_>,
    lens: &CameraModel,
    cam: &CameraModel,
    params: &TwoViewParams,
) -> Result<(Matrix3<f64>, Pose), TwoViewFailure> {
    let frames = &route.frames;
    let last = frames.len() - 1;
    let mut ready: Vec<Option<Mat>> = (0..frames.len()).map(|_| None).collect();
    let mut steps = Vec::with_capacity(route.plan.len());
    let mut from = 0;
    while from < last {
        let next_after = |i: usize| route.plan.iter().copied().find(|&p| p > i);
        let planned = next_after(from).unwrap_or(last);
        let reach = next_after(planned).unwrap_or(last);
        let at = |i: usize| frames[i].1;
        let mut others: Vec<usize> = (from + 1..=reach).filter(|&i| i != planned).collect();
        others.sort_by(|a, b| {
            (at(*a) - at(planned))
                .abs()
                .total_cmp(&(at(*b) - at(planned)).abs())
        });
        others.truncate(STEP_ALTERNATIVES);
        let mut planned_failure = None;
        let mut taken = None;
        for to in std::iter::once(planned).chain(others) {
            for i in [from, to] {
                if ready[i].is_none() {
                    ready[i] = Some(route_frame(route, i, lens)?);
                }
            }
            let (Some(ga), Some(gb)) = (ready[from].as_ref(), ready[to].as_ref()) else {
                continue;
            };
            match chain_step(ga, gb, (at(from), at(to)), cam, params) {
                Ok(step) => {
                    taken = Some((to, step));
                    break;
                }
                Err(e) => {
                    planned_failure.get_or_insert(e);
                }
            }
        }
        match taken {
            Some((to, step)) => {
                steps.push(step);
                from = to;
            }
            None => {
                return Err(planned_failure.unwrap_or_else(|| {
                    TwoViewFailure::DegenerateMotion("no step on the way could be tried".into())
                }))
            }
        }
    }
    let (r, t, _, travel_sd_rad) = super::chain::compose(&steps).ok_or_else(|| {
        TwoViewFailure::DegenerateMotion("the steps between the views add up to no motion".into())
    })?;
    let ki = cam.k_inverse();
    Ok((
        ki.transpose() * skew(&t) * r * ki,
        Pose {
            r,
            t,
            parallax_deg: f64::NAN,
            travel_sd_rad,
        },
    ))
}

/// Frame `i` of the route as a step is fitted on it: the views as given, a frame on the
/// way undistorted.
fn route_frame(route: &Route<'_>, i: usize, lens: &CameraModel) -> Result<Mat, TwoViewFailure> {
    let g = route.frames[i].0;
    if i == 0 || i == route.frames.len() - 1 {
        Ok(g.try_clone()?)
    } else {
        Ok(undistorted_frame(g, lens)?.0)
    }
}

/// One step of a chain, from frame `ga` at `a_m` to `gb` at `b_m` (metres from the first
/// view).
fn chain_step(
    ga: &Mat,
    gb: &Mat,
    (a_m, b_m): (f64, f64),
    cam: &CameraModel,
    params: &TwoViewParams,
) -> Result<super::chain::StepMotion, TwoViewFailure> {
    let length_m = b_m - a_m;
    let zoom = params
        .bore_radius_m
        .and_then(|r| super::motion::WallZoom::of(cam, r, length_m));
    let flow = super::motion::frame_flow(ga, gb, params.flow_corners, zoom.as_ref())?;
    let (s1, s2) = match &params.joint_mask {
        Some(ring) => super::motion::off_joint_ring(ga, flow, ring)?,
        None => flow,
    };
    let (_, pose) = translation_motion(&s1, &s2, cam, params).map_err(|e| {
        TwoViewFailure::DegenerateMotion(format!(
            "the step {a_m:.3}–{b_m:.3} m on the way between the views: {e}"
        ))
    })?;
    Ok(super::chain::StepMotion {
        r: pose.r,
        t: pose.t,
        length_m,
        travel_sd_rad: pose.travel_sd_rad,
    })
}

/// The geometric half of [`measure`]: from the box's matched points (undistorted pixels,
/// first view and second) and, when given, more matches to fit the motion to, to the
/// defect's metric position.
pub fn from_matches(
    p1: &[Point2f],
    p2: &[Point2f],
    support: Option<&(Vec<Point2f>, Vec<Point2f>)>,
    cam: &CameraModel,
    travelled_m: f64,
    params: &TwoViewParams,
) -> Result<DefectPosition, TwoViewFailure> {
    check_baseline(travelled_m)?;
    let (mut s1, mut s2) = support.cloned().unwrap_or_default();
    s1.extend_from_slice(p1);
    s2.extend_from_slice(p2);
    let k = cam.k_mat()?;
    let (support, pose) = match params.model {
        MotionModel::Translation => translation_motion(&s1, &s2, cam, params)?,
        MotionModel::Fundamental | MotionModel::Essential => {
            let support = fundamental_inliers(&s1, &s2, cam, params)?;
            let pose = relative_pose(&support, cam, &k)?;
            (support, pose)
        }
    };
    locate(p1, p2, &support.f, pose, cam, travelled_m, params)
}

/// The box's matches that agree with the fitted motion (`f`, `pose`), triangulated and
/// scaled by the distance travelled: the defect's position.
fn locate(
    p1: &[Point2f],
    p2: &[Point2f],
    f: &Matrix3<f64>,
    mut pose: Pose,
    cam: &CameraModel,
    travelled_m: f64,
    params: &TwoViewParams,
) -> Result<DefectPosition, TwoViewFailure> {
    let matches = p1.len();
    let k = cam.k_mat()?;
    let inl = box_inliers(f, p1, p2, params)?;
    // The parallax that matters is the defect's own.
    pose.parallax_deg = median_parallax_deg(&inl, cam, &pose.r);
    let rotation_deg = rotation_angle_deg(&pose.r);
    if rotation_deg > params.max_rotation_deg {
        return Err(TwoViewFailure::DegenerateMotion(format!(
            "the recovered rotation {rotation_deg:.1}° exceeds {:.1}°: the motion is not \
             determined by these matches",
            params.max_rotation_deg
        )));
    }
    if pose.parallax_deg < params.min_parallax_deg {
        return Err(TwoViewFailure::DegenerateMotion(format!(
            "median parallax {:.2}° is below {:.2}°: too little motion across the rays",
            pose.parallax_deg, params.min_parallax_deg
        )));
    }
    let range_sd_frac = range_sd_from_travel(&inl, &pose, cam);
    if range_sd_frac > params.max_range_sd_frac {
        return Err(TwoViewFailure::DegenerateMotion(format!(
            "the direction of travel is known to {:.2}°, which leaves the range uncertain by \
             {:.1} % (at most {:.1} %)",
            pose.travel_sd_rad.to_degrees(),
            range_sd_frac * 100.0,
            params.max_range_sd_frac * 100.0
        )));
    }
    let points = triangulate(&inl, &k, &pose, travelled_m)?;
    if points.len() < params.min_inliers {
        return Err(TwoViewFailure::BehindCamera {
            in_front: points.len(),
            total: inl.p1.len(),
            needed: params.min_inliers,
        });
    }
    // The range is the median of the points' own ranges, along the median point's line of
    // sight: the median of the coordinates lies inside a curved wall (short by a few % at
    // 0.3–0.4 m, measured), each point's range does not.
    let range_m = median_of(points.iter().map(|p| p.norm()).collect());
    let position_m = median_point(&points).normalize() * range_m;
    let position_second_m = pose.r * position_m + pose.t * travelled_m;
    Ok(DefectPosition {
        range_m,
        position_m,
        range_second_m: position_second_m.norm(),
        position_second_m,
        matches,
        inliers: points.len(),
        points_m: points,
        // x2 = R x1 + t: the second camera's centre in the first frame is -Rᵀt.
        motion_dir: -(pose.r.transpose() * pose.t),
        rotation_deg,
        parallax_deg: pose.parallax_deg,
        range_sd_frac,
    })
}

/// The range's relative standard deviation from the direction of travel's: the epipole is
/// known to f·σ pixels, and a point r pixels from it (where it would show had the camera
/// only turned) is ranged to f·σ / r; r is the box inliers' median. NaN when the motion
/// carries no σ (a comparison with NaN refuses nothing).
fn range_sd_from_travel(inl: &Inliers, pose: &Pose, cam: &CameraModel) -> f64 {
    let ahead = -pose.t;
    if !(pose.travel_sd_rad.is_finite() && ahead.z > 1e-6) {
        return f64::NAN;
    }
    let km = Matrix3::new(cam.fx, 0.0, cam.cx, 0.0, cam.fy, cam.cy, 0.0, 0.0, 1.0);
    let h = km * pose.r * cam.k_inverse();
    let e = km * ahead / ahead.z;
    let radii: Vec<f64> = inl
        .p1
        .iter()
        .map(|p| {
            let q = h * Vector3::new(p.x as f64, p.y as f64, 1.0);
            (q.x / q.z - e.x).hypot(q.y / q.z - e.y)
        })
        .collect();
    let f_px = 0.5 * (cam.fx + cam.fy);
    f_px * pose.travel_sd_rad / median_of(radii).max(1.0)
}

fn check_baseline(travelled_m: f64) -> Result<(), TwoViewFailure> {
    if travelled_m.is_finite() && travelled_m > 0.0 {
        Ok(())
    } else {
        Err(TwoViewFailure::NoBaseline { travelled_m })
    }
}

fn check_frame(grey: &Mat, which: &str) -> Result<(), TwoViewFailure> {
    if grey.empty() || grey.typ() != core::CV_8UC1 {
        return Err(TwoViewFailure::BadInput(format!(
            "the {which} frame must be a grey 8-bit image (found type {}, {}×{})",
            grey.typ(),
            grey.cols(),
            grey.rows()
        )));
    }
    Ok(())
}

/// ORB keypoints and descriptors of the edge image inside a box (frame coordinates).
struct BoxFeatures {
    keypoints: Vector<KeyPoint>,
    descriptors: Mat,
}

fn box_features(
    grey: &Mat,
    bbox: PixelBox,
    view: u8,
    params: &TwoViewParams,
) -> Result<BoxFeatures, TwoViewFailure> {
    let (w, h) = (grey.cols(), grey.rows());
    let rect = bbox.rect(w, h);
    if rect.width < 8 || rect.height < 8 {
        return Err(TwoViewFailure::BadInput(format!(
            "the box of view {view} ({:.0},{:.0} {:.0}×{:.0} px) is not inside the {w}×{h} frame",
            bbox.x_px, bbox.y_px, bbox.w_px, bbox.h_px
        )));
    }
    // Edges of the whole frame, so the box's border cuts no edge short, then only those
    // inside the box: the descriptors describe the defect, not the wall around it.
    let (low, high) = if params.canny_relative {
        relative_thresholds(grey, rect, params)?
    } else {
        (params.canny_low, params.canny_high)
    };
    let mut edges_all = Mat::default();
    imgproc::canny(grey, &mut edges_all, low, high, 3, true)?;
    let mut mask = Mat::zeros(h, w, core::CV_8UC1)?.to_mat()?;
    imgproc::rectangle(&mut mask, rect, Scalar::all(255.0), -1, imgproc::LINE_8, 0)?;
    let mut edges = Mat::zeros(h, w, core::CV_8UC1)?.to_mat()?;
    edges_all.copy_to_masked(&mut edges, &mask)?;
    let found = core::count_non_zero(&edges)? as usize;
    if found < params.min_edge_px {
        return Err(TwoViewFailure::TooFewEdges {
            view,
            found,
            needed: params.min_edge_px,
        });
    }
    let mut orb = ORB::create(
        params.orb_features,
        1.2,
        6,
        15,
        0,
        2,
        opencv::features2d::ORB_ScoreType::HARRIS_SCORE,
        15,
        5,
    )?;
    let mut keypoints = Vector::new();
    let mut descriptors = Mat::default();
    // Keypoints where the edge image has corners (the paper's ORB on edges); described on
    // the lightly smoothed grey frame, whose patches tell one stretch of edge from another
    // far better than the binary edge image does.
    orb.detect(&edges, &mut keypoints, &mask)?;
    let mut smooth = Mat::default();
    imgproc::gaussian_blur_def(grey, &mut smooth, core::Size::new(3, 3), 0.8)?;
    orb.compute(&smooth, &mut keypoints, &mut descriptors)?;
    Ok(BoxFeatures {
        keypoints,
        descriptors,
    })
}

/// Canny thresholds from the gradient magnitudes inside `rect` (Sobel 3×3, L2, as Canny
/// computes them with `L2gradient`).
fn relative_thresholds(
    grey: &Mat,
    rect: core::Rect,
    params: &TwoViewParams,
) -> Result<(f64, f64), TwoViewFailure> {
    let roi = Mat::roi(grey, rect)?;
    let (mut dx, mut dy) = (Mat::default(), Mat::default());
    imgproc::sobel_def(&roi, &mut dx, core::CV_32F, 1, 0)?;
    imgproc::sobel_def(&roi, &mut dy, core::CV_32F, 0, 1)?;
    let mut mag = Mat::default();
    core::magnitude(&dx, &dy, &mut mag)?;
    let mut v: Vec<f32> = Vec::with_capacity((rect.width * rect.height) as usize);
    for r in 0..mag.rows() {
        v.extend_from_slice(mag.at_row::<f32>(r)?);
    }
    v.sort_by(f32::total_cmp);
    let at = ((v.len() as f64 - 1.0) * params.canny_percentile.clamp(0.0, 1.0)) as usize;
    let high = v
        .get(at)
        .map_or(0.0, |x| *x as f64)
        .max(params.canny_min_high);
    Ok((0.4 * high, high))
}

/// The second view's points refined by normalised cross-correlation of the first view's
/// patch around each point, searched a few pixels around the ORB match, the peak placed to
/// a fraction of a pixel by a parabola through it and its neighbours. (The defect grows
/// between the views, but about the patch's centre, so the peak stays there.)
fn tracked(
    first: &Mat,
    second: &Mat,
    p1: &[Point2f],
    p2: &[Point2f],
) -> Result<Vec<Point2f>, TwoViewFailure> {
    const HALF: i32 = 5;
    const SEARCH: i32 = 3;
    let (w1, h1, w2, h2) = (first.cols(), first.rows(), second.cols(), second.rows());
    let mut out = Vec::with_capacity(p2.len());
    for (a, b) in p1.iter().zip(p2) {
        let (ax, ay) = (a.x.round() as i32, a.y.round() as i32);
        let (bx, by) = (b.x.round() as i32, b.y.round() as i32);
        let r = HALF + SEARCH;
        let fits = ax >= HALF
            && ay >= HALF
            && ax + HALF < w1
            && ay + HALF < h1
            && bx >= r
            && by >= r
            && bx + r < w2
            && by + r < h2;
        if !fits {
            out.push(*b);
            continue;
        }
        let tpl = Mat::roi(
            first,
            core::Rect::new(ax - HALF, ay - HALF, 2 * HALF + 1, 2 * HALF + 1),
        )?;
        let area = Mat::roi(
            second,
            core::Rect::new(bx - r, by - r, 2 * r + 1, 2 * r + 1),
        )?;
        let mut score = Mat::default();
        imgproc::match_template_def(&area, &tpl, &mut score, imgproc::TM_CCOEFF_NORMED)?;
        let (mut best, mut at) = (f64::MIN, core::Point::new(0, 0));
        core::min_max_loc(
            &score,
            None,
            Some(&mut best),
            None,
            Some(&mut at),
            &core::no_array(),
        )?;
        let n = 2 * SEARCH;
        if best < 0.7 || at.x == 0 || at.y == 0 || at.x == n || at.y == n {
            // A weak or border peak: the ORB place is as good a guess.
            out.push(*b);
            continue;
        }
        let s = |x: i32, y: i32| score.at_2d::<f32>(y, x).map(|v| *v as f64);
        let peak = |m: f64, c: f64, p: f64| {
            let den = m - 2.0 * c + p;
            if den.abs() > 1e-9 {
                (0.5 * (m - p) / den).clamp(-0.5, 0.5)
            } else {
                0.0
            }
        };
        let dx = peak(s(at.x - 1, at.y)?, best, s(at.x + 1, at.y)?);
        let dy = peak(s(at.x, at.y - 1)?, best, s(at.x, at.y + 1)?);
        // The patch was cut at the rounded first point; carry its fraction over.
        let x = (bx - SEARCH + at.x) as f64 + dx + (a.x as f64 - ax as f64);
        let y = (by - SEARCH + at.y) as f64 + dy + (a.y as f64 - ay as f64);
        out.push(Point2f::new(x as f32, y as f32));
    }
    Ok(out)
}

/// Matches that pass the ratio test both ways and are each other's best (cross check), as
/// point pairs (first view, second view).
fn mutual_matches(
    a: &BoxFeatures,
    b: &BoxFeatures,
    ratio: f32,
) -> Result<(Vec<Point2f>, Vec<Point2f>), TwoViewFailure> {
    if a.keypoints.len() < 2 || b.keypoints.len() < 2 {
        return Ok((Vec::new(), Vec::new()));
    }
    let matcher = BFMatcher::create(core::NORM_HAMMING, false)?;
    let forward = ratio_matches(&matcher, &a.descriptors, &b.descriptors, ratio)?;
    let backward = ratio_matches(&matcher, &b.descriptors, &a.descriptors, ratio)?;
    let mut best_back = vec![None; b.keypoints.len()];
    for m in &backward {
        best_back[m.query_idx as usize] = Some(m.train_idx);
    }
    let (mut p1, mut p2) = (Vec::new(), Vec::new());
    for m in &forward {
        if best_back[m.train_idx as usize] == Some(m.query_idx) {
            p1.push(a.keypoints.get(m.query_idx as usize)?.pt());
            p2.push(b.keypoints.get(m.train_idx as usize)?.pt());
        }
    }
    Ok((p1, p2))
}

fn ratio_matches(
    matcher: &core::Ptr<BFMatcher>,
    query: &Mat,
    train: &Mat,
    ratio: f32,
) -> Result<Vec<DMatch>, TwoViewFailure> {
    let mut knn: Vector<Vector<DMatch>> = Vector::new();
    matcher.knn_train_match(query, train, &mut knn, 2, &core::no_array(), false)?;
    Ok(knn
        .iter()
        .filter_map(|pair| match (pair.get(0), pair.get(1)) {
            (Ok(m0), Ok(m1)) if m0.distance < ratio * m1.distance => Some(m0),
            (Ok(m0), Err(_)) => Some(m0),
            _ => None,
        })
        .collect())
}

/// Keypoints moved to the sub-pixel corner of the grey image near them: ORB places a
/// keypoint on its pyramid level's grid (up to 1.2⁵ px coarse), and at the box's few pixels
/// of parallax a pixel is a large share of the depth.
fn refined(grey: &Mat, points: &[Point2f]) -> Result<Vec<Point2f>, TwoViewFailure> {
    if points.is_empty() {
        return Ok(Vec::new());
    }
    let mut v: Vector<Point2f> = points.iter().copied().collect();
    let criteria = core::TermCriteria::new(
        core::TermCriteria_Type::COUNT as i32 | core::TermCriteria_Type::EPS as i32,
        20,
        0.01,
    )?;
    imgproc::corner_sub_pix(
        grey,
        &mut v,
        core::Size::new(3, 3),
        core::Size::new(-1, -1),
        criteria,
    )?;
    // A point that wandered off (no corner near it) keeps its ORB place.
    Ok(v.iter()
        .zip(points)
        .map(|(r, p)| {
            if (r.x - p.x).hypot(r.y - p.y) <= 2.0 {
                r
            } else {
                *p
            }
        })
        .collect())
}

/// Pixel points with the lens distortion removed (still in pixels, through the same K).
fn undistorted(points: &[Point2f], cam: &CameraModel) -> Result<Vec<Point2f>, TwoViewFailure> {
    if !cam.distorted() {
        return Ok(points.to_vec());
    }
    let k = cam.k_mat()?;
    let d = Mat::from_slice(&cam.dist)?;
    let src: Vector<Point2f> = points.iter().copied().collect();
    let mut dst: Vector<Point2f> = Vector::new();
    calib3d::undistort_points(&src, &mut dst, &k, &d, &core::no_array(), &k)?;
    Ok(dst.to_vec())
}

/// The points whose `keep` flag is set.
fn kept(points: &[Point2f], keep: &[bool]) -> Vec<Point2f> {
    points
        .iter()
        .zip(keep)
        .filter(|(_, k)| **k)
        .map(|(p, _)| *p)
        .collect()
}

/// At least `min_inliers` of the matches kept, or the typed failure that says how many.
fn enough_inliers(keep: &[bool], params: &TwoViewParams) -> Result<(), TwoViewFailure> {
    let found = keep.iter().filter(|k| **k).count();
    if found < params.min_inliers {
        return Err(TwoViewFailure::TooFewInliers {
            found,
            matches: keep.len(),
            needed: params.min_inliers,
        });
    }
    Ok(())
}

/// Matched points kept by the fundamental matrix's RANSAC, and that matrix.
struct Inliers {
    f: Matrix3<f64>,
    p1: Vec<Point2f>,
    p2: Vec<Point2f>,
}

fn fundamental_inliers(
    p1: &[Point2f],
    p2: &[Point2f],
    cam: &CameraModel,
    params: &TwoViewParams,
) -> Result<Inliers, TwoViewFailure> {
    let (v1, v2): (Vector<Point2f>, Vector<Point2f>) =
        (p1.iter().copied().collect(), p2.iter().copied().collect());
    let mut mask = Mat::default();
    // (`Translation` is fitted by `translation_pose`; asked here, F is the general model.)
    let f = match params.model {
        MotionModel::Fundamental | MotionModel::Translation => calib3d::find_fundamental_mat(
            &v1,
            &v2,
            calib3d::FM_RANSAC,
            params.ransac_px,
            0.999,
            2000,
            &mut mask,
        )?,
        MotionModel::Essential => {
            let k = cam.k_mat()?;
            let e = calib3d::find_essential_mat(
                &v1,
                &v2,
                &k,
                calib3d::RANSAC,
                0.999,
                params.ransac_px,
                2000,
                &mut mask,
            )?;
            if e.rows() != 3 || e.cols() != 3 {
                e
            } else {
                // F = K⁻ᵀ E K⁻¹, so that E = KᵀFK below gives this E back.
                let ki = cam.k_inverse();
                let f = ki.transpose() * mat3(&e)? * ki;
                Mat::from_slice_2d(&[
                    [f[(0, 0)], f[(0, 1)], f[(0, 2)]],
                    [f[(1, 0)], f[(1, 1)], f[(1, 2)]],
                    [f[(2, 0)], f[(2, 1)], f[(2, 2)]],
                ])?
            }
        }
    };
    if f.rows() != 3 || f.cols() != 3 {
        return Err(TwoViewFailure::DegenerateMotion(format!(
            "no unique fundamental matrix from {} matches",
            p1.len()
        )));
    }
    let keep: Vec<bool> = (0..p1.len())
        .map(|i| mask.at::<u8>(i as i32).map(|v| *v != 0))
        .collect::<Result<_, _>>()?;
    enough_inliers(&keep, params)?;
    let pick = |p: &[Point2f]| kept(p, &keep);
    let (q1, q2) = (pick(p1), pick(p2));
    // RANSAC's F is the best minimal sample's; the normalised 8-point fit to all of its
    // inliers is what their number buys (an order of magnitude in the pose, measured).
    let f = match params.model {
        MotionModel::Fundamental | MotionModel::Translation => {
            let (v1, v2): (Vector<Point2f>, Vector<Point2f>) =
                (q1.iter().copied().collect(), q2.iter().copied().collect());
            let refit = calib3d::find_fundamental_mat(
                &v1,
                &v2,
                calib3d::FM_8POINT,
                params.ransac_px,
                0.999,
                1,
                &mut core::no_array(),
            )?;
            if refit.rows() == 3 && refit.cols() == 3 {
                refit
            } else {
                f
            }
        }
        MotionModel::Essential => f,
    };
    Ok(Inliers {
        f: mat3(&f)?,
        p1: q1,
        p2: q2,
    })
}

/// The box's matches that agree with the fundamental matrix (Sampson distance within the
/// RANSAC threshold): the defect's own points, whatever supported the pose.
fn box_inliers(
    f: &Matrix3<f64>,
    p1: &[Point2f],
    p2: &[Point2f],
    params: &TwoViewParams,
) -> Result<Inliers, TwoViewFailure> {
    let (mut q1, mut q2) = (Vec::new(), Vec::new());
    for (a, b) in p1.iter().zip(p2) {
        let x1 = Vector3::new(a.x as f64, a.y as f64, 1.0);
        let x2 = Vector3::new(b.x as f64, b.y as f64, 1.0);
        let (fx1, ftx2) = (f * x1, f.transpose() * x2);
        let num = x2.dot(&fx1);
        let den = fx1.x * fx1.x + fx1.y * fx1.y + ftx2.x * ftx2.x + ftx2.y * ftx2.y;
        if den > 0.0 && num * num / den <= params.ransac_px * params.ransac_px {
            q1.push(*a);
            q2.push(*b);
        }
    }
    if q1.len() < params.min_inliers {
        return Err(TwoViewFailure::TooFewInliers {
            found: q1.len(),
            matches: p1.len(),
            needed: params.min_inliers,
        });
    }
    Ok(Inliers {
        f: *f,
        p1: q1,
        p2: q2,
    })
}

/// The second camera's pose relative to the first: x₂ = R x₁ + t, |t| = 1.
struct Pose {
    r: Matrix3<f64>,
    t: Vector3<f64>,
    parallax_deg: f64,
    /// Standard deviation of the direction of travel, radians (NaN: not estimated).
    travel_sd_rad: f64,
}

/// E = KᵀFK, decomposed by `recoverPose` (the one of four (R, t) that puts the points in
/// front of both cameras); then the parallax the motion gives these points.
fn relative_pose(inl: &Inliers, cam: &CameraModel, k: &Mat) -> Result<Pose, TwoViewFailure> {
    let km = Matrix3::new(cam.fx, 0.0, cam.cx, 0.0, cam.fy, cam.cy, 0.0, 0.0, 1.0);
    let e = km.transpose() * inl.f * km;
    let e_mat = Mat::from_slice_2d(&[
        [e[(0, 0)], e[(0, 1)], e[(0, 2)]],
        [e[(1, 0)], e[(1, 1)], e[(1, 2)]],
        [e[(2, 0)], e[(2, 1)], e[(2, 2)]],
    ])?;
    let (v1, v2): (Vector<Point2f>, Vector<Point2f>) = (
        inl.p1.iter().copied().collect(),
        inl.p2.iter().copied().collect(),
    );
    let (mut r, mut t, mut mask) = (Mat::default(), Mat::default(), Mat::default());
    let good = calib3d::recover_pose_estimated(&e_mat, &v1, &v2, k, &mut r, &mut t, &mut mask)?;
    if good == 0 {
        return Err(TwoViewFailure::DegenerateMotion(
            "no decomposition of E puts the points in front of both views".into(),
        ));
    }
    let r = mat3(&r)?;
    let t = Vector3::new(
        *t.at_2d::<f64>(0, 0)?,
        *t.at_2d::<f64>(1, 0)?,
        *t.at_2d::<f64>(2, 0)?,
    );
    if !(t.norm() > 0.5 && r.iter().all(|v| v.is_finite())) {
        return Err(TwoViewFailure::DegenerateMotion(
            "recoverPose gave no translation".into(),
        ));
    }
    let t = t.normalize();
    let parallax_deg = median_parallax_deg(inl, cam, &r);
    Ok(Pose {
        r,
        t,
        parallax_deg,
        travel_sd_rad: f64::NAN,
    })
}

/// The pure-translation motion (R = I) fitted to the matches: the direction t with
/// t · (a × b) = 0 for the inliers' rays a (first view) and b (second), by 2-point RANSAC
/// on the distance to the epipolar line in pixels, then the least-squares direction of all
/// inliers; its sign is the one that puts the points in front of both views.
fn translation_pose(
    p1: &[Point2f],
    p2: &[Point2f],
    cam: &CameraModel,
    params: &TwoViewParams,
) -> Result<(Inliers, Pose), TwoViewFailure> {
    let ki = cam.k_inverse();
    let ray = |p: &Point2f| ki * Vector3::new(p.x as f64, p.y as f64, 1.0);
    let rays: Vec<(Vector3<f64>, Vector3<f64>)> =
        p1.iter().zip(p2).map(|(a, b)| (ray(a), ray(b))).collect();
    let normals: Vec<Vector3<f64>> = rays.iter().map(|(a, b)| a.cross(b)).collect();
    let f_px = 0.5 * (cam.fx + cam.fy);
    // Distance of b from the epipolar line t × a, in pixels.
    let residual = |t: &Vector3<f64>, (a, b): &(Vector3<f64>, Vector3<f64>)| {
        let l = t.cross(a);
        let n = l.x.hypot(l.y);
        if n > 0.0 {
            (b.dot(&l) / b.z / n).abs() * f_px
        } else {
            f64::INFINITY
        }
    };
    let inliers_of = |t: &Vector3<f64>| -> Vec<bool> {
        rays.iter()
            .map(|r| residual(t, r) <= params.ransac_px)
            .collect()
    };
    let mut best: Option<(usize, Vec<bool>)> = None;
    // Deterministic sampling (time and chance are inputs): every pair of a spread subset.
    let n = rays.len();
    let step = (n / 60).max(1);
    for i in (0..n).step_by(step) {
        for j in (i + 1..n).step_by(step) {
            let t = normals[i].cross(&normals[j]);
            if t.norm() < 1e-12 {
                continue;
            }
            let keep = inliers_of(&t.normalize());
            let count = keep.iter().filter(|k| **k).count();
            if best.as_ref().is_none_or(|(c, _)| count > *c) {
                best = Some((count, keep));
            }
        }
    }
    let keep = best.map(|(_, k)| k).unwrap_or_default();
    let t = refit_direction(&normals, &keep).ok_or_else(|| {
        TwoViewFailure::DegenerateMotion(format!(
            "no direction of travel fits {} matches",
            p1.len()
        ))
    })?;
    // One more round on the refitted direction's inliers.
    let keep = inliers_of(&t);
    let t = refit_direction(&normals, &keep).unwrap_or(t);
    let keep = inliers_of(&t);
    enough_inliers(&keep, params)?;
    let d = travel_sign(&rays, &keep, t);
    let off_axis = d.z.abs().clamp(0.0, 1.0).acos().to_degrees();
    if off_axis > params.max_off_axis_deg {
        return Err(TwoViewFailure::DegenerateMotion(format!(
            "the direction of travel is {off_axis:.1}° off the optical axis (at most {:.1}°): \
             the matches do not show the robot driving along the pipe",
            params.max_off_axis_deg
        )));
    }
    let pick = |p: &[Point2f]| kept(p, &keep);
    // x₂ = x₁ − d·b: the camera moved by d, so the scene moved by −d in its frame.
    let tx = skew(&(-d));
    let f = ki.transpose() * tx * ki;
    let inl = Inliers {
        f,
        p1: pick(p1),
        p2: pick(p2),
    };
    let r = Matrix3::identity();
    let parallax_deg = median_parallax_deg(&inl, cam, &r);
    Ok((
        inl,
        Pose {
            r,
            t: -d,
            parallax_deg,
            travel_sd_rad: f64::NAN,
        },
    ))
}

/// [`MotionModel::Translation`]'s fit: the pure translation, then, with
/// [`TwoViewParams::sway`], the camera's small rotation fitted with the direction.
fn translation_motion(
    p1: &[Point2f],
    p2: &[Point2f],
    cam: &CameraModel,
    params: &TwoViewParams,
) -> Result<(Inliers, Pose), TwoViewFailure> {
    let (inl, pose) = translation_pose(p1, p2, cam, params)?;
    if !params.sway {
        return Ok((inl, pose));
    }
    let fit = super::motion::fit_sway(p1, p2, cam, pose.t, params);
    enough_inliers(&fit.keep, params)?;
    let ki = cam.k_inverse();
    let inl = Inliers {
        f: ki.transpose() * skew(&fit.t) * fit.r * ki,
        p1: kept(p1, &fit.keep),
        p2: kept(p2, &fit.keep),
    };
    let parallax_deg = median_parallax_deg(&inl, cam, &fit.r);
    Ok((
        inl,
        Pose {
            r: fit.r,
            t: fit.t,
            parallax_deg,
            travel_sd_rad: fit.travel_sd_rad,
        },
    ))
}

/// The unit vector closest to perpendicular to every kept normal (least squares: the
/// smallest eigenvector of Σ n nᵀ over normalised normals).
fn refit_direction(normals: &[Vector3<f64>], keep: &[bool]) -> Option<Vector3<f64>> {
    let mut m = Matrix3::zeros();
    let mut used = 0;
    for (n, _) in normals.iter().zip(keep).filter(|(_, k)| **k) {
        let len = n.norm();
        if len > 1e-12 {
            let u = n / len;
            m += u * u.transpose();
            used += 1;
        }
    }
    if used < 2 {
        return None;
    }
    let eig = m.symmetric_eigen();
    let (i, _) = eig
        .eigenvalues
        .iter()
        .enumerate()
        .min_by(|a, b| a.1.total_cmp(b.1))?;
    Some(eig.eigenvectors.column(i).normalize())
}

/// The direction the camera moved, ±t: the sign under which most inliers lie in front of
/// both views (x₂ = x₁ − d, each ray solved for its depth by least squares).
fn travel_sign(
    rays: &[(Vector3<f64>, Vector3<f64>)],
    keep: &[bool],
    t: Vector3<f64>,
) -> Vector3<f64> {
    let in_front = |d: Vector3<f64>| {
        rays.iter()
            .zip(keep)
            .filter(|(_, k)| **k)
            .filter(|((a, b), _)| {
                // λ a − μ b = d (the point at λ a in view 1 is μ b from the second centre).
                let m = nalgebra::Matrix3x2::from_columns(&[*a, -*b]);
                let Some(inv) = (m.transpose() * m).try_inverse() else {
                    return false;
                };
                let x = inv * m.transpose() * d;
                x[0] > 0.0 && x[1] > 0.0
            })
            .count()
    };
    if in_front(t) >= in_front(-t) {
        t
    } else {
        -t
    }
}

fn skew(v: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -v.z, v.y, v.z, 0.0, -v.x, -v.y, v.x, 0.0)
}

/// Median angle between each point's ray in the second view and its first-view ray rotated
/// into the second view: the angle that carries depth.
fn median_parallax_deg(inl: &Inliers, cam: &CameraModel, r: &Matrix3<f64>) -> f64 {
    let ray = |p: &Point2f| {
        Vector3::new(
            (p.x as f64 - cam.cx) / cam.fx,
            (p.y as f64 - cam.cy) / cam.fy,
            1.0,
        )
        .normalize()
    };
    let mut angles: Vec<f64> = inl
        .p1
        .iter()
        .zip(&inl.p2)
        .map(|(a, b)| (r * ray(a)).angle(&ray(b)).to_degrees())
        .collect();
    angles.sort_by(f64::total_cmp);
    angles.get(angles.len() / 2).copied().unwrap_or(0.0)
}

/// Triangulated inliers in the first view's frame, metres (the unit baseline scaled by the
/// distance travelled), keeping those in front of both cameras.
fn triangulate(
    inl: &Inliers,
    k: &Mat,
    pose: &Pose,
    travelled_m: f64,
) -> Result<Vec<Vector3<f64>>, TwoViewFailure> {
    let km = mat3(k)?;
    let p1 = km * nalgebra::Matrix3x4::identity();
    let mut rt = nalgebra::Matrix3x4::zeros();
    rt.fixed_view_mut::<3, 3>(0, 0).copy_from(&pose.r);
    rt.fixed_view_mut::<3, 1>(0, 3).copy_from(&pose.t);
    let p2 = km * rt;
    let to_mat = |p: &nalgebra::Matrix3x4<f64>| -> opencv::Result<Mat> {
        let rows: Vec<[f64; 4]> = (0..3)
            .map(|r| [p[(r, 0)], p[(r, 1)], p[(r, 2)], p[(r, 3)]])
            .collect();
        Mat::from_slice_2d(&rows)
    };
    let (v1, v2): (Vector<Point2f>, Vector<Point2f>) = (
        inl.p1.iter().copied().collect(),
        inl.p2.iter().copied().collect(),
    );
    let mut hom = Mat::default();
    calib3d::triangulate_points(&to_mat(&p1)?, &to_mat(&p2)?, &v1, &v2, &mut hom)?;
    let mut hom64 = Mat::default();
    hom.convert_to(&mut hom64, core::CV_64F, 1.0, 0.0)?;
    let mut out = Vec::with_capacity(inl.p1.len());
    for i in 0..hom64.cols() {
        let w = *hom64.at_2d::<f64>(3, i)?;
        if w.abs() < 1e-12 {
            continue;
        }
        let x = Vector3::new(
            *hom64.at_2d::<f64>(0, i)? / w,
            *hom64.at_2d::<f64>(1, i)? / w,
            *hom64.at_2d::<f64>(2, i)? / w,
        );
        let in_second = pose.r * x + pose.t;
        if x.z > 0.0 && in_second.z > 0.0 && x.iter().all(|v| v.is_finite()) {
            out.push(x * travelled_m);
        }
    }
    Ok(out)
}

fn mat3(m: &Mat) -> Result<Matrix3<f64>, TwoViewFailure> {
    let mut out = Matrix3::zeros();
    for r in 0..3 {
        for c in 0..3 {
            out[(r, c)] = *m.at_2d::<f64>(r as i32, c as i32)?;
        }
    }
    Ok(out)
}

fn median_point(points: &[Vector3<f64>]) -> Vector3<f64> {
    let med = |axis: usize| median_of(points.iter().map(|p| p[axis]).collect());
    Vector3::new(med(0), med(1), med(2))
}

/// The median (the upper one of an even count); NaN of nothing.
fn median_of(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v.get(v.len() / 2).copied().unwrap_or(f64::NAN)
}

fn rotation_angle_deg(r: &Matrix3<f64>) -> f64 {
    ((r.trace() - 1.0) / 2.0)
        .clamp(-1.0, 1.0)
        .acos()
        .to_degrees()
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_distr::{Distribution, Normal};

    const CAM: CameraModel = super::super::TEST_CAM;

    fn project(p: &Vector3<f64>, noise: &mut impl FnMut() -> f64) -> Point2f {
        Point2f::new(
            (CAM.cx + CAM.fx * p.x / p.z + noise()) as f32,
            (CAM.cy + CAM.fy * p.y / p.z + noise()) as f32,
        )
    }

    /// Points on a pipe wall of radius 0.225 m around the camera's axis, within `arc` of
    /// `clock` and `half_len_m` of `z_m`, seen from z = 0 and from z = `travelled_m`.
    /// A patch of the wall: clock angle ± `arc` (radians), chainage `z_m` ± `half_len_m`.
    struct Patch {
        clock_rad: f64,
        arc: f64,
        z_m: f64,
        half_len_m: f64,
    }

    fn patch(clock_rad: f64, arc: f64, z_m: f64, half_len_m: f64) -> Patch {
        Patch {
            clock_rad,
            arc,
            z_m,
            half_len_m,
        }
    }

    fn wall_pairs(
        rng: &mut impl Rng,
        n: usize,
        patch: Patch,
        travelled_m: f64,
        noise_px: f64,
    ) -> (Vec<Point2f>, Vec<Point2f>, Vector3<f64>) {
        let normal = Normal::new(0.0, noise_px.max(1e-12)).unwrap();
        let mut r2 = rand_chacha::ChaCha8Rng::seed_from_u64(rng.gen());
        let mut noise = move || normal.sample(&mut r2);
        let (mut a, mut b, mut truth) = (Vec::new(), Vec::new(), Vec::new());
        for _ in 0..n {
            let c = patch.clock_rad + rng.gen_range(-patch.arc..patch.arc);
            let p = Vector3::new(
                0.225 * c.sin(),
                -0.225 * c.cos(),
                patch.z_m + rng.gen_range(-patch.half_len_m..patch.half_len_m),
            );
            truth.push(p);
            a.push(project(&p, &mut noise));
            b.push(project(
                &(p - Vector3::new(0.0, 0.0, travelled_m)),
                &mut noise,
            ));
        }
        // What the median of the measured points should be: the median of the true ones.
        (a, b, median_point(&truth))
    }

    /// With exact-enough correspondences the chain F → E → pose → triangulation → scale is
    /// right: what limits the measurement on images is the features, not the geometry.
    #[test]
    fn matches_to_a_tenth_of_a_pixel_give_the_range_within_3_percent() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        for (z_m, travelled_m) in [(0.5, 0.1), (1.0, 0.2), (2.0, 0.4)] {
            let (p1, p2, centre) =
                wall_pairs(&mut rng, 60, patch(1.0, 0.3, z_m, 0.1), travelled_m, 0.1);
            // The rest of the wall, all round and at many depths: the motion's support.
            let (mut s1, mut s2) = (Vec::new(), Vec::new());
            for k in 0..12 {
                let around = patch(k as f64 * 0.52, 0.25, 0.6 + 0.2 * k as f64, 0.3);
                let (a, b, _) = wall_pairs(&mut rng, 15, around, travelled_m, 0.1);
                s1.extend(a);
                s2.extend(b);
            }
            let got = from_matches(
                &p1,
                &p2,
                Some(&(s1, s2)),
                &CAM,
                travelled_m,
                &TwoViewParams::default(),
            )
            .unwrap();
            let err = (got.range_m / centre.norm() - 1.0).abs();
            assert!(
                err < 0.03,
                "z {z_m}: range {} vs {} ({got:?})",
                got.range_m,
                centre.norm()
            );
            assert!(got.rotation_deg < 1.0, "{got:?}");
            assert!(got.motion_dir.z > 0.99, "{got:?}");
        }
    }

    #[test]
    fn no_distance_travelled_or_too_few_points_is_a_typed_failure() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(6);
        let (p1, p2, _) = wall_pairs(&mut rng, 40, patch(1.0, 0.3, 0.8, 0.1), 0.1, 0.1);
        let p = TwoViewParams::default();
        assert!(matches!(
            from_matches(&p1, &p2, None, &CAM, 0.0, &p),
            Err(TwoViewFailure::NoBaseline { .. })
        ));
        assert!(matches!(
            from_matches(&p1[..6], &p2[..6], None, &CAM, 0.1, &p),
            Err(TwoViewFailure::TooFewInliers { .. }) | Err(TwoViewFailure::DegenerateMotion(_))
        ));
        // The camera did not move at all (the same points twice): no parallax.
        let still = from_matches(&p1, &p1, None, &CAM, 0.1, &p);
        assert!(
            matches!(still, Err(TwoViewFailure::DegenerateMotion(_))),
            "{still:?}"
        );
    }
}
