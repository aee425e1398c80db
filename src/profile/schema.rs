//! The profile's data types, their defaults and their semantic checks. Serde does the shape
//! (types, unknown keys); [`Profile::validate`] does the meaning (ranges, order, references).

use super::arm::{ArmConfig, CleaningConfig};
// One `invalid` and one range check for every section (hardware, arm, cleaning too).
use super::hardware::{invalid, range as in_range, HardwareConfig};
use super::keys::KeyConfig;
use serde::{Deserialize, Serialize};

/// A semantic problem found after parsing, with the dotted key path it concerns
/// (`pipe.joint_spacing_m`, `manholes[2].chainage_m`), located later in the text.
#[derive(Debug, Clone, PartialEq)]
pub struct Invalid {
    pub key: String,
    pub message: String,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Profile {
    pub pipe: Pipe,
    pub manholes: Vec<Manhole>,
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub segments: Vec<Segment>,
    pub camera: Camera,
    #[serde(default)]
    pub detection: Detection,
    #[serde(default)]
    pub estimator: EstimatorParams,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub synth: Option<SynthParams>,
    #[serde(default)]
    pub hardware: HardwareConfig,
    /// The arm's links and base position in the pipe, and the tool's wall margin.
    #[serde(default)]
    pub arm: ArmConfig,
    /// The cleaning workflow: tool ↔ defect classes, pressing, approach speeds.
    #[serde(default)]
    pub cleaning: CleaningConfig,
    /// Console key bindings (docs/tui.md): only the keys named change. Plain key names,
    /// parsed and checked for clashes here with the rest ([`super::keys`]).
    #[serde(default, skip_serializing_if = "KeyConfig::is_default")]
    pub keys: KeyConfig,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Pipe {
    pub name: String,
    pub diameter_mm: f64,
    /// L, the distance between pipe joints. When absent the estimator learns it from odometry.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub joint_spacing_m: Option<f64>,
    pub length_m: f64,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub material: Option<String>,
    /// Direction of flow relative to the survey: "with" (downstream survey) or "against".
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub flow: Option<FlowDirection>,
    /// Where the survey starts when it does not start at the first manhole.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub start_chainage_m: Option<f64>,
    /// The map coordinate system of the manholes' `easting` / `northing`, as `EPSG:N`
    /// (reports' GeoJSON names it so GIS places the pipe).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub crs: Option<String>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FlowDirection {
    With,
    Against,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Manhole {
    pub id: String,
    pub chainage_m: f64,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub easting: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub northing: Option<f64>,
    /// Cover-to-invert depth, for the report.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub depth_m: Option<f64>,
}

/// Per-segment overrides between two consecutive manholes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Segment {
    pub from: String,
    pub to: String,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub joint_spacing_m: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub diameter_mm: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub material: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub flow: Option<FlowDirection>,
    /// Distance from the upstream manhole's chainage to the segment's first joint, m, when
    /// known (the chamber wall, a rocker pipe or a cut pipe put it anywhere, not at L).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub first_joint_m: Option<f64>,
    /// Every joint of the segment, as chainages (from an earlier survey of it), in order.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub joints_m: Option<Vec<f64>>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Camera {
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    #[serde(default)]
    pub dist: [f64; 5],
    /// Where the camera sits off the pipe's axis, [right, below] in metres (camera frame:
    /// x right, y down); default on the axis. A defect's intrusion into the bore is measured
    /// from the axis, so a camera 3 cm under it would otherwise read 3 cm of intrusion into
    /// the crown's defects. Must lie inside the bore.
    #[serde(default)]
    pub mount_offset_m: [f64; 2],
    /// Image size the intrinsics were calibrated at; frames of another size are rescaled.
    /// When the profile gives no size, the intrinsics are taken to be the frames' own, and
    /// the size is the frames' (see [`Profile::adopting_frame_size`]); 320 × 240 until then.
    #[serde(default = "default_width")]
    pub width: u32,
    #[serde(default = "default_height")]
    pub height: u32,
    /// Whether the profile gave `width` or `height` (set when the profile is read).
    #[serde(skip)]
    pub size_given: bool,
}
fn default_width() -> u32 {
    320
}
fn default_height() -> u32 {
    240
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum DetectorKind {
    /// The product's detector: angular coherence of radial edges (survives a change of pipe look).
    #[default]
    Ring,
    /// The paper's bag-of-keypoints detector (Algorithm 1), as published.
    Keypoints,
    /// The baseline: OpenCV Hough circles.
    Hough,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum Extractor {
    Kaze,
    #[default]
    Orb,
    Akaze,
    Sift,
}

impl Extractor {
    pub fn name(self) -> &'static str {
        match self {
            Extractor::Kaze => "kaze",
            Extractor::Orb => "orb",
            Extractor::Akaze => "akaze",
            Extractor::Sift => "sift",
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Detection {
    pub detector: DetectorKind,
    /// Frames wider than this are analysed scaled down to it (0: at the camera's size).
    pub working_width: u32,
    pub features: FeatureParams,
    pub keypoints: KeypointParams,
    pub window: WindowParams,
    pub ring: RingParams,
    pub manhole: ManholeParams,
    pub hough: HoughParams,
}

impl Default for Detection {
    fn default() -> Self {
        Detection {
            detector: DetectorKind::default(),
            working_width: 320,
            features: FeatureParams::default(),
            keypoints: KeypointParams::default(),
            window: WindowParams::default(),
            ring: RingParams::default(),
            manhole: ManholeParams::default(),
            hough: HoughParams::default(),
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FeatureParams {
    pub extractor: Extractor,
    pub max_features: u32,
    /// The centre mask M: features closer than this fraction of the half-diagonal to the
    /// image centre are dropped (the dark far pipe holds no joints).
    pub centre_mask_frac: f64,
    pub undistort: bool,
}
impl Default for FeatureParams {
    fn default() -> Self {
        FeatureParams {
            extractor: Extractor::Orb,
            max_features: 300,
            centre_mask_frac: 0.12,
            undistort: false,
        }
    }
}

/// Algorithm 1 of Evans et al.: β, γ, δ1, δ2 and the number of K-means joint keypoints.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct KeypointParams {
    /// β: maximum descriptor distance to the nearest joint keypoint (in the extractor's metric).
    pub beta: f64,
    /// γ: minimum number of kept features to try a circle fit.
    pub gamma: u32,
    /// δ1: maximum distance of the fitted centre from the image centre, pixels at 320 wide.
    pub delta1_px: f64,
    /// δ2: allowed fitted radius range, pixels at 320 wide.
    pub delta2_px: [f64; 2],
    /// K of the K-means joint keypoints.
    pub clusters: u32,
}
impl Default for KeypointParams {
    fn default() -> Self {
        KeypointParams {
            beta: 0.35,
            gamma: 6,
            delta1_px: 40.0,
            delta2_px: [20.0, 150.0],
            clusters: 32,
        }
    }
}

/// Algorithm 2 of Evans et al.: the windowed detector with hysteresis.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct WindowParams {
    /// n_w: window length in frames.
    pub n_w: u32,
    /// ζ: raise when more than ζ detections in the window...
    pub zeta: u32,
    /// η1, η2: ...and the centre / radius variances are at most these (px²).
    pub eta1: f64,
    pub eta2: f64,
    /// κ: lower when at most κ detections remain in the window...
    pub kappa: u32,
    /// λ1, λ2: ...or both variances reach these (px²).
    pub lambda1: f64,
    pub lambda2: f64,
}
impl Default for WindowParams {
    fn default() -> Self {
        WindowParams {
            n_w: 6,
            zeta: 2,
            eta1: 400.0,
            eta2: 2500.0,
            kappa: 0,
            lambda1: 900.0,
            lambda2: 6400.0,
        }
    }
}

/// The ring detector: a joint is a circle about the pipe axis that is coherent in angle.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RingParams {
    /// Angular sectors in the polar unwrap.
    pub sectors: u32,
    /// Minimum fraction of sectors that agree on an edge at the ring's radius.
    pub min_coherence: f64,
    /// Minimum contrast of the ring against the wall's own radial variation (robust z-score).
    pub min_contrast: f64,
    /// Radius band, as fractions of the image half-height, where a joint is counted.
    pub band_frac: [f64; 2],
    /// The accept test: how many rings as strong as the one claimed wall texture alone may
    /// produce in a frame, over every centre, radius and polarity tried (the number of
    /// false alarms; smaller is stricter).
    pub max_false_alarms: f64,
    /// How many centres, proposed by the image's edges, are searched for rings each frame
    /// (besides the last ring's centre).
    pub centre_proposals: u32,
}
impl Default for RingParams {
    fn default() -> Self {
        RingParams {
            sectors: 32,
            min_coherence: 0.35,
            min_contrast: 3.0,
            band_frac: [0.45, 0.95],
            max_false_alarms: 0.01,
            centre_proposals: 3,
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ManholeParams {
    /// Visual words in the bag-of-words vocabulary.
    pub vocabulary: u32,
    /// Window length (frames) and the number of positive frames needed to raise / keep.
    pub n_w: u32,
    pub raise: u32,
    pub lower: u32,
    /// A recognised manhole snaps the estimate only if it lies within this distance of it.
    pub snap_tolerance_m: f64,
    /// SVM soft-margin C.
    pub svm_c: f64,
    /// How far before a manhole's chainage the camera typically is when the classifier's
    /// window rises (the camera starts to look into the chamber), and how much that varies
    /// (chamber sizes, the classifier): with `lead_sd_m` the rise's likelihood is a normal
    /// about there. `tune` measures both on runs with truth. Without `lead_sd_m` (a
    /// classifier nobody measured, which may rise anywhere from 0.5 m to 3 m before a
    /// manhole: docs/accuracy.md) a rise is equally likely anywhere from `lead_max_m`
    /// before the manhole to its far mouth.
    pub lead_m: f64,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub lead_sd_m: Option<f64>,
    /// The furthest before a manhole's chainage that its chamber may be recognised. An
    /// estimate this close to the manhole is kept at the recognition, not snapped.
    pub lead_max_m: f64,
    /// Classify every n-th frame (the score carries over between). 2 by default: a
    /// chamber fills dozens of frames, while ORB and the word search were 30 % of a
    /// survey's time at 320×240 (docs/performance.md, eleventh session).
    pub every_n_frames: u32,
}
impl Default for ManholeParams {
    fn default() -> Self {
        ManholeParams {
            vocabulary: 64,
            n_w: 10,
            raise: 7,
            lower: 2,
            snap_tolerance_m: 2.5,
            svm_c: 1.0,
            lead_m: 0.7,
            lead_sd_m: None,
            lead_max_m: 3.5,
            every_n_frames: 2,
        }
    }
}

/// OpenCV HoughCircles: the baseline of the paper's Table 1.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct HoughParams {
    /// Canny upper threshold (the "edge threshold").
    pub param1: f64,
    /// Accumulator threshold (lower is more sensitive).
    pub param2: f64,
    pub dp: f64,
}
impl Default for HoughParams {
    fn default() -> Self {
        HoughParams {
            param1: 100.0,
            param2: 40.0,
            dp: 1.5,
        }
    }
}

/// The localization model (src/estimate): a particle filter over the pipe's landmarks.
/// Each figure is a physical spread or rate, not a threshold tuned to one pipe.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EstimatorParams {
    /// Hypotheses the filter keeps.
    pub particles: u32,
    /// Top speed of the robot, m/s (vision only: bounds the speed hypotheses).
    pub max_speed_m_s: f64,
    /// How fast a steady speed wanders, m/s per √s.
    pub speed_change_m_s: f64,
    /// How often, per second, the robot changes to a new cruise speed (vision only).
    pub speed_jump_rate: f64,
    /// How often, per second, a moving robot stops; how often a stopped one goes on.
    pub stop_rate: f64,
    pub restart_rate: f64,
    /// How often, per second, a stopped robot backs off, and how fast, m/s (vision only;
    /// all four rates are the prior of what the run teaches: src/estimate/motion.rs).
    pub reverse_rate: f64,
    pub reverse_speed_m_s: f64,
    /// Odometry noise as a fraction of each increment.
    pub odometry_noise_frac: f64,
    /// Spread of the odometry's scale error at the start (a fraction: 0.05 = 5 %).
    pub odometry_scale_sd: f64,
    /// Wheel slips (the wheels turn, the robot stands or creeps) per metre of odometry,
    /// and how long one lasts, in metres the wheels turn.
    pub slips_per_m: f64,
    pub slip_length_m: f64,
    /// Half the length of a manhole chamber along the pipe (m): the pipe's mouths, which a
    /// camera sees as rings, lie about this far either side of the manhole's chainage.
    pub chamber_half_m: f64,
    /// How much chambers differ from that, m.
    pub chamber_half_sd_m: f64,
    /// Chance that a chamber's pipe mouth shows as a ring.
    pub mouth_visible_prob: f64,
    /// Error of a ring's image radius, px (its range f·R/r follows).
    pub ring_radius_sd_px: f64,
    /// How far joints lie from their nominal spacing (laying error), m.
    pub laying_sd_m: f64,
    /// Chance that a ring in the counting band is no landmark (a lateral, a stain).
    pub ring_clutter: f64,
    /// Weigh the smaller rings the detector reports beyond the band too (off by default:
    /// on real pipes many are the dark far end of the pipe at a constant range).
    pub use_far_rings: bool,
    /// The chance that such a ring is no landmark, when they are used.
    pub far_ring_clutter: f64,
    /// How a ring looks under each cause that may explain it: the mean and spread of the log
    /// of its inside-over-outside grey ratio (perception::ring::inside) for a pipe's
    /// downstream mouth seen from the pipe (the dark chamber behind it), a joint, and a
    /// pipe's upstream mouth seen from inside its chamber. The defaults are the dev renders'
    /// medians with spreads wider than theirs (docs/accuracy.md, twenty-second session);
    /// `pipescout tune` measures them on labelled runs.
    pub ring_look_into_chamber: [f64; 2],
    pub ring_look_joint: [f64; 2],
    pub ring_look_from_chamber: [f64; 2],
    /// Chance that the detector misses a joint altogether (faint, under water, debris),
    /// before the run has shown how often it does: the estimator learns it from the joints
    /// it counts, detected or inferred as passed unseen, this value worth four joints
    /// (src/estimate/misses.rs): the renders' detector misses about one joint passage in a
    /// hundred, the real plastic pipe four faint joints in a row (docs/accuracy.md,
    /// twenty-first session).
    pub joint_miss_prob: f64,
    /// Weight of one frame's ring range: consecutive frames see the same ring, so their
    /// evidence is not independent (1 would treat it as if it were).
    pub ring_weight: f64,
    /// Rate at which the manhole classifier fires away from any chamber.
    pub manhole_false_rate: f64,
    /// Use the visual odometry (the wall's image motion) as motion evidence: the motion
    /// itself when there is no odometry, a check on each odometry step (slips) when there is.
    pub visual_odometry: bool,
    /// With odometry, also weigh each hypothesis's move by the visual step (to catch wheel
    /// slips). Off by default: on the brick and tiled looks the visual step is biased and
    /// the accuracy suite's slips case failed with it (docs/accuracy.md).
    pub visual_with_odometry: bool,
    /// Model each segment's downstream rocker pipe: the last joint a rocker's length short
    /// of the downstream mouth, off the grid of L (docs/architecture.md). On by default:
    /// over 23 vision-only dev seeds it lowered the median MAE from 0.22 to 0.19 L and
    /// missed fewer manholes (docs/accuracy.md, twelfth session).
    pub downstream_rocker: bool,
    /// Standard deviation of the visual step's scale error, a per-hypothesis state
    /// calibrated by the rings (0: the step is taken at its word). 0.05 by default: with
    /// the rocker, over 23 vision-only dev seeds, a median MAE of 0.15 L against 0.19 (0.1:
    /// 0.19, two more manholes missed; docs/accuracy.md, twelfth session).
    pub visual_scale_sd: f64,
    /// Chance that a visual step is wrong altogether (tracks on something moving, a
    /// chamber's far wall): the rest of the time it is as precise as it says.
    pub visual_outlier_prob: f64,
    /// When the estimate is lost (no hypothesis near the camera), re-place part of it at
    /// a chamber's mouth that a ring's dark look says is in view (src/estimate/relocate.rs).
    pub relocate_at_mouths: bool,
    /// Seed of the filter's random numbers: the same run gives the same log.
    pub seed: u64,
}
impl Default for EstimatorParams {
    fn default() -> Self {
        EstimatorParams {
            particles: 1000,
            max_speed_m_s: 0.6,
            speed_change_m_s: 0.03,
            speed_jump_rate: 0.05,
            stop_rate: 0.1,
            restart_rate: 0.5,
            reverse_rate: 0.1,
            reverse_speed_m_s: 0.1,
            odometry_noise_frac: 0.03,
            odometry_scale_sd: 0.05,
            slips_per_m: 0.05,
            slip_length_m: 0.3,
            chamber_half_m: 0.6,
            chamber_half_sd_m: 0.2,
            mouth_visible_prob: 0.6,
            ring_radius_sd_px: 2.0,
            laying_sd_m: 0.03,
            ring_clutter: 0.05,
            use_far_rings: true,
            far_ring_clutter: 0.5,
            ring_look_into_chamber: [-2.3, 0.8],
            ring_look_joint: [-0.45, 0.25],
            ring_look_from_chamber: [0.06, 0.25],
            joint_miss_prob: 0.2,
            ring_weight: 0.2,
            manhole_false_rate: 0.05,
            visual_odometry: true,
            visual_with_odometry: false,
            downstream_rocker: true,
            visual_scale_sd: 0.05,
            visual_outlier_prob: 0.05,
            relocate_at_mouths: true,
            seed: 1,
        }
    }
}

/// What `pipescout synth` renders for this profile (look, motion, defects).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SynthParams {
    pub fps: f64,
    pub speed_m_s: f64,
    /// Named look: "concrete", "clay", "plastic", "brick"; "random" picks one per seed.
    pub look: String,
    /// Odometry: "drift" (scale error and slips), "exact", or "none" (empty column).
    pub odometry: String,
    pub odometry_scale_error: f64,
    pub jpeg_quality: u32,
    pub defects: Vec<SynthDefect>,
    /// "plain": joints at k·L from each manhole, equal chambers, a camera on the axis (the
    /// renderer as it was). "world": what real pipes vary, as set in `[synth.world]`.
    pub variation: String,
    /// The knobs of `variation = "world"` (ignored by "plain").
    pub world: WorldParams,
}
impl Default for SynthParams {
    fn default() -> Self {
        SynthParams {
            fps: 10.0,
            speed_m_s: 0.25,
            look: "random".into(),
            odometry: "drift".into(),
            odometry_scale_error: 0.04,
            jpeg_quality: 85,
            defects: Vec::new(),
            variation: "plain".into(),
            world: WorldParams::default(),
        }
    }
}

/// What `variation = "world"` varies, each drawn from the seed. A rate of 0 or a range of
/// `[0, 0]` switches that variation off.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct WorldParams {
    /// Joint phase: a rocker pipe at each chamber wall, the last pipe cut to fit (false:
    /// joints at k·L from the upstream manhole).
    pub joint_phase: bool,
    /// Length of a rocker pipe, m.
    pub rocker_m: [f64; 2],
    /// Probability that a segment's downstream end is laid with a rocker pipe; otherwise
    /// (older sewers, pipes laid before flexible joints at chambers) the whole pipes run on
    /// to the chamber wall, where the last one is cut. 1 by default: every render of an
    /// earlier session stays as it was.
    pub downstream_rocker_rate: f64,
    /// Half-length of a chamber along the pipe, m, drawn per manhole.
    pub chamber_half_m: [f64; 2],
    /// Probability that a pipe mouth shows a ring (a collar or a dark gap at the wall).
    pub mouth_ring_rate: f64,
    /// Side connections: holes in the wall per 10 m, diameter as a fraction of the bore.
    pub laterals_per_10m: f64,
    pub lateral_bore_frac: [f64; 2],
    /// Fraction of joints visible only over part of the circle (the bottom hidden).
    pub partial_ring_rate: f64,
    /// The visible arc of a partial ring, degrees.
    pub partial_ring_deg: [f64; 2],
    /// Water depth at the invert, fraction of the radius (drawn per run).
    pub water_frac: [f64; 2],
    /// Debris patches on the invert per 10 m (half of them at a joint).
    pub debris_per_10m: f64,
    /// How much darker the wet invert is than the crown (0 = alike, 1 = black), per run.
    pub dark_invert: [f64; 2],
    /// Camera pitch and yaw, degrees (each of random sign, drawn per run).
    pub tilt_deg: [f64; 2],
    /// Largest lateral and vertical offset of the camera from the pipe axis, fraction of R.
    pub offset_frac: f64,
    /// Fraction of stops followed by a short reversal, and how far back, m.
    pub reversal_rate: f64,
    pub reversal_m: [f64; 2],
    /// Wheel slips per 10 m: the robot stands while its odometry runs on.
    pub slips_per_10m: f64,
}
impl Default for WorldParams {
    fn default() -> Self {
        WorldParams {
            joint_phase: true,
            rocker_m: [0.3, 1.0],
            downstream_rocker_rate: 1.0,
            chamber_half_m: [0.4, 0.9],
            mouth_ring_rate: 0.5,
            laterals_per_10m: 0.5,
            lateral_bore_frac: [0.3, 0.5],
            partial_ring_rate: 0.3,
            partial_ring_deg: [200.0, 270.0],
            water_frac: [0.05, 0.35],
            debris_per_10m: 1.0,
            dark_invert: [0.5, 0.85],
            tilt_deg: [3.0, 6.0],
            offset_frac: 0.2,
            reversal_rate: 0.4,
            reversal_m: [0.03, 0.3],
            slips_per_10m: 0.5,
        }
    }
}

impl WorldParams {
    fn validate(&self, e: &mut Vec<Invalid>) {
        let w = "synth.world";
        for (key, v, lo, hi) in [
            ("rocker_m", self.rocker_m, 0.0, 5.0),
            ("chamber_half_m", self.chamber_half_m, 0.1, 5.0),
            ("lateral_bore_frac", self.lateral_bore_frac, 0.0, 0.9),
            ("partial_ring_deg", self.partial_ring_deg, 30.0, 360.0),
            ("water_frac", self.water_frac, 0.0, 0.6),
            ("dark_invert", self.dark_invert, 0.0, 1.0),
            ("tilt_deg", self.tilt_deg, 0.0, 20.0),
            ("reversal_m", self.reversal_m, 0.0, 2.0),
        ] {
            range_pair(&format!("{w}.{key}"), v, lo, hi, e);
        }
        for (key, v, hi) in [
            ("downstream_rocker_rate", self.downstream_rocker_rate, 1.0),
            ("mouth_ring_rate", self.mouth_ring_rate, 1.0),
            ("laterals_per_10m", self.laterals_per_10m, 20.0),
            ("partial_ring_rate", self.partial_ring_rate, 1.0),
            ("debris_per_10m", self.debris_per_10m, 20.0),
            ("offset_frac", self.offset_frac, 0.6),
            ("reversal_rate", self.reversal_rate, 1.0),
            ("slips_per_10m", self.slips_per_10m, 20.0),
        ] {
            in_range(&format!("{w}.{key}"), v, 0.0, hi, e);
        }
    }
}

/// `[lo, hi]` with `min <= lo <= hi <= max`.
fn range_pair(key: &str, v: [f64; 2], min: f64, max: f64, errs: &mut Vec<Invalid>) {
    if !(v[0].is_finite() && v[1].is_finite() && min <= v[0] && v[0] <= v[1] && v[1] <= max) {
        errs.push(invalid(
            key,
            format!(
                "{key} must be [lo, hi] with {min} <= lo <= hi <= {max}, found [{}, {}]",
                v[0], v[1]
            ),
        ));
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SynthDefect {
    pub class: String,
    pub chainage_m: f64,
    #[serde(default = "default_clock")]
    pub clock: f64,
    #[serde(default = "default_defect_size")]
    pub size: f64,
}
fn default_clock() -> f64 {
    6.0
}
fn default_defect_size() -> f64 {
    0.5
}

/// Defect classes the synthesiser and detector know, with their EN 13508-2 main codes.
pub const DEFECT_CLASSES: &[(&str, &str)] = &[
    ("roots", "BBA"),
    ("crack", "BAB"),
    ("attached_deposit", "BBB"),
    ("settled_deposit", "BBC"),
    ("obstacle", "BBE"),
    ("intruding_connection", "BAG"),
];

fn finite_positive(key: &str, v: f64, errs: &mut Vec<Invalid>) {
    if !v.is_finite() || v <= 0.0 {
        errs.push(invalid(
            key,
            format!("{key} must be greater than 0, found {v}"),
        ));
    }
}

/// A segment's known joints: `first_joint_m` inside the segment, `joints_m` increasing and
/// strictly between its manholes (`span`, when the manholes resolve), not both.
fn validate_segment_joints(key: &str, s: &Segment, span: Option<(f64, f64)>, e: &mut Vec<Invalid>) {
    if s.first_joint_m.is_some() && s.joints_m.is_some() {
        e.push(invalid(
            format!("{key}.first_joint_m"),
            format!("{key}: give first_joint_m or joints_m, not both (joints_m already fixes the first joint)"),
        ));
    }
    if let Some(f) = s.first_joint_m {
        let len = span.map_or(f64::INFINITY, |(a, b)| b - a);
        if !f.is_finite() || f <= 0.0 || f >= len {
            e.push(invalid(
                format!("{key}.first_joint_m"),
                format!(
                    "{key}.first_joint_m is the distance from {} to the first joint and must lie inside the segment (greater than 0, less than {len} m), found {f}",
                    s.from
                ),
            ));
        }
    }
    if let Some(js) = &s.joints_m {
        let (a, b) = span.unwrap_or((f64::NEG_INFINITY, f64::INFINITY));
        for (i, &z) in js.iter().enumerate() {
            if !z.is_finite() || z <= a || z >= b {
                e.push(invalid(
                    format!("{key}.joints_m"),
                    format!(
                        "{key}.joints_m[{i}] = {z} must be a chainage between {} ({a} m) and {} ({b} m)",
                        s.from, s.to
                    ),
                ));
            } else if i > 0 && z <= js[i - 1] {
                e.push(invalid(
                    format!("{key}.joints_m"),
                    format!(
                        "{key}.joints_m must increase: [{i}] = {z} comes after {}",
                        js[i - 1]
                    ),
                ));
            }
        }
    }
}

impl Profile {
    /// Semantic checks. Returns every problem found, in file order as far as practical:
    /// one function per section, each pushing onto the same list.
    pub fn validate(&self) -> Result<(), Vec<Invalid>> {
        let mut e = Vec::new();
        validate_pipe(&self.pipe, &mut e);
        validate_manholes(&self.manholes, &mut e);
        validate_manhole_span(&self.pipe, &self.manholes, &mut e);
        validate_segments(&self.segments, &self.manholes, &mut e);
        validate_camera(&self.camera, &mut e);
        validate_camera_mount(&self.camera, &self.pipe, &mut e);
        validate_detection(&self.detection, &mut e);
        validate_estimator(&self.estimator, &mut e);
        if let Some(s) = &self.synth {
            validate_synth(s, &mut e);
        }
        e.extend(self.hardware.validate());
        e.extend(self.arm.validate());
        e.extend(self.cleaning.validate());
        if let Err(k) = self.keys.bindings() {
            e.push(invalid(self.keys.error_key(&k), k.to_string()));
        }
        if e.is_empty() {
            Ok(())
        } else {
            Err(e)
        }
    }
}

/// `[pipe]`: a name, a plausible bore and length, an `EPSG:N` coordinate system.
fn validate_pipe(p: &Pipe, e: &mut Vec<Invalid>) {
    if p.name.trim().is_empty() {
        e.push(invalid("pipe.name", "pipe.name must not be empty"));
    }
    in_range("pipe.diameter_mm", p.diameter_mm, 50.0, 5000.0, e);
    if let Some(l) = p.joint_spacing_m {
        in_range("pipe.joint_spacing_m", l, 0.1, 20.0, e);
    }
    in_range("pipe.length_m", p.length_m, 0.5, 10_000.0, e);
    if let Some(crs) = &p.crs {
        let code = crs.strip_prefix("EPSG:").unwrap_or("");
        if code.is_empty() || !code.bytes().all(|b| b.is_ascii_digit()) {
            e.push(invalid(
                "pipe.crs",
                format!("pipe.crs must be EPSG:<number> (EPSG:27700), found {crs:?}"),
            ));
        }
    }
}

/// `[[manholes]]`: at least one, unique ids, finite chainages in increasing order.
fn validate_manholes(manholes: &[Manhole], e: &mut Vec<Invalid>) {
    if manholes.is_empty() {
        e.push(invalid(
            "manholes",
            "the profile needs at least one [[manholes]] entry",
        ));
    }
    let mut ids = std::collections::HashSet::new();
    for (i, m) in manholes.iter().enumerate() {
        let key = format!("manholes[{i}]");
        if m.id.trim().is_empty() {
            e.push(invalid(
                format!("{key}.id"),
                format!("{key}.id must not be empty"),
            ));
        }
        if !ids.insert(m.id.as_str()) {
            e.push(invalid(
                format!("{key}.id"),
                format!("manhole id {:?} appears twice", m.id),
            ));
        }
        if !m.chainage_m.is_finite() || m.chainage_m < -10_000.0 || m.chainage_m > 100_000.0 {
            e.push(invalid(
                format!("{key}.chainage_m"),
                format!(
                    "{key}.chainage_m must be a finite distance, found {}",
                    m.chainage_m
                ),
            ));
        }
        if i > 0 && m.chainage_m <= manholes[i - 1].chainage_m {
            e.push(invalid(
                format!("{key}.chainage_m"),
                format!(
                    "manholes must be in chainage order: {} at {} m comes after {} at {} m",
                    m.id,
                    m.chainage_m,
                    manholes[i - 1].id,
                    manholes[i - 1].chainage_m
                ),
            ));
        }
        for (name, v) in [("easting", m.easting), ("northing", m.northing)] {
            if let Some(v) = v {
                if !v.is_finite() {
                    e.push(invalid(
                        format!("{key}.{name}"),
                        format!("{key}.{name} must be finite"),
                    ));
                }
            }
        }
    }
}

/// `pipe.length_m` agrees (within 5 %) with the span from the first manhole to the last.
fn validate_manhole_span(p: &Pipe, manholes: &[Manhole], e: &mut Vec<Invalid>) {
    if let (Some(first), Some(last)) = (manholes.first(), manholes.last()) {
        let span = last.chainage_m - first.chainage_m;
        if manholes.len() > 1 && (span - p.length_m).abs() > 0.05 * p.length_m.max(1.0) {
            e.push(invalid(
                "pipe.length_m",
                format!(
                    "pipe.length_m is {} but the manholes span {span} m (first {} to last {})",
                    p.length_m, first.id, last.id
                ),
            ));
        }
    }
}

/// `[[segments]]`: each joins two consecutive manholes; its overrides and known joints.
fn validate_segments(segments: &[Segment], manholes: &[Manhole], e: &mut Vec<Invalid>) {
    for (i, s) in segments.iter().enumerate() {
        let key = format!("segments[{i}]");
        let from = manholes.iter().position(|m| m.id == s.from);
        let to = manholes.iter().position(|m| m.id == s.to);
        match (from, to) {
            (Some(a), Some(b)) if b == a + 1 => {}
            (None, _) => e.push(invalid(
                format!("{key}.from"),
                format!(
                    "{key}.from names manhole {:?}, which is not in [[manholes]]",
                    s.from
                ),
            )),
            (_, None) => e.push(invalid(
                format!("{key}.to"),
                format!(
                    "{key}.to names manhole {:?}, which is not in [[manholes]]",
                    s.to
                ),
            )),
            _ => e.push(invalid(
                format!("{key}.to"),
                format!(
                    "a segment joins consecutive manholes; {} → {} are not",
                    s.from, s.to
                ),
            )),
        }
        if let Some(l) = s.joint_spacing_m {
            in_range(&format!("{key}.joint_spacing_m"), l, 0.1, 20.0, e);
        }
        if let Some(d) = s.diameter_mm {
            in_range(&format!("{key}.diameter_mm"), d, 50.0, 5000.0, e);
        }
        let span = match (from, to) {
            (Some(a), Some(b)) if b == a + 1 => {
                Some((manholes[a].chainage_m, manholes[b].chainage_m))
            }
            _ => None,
        };
        validate_segment_joints(&key, s, span, e);
    }
}

/// `[camera] mount_offset_m`: where the camera sits off the pipe's axis (right, below), which
/// the defects' intrusion is measured about; it must lie inside the bore.
fn validate_camera_mount(c: &Camera, pipe: &Pipe, e: &mut Vec<Invalid>) {
    let (ox, oy) = (c.mount_offset_m[0], c.mount_offset_m[1]);
    let radius_m = pipe.diameter_mm / 2000.0;
    if !(ox.is_finite() && oy.is_finite()) || ox.hypot(oy) >= radius_m {
        e.push(invalid(
            "camera.mount_offset_m",
            format!(
                "camera.mount_offset_m [{ox}, {oy}] must be finite and inside the bore \
                 (within {radius_m} m of the axis)"
            ),
        ));
    }
}

/// `[camera]`: the intrinsics, the calibrated image size and the distortion coefficients.
fn validate_camera(c: &Camera, e: &mut Vec<Invalid>) {
    finite_positive("camera.fx", c.fx, e);
    finite_positive("camera.fy", c.fy, e);
    in_range("camera.cx", c.cx, 0.0, 10_000.0, e);
    in_range("camera.cy", c.cy, 0.0, 10_000.0, e);
    if c.width == 0 || c.height == 0 || c.width > 8192 || c.height > 8192 {
        e.push(invalid(
            "camera.width",
            "camera.width and camera.height must be 1..8192",
        ));
    }
    for (i, d) in c.dist.iter().enumerate() {
        if !d.is_finite() || d.abs() > 100.0 {
            e.push(invalid(
                "camera.dist",
                format!("camera.dist[{i}] must be finite and small, found {d}"),
            ));
        }
    }
}

/// `[detection]` and its sub-tables, in file order.
fn validate_detection(d: &Detection, e: &mut Vec<Invalid>) {
    validate_features_keypoints(&d.features, &d.keypoints, e);
    validate_window(&d.window, e);
    validate_ring(&d.ring, e);
    validate_manhole_detector(&d.manhole, e);
    let h = &d.hough;
    finite_positive("detection.hough.param1", h.param1, e);
    finite_positive("detection.hough.param2", h.param2, e);
    in_range("detection.hough.dp", h.dp, 1.0, 4.0, e);
}

/// `[detection.features]` and `[detection.keypoints]` (Algorithm 1's β, δ1, δ2, K).
fn validate_features_keypoints(f: &FeatureParams, k: &KeypointParams, e: &mut Vec<Invalid>) {
    in_range(
        "detection.features.centre_mask_frac",
        f.centre_mask_frac,
        0.0,
        0.9,
        e,
    );
    if f.max_features == 0 || f.max_features > 100_000 {
        e.push(invalid(
            "detection.features.max_features",
            "detection.features.max_features must be 1..100000",
        ));
    }
    finite_positive("detection.keypoints.beta", k.beta, e);
    finite_positive("detection.keypoints.delta1_px", k.delta1_px, e);
    if !(k.delta2_px[0].is_finite()
        && k.delta2_px[1].is_finite()
        && k.delta2_px[0] < k.delta2_px[1])
    {
        e.push(invalid(
            "detection.keypoints.delta2_px",
            "detection.keypoints.delta2_px must be [min, max] with min < max",
        ));
    }
    if k.clusters == 0 || k.clusters > 4096 {
        e.push(invalid(
            "detection.keypoints.clusters",
            "detection.keypoints.clusters must be 1..4096",
        ));
    }
}

/// `[detection.window]` (Algorithm 2): ζ < n_w, κ ≤ ζ, positive variance limits.
fn validate_window(w: &WindowParams, e: &mut Vec<Invalid>) {
    if w.n_w == 0 || w.n_w > 1000 {
        e.push(invalid(
            "detection.window.n_w",
            format!("detection.window.n_w must be 1..1000, found {}", w.n_w),
        ));
    }
    if w.zeta >= w.n_w {
        e.push(invalid(
            "detection.window.zeta",
            format!(
                "detection.window.zeta must be less than n_w ({}), found {}",
                w.n_w, w.zeta
            ),
        ));
    }
    if w.kappa > w.zeta {
        e.push(invalid(
            "detection.window.kappa",
            "detection.window.kappa must not exceed zeta (hysteresis)",
        ));
    }
    for (key, v) in [
        ("eta1", w.eta1),
        ("eta2", w.eta2),
        ("lambda1", w.lambda1),
        ("lambda2", w.lambda2),
    ] {
        finite_positive(&format!("detection.window.{key}"), v, e);
    }
}

/// `[detection.ring]`: the ring detector's sectors, thresholds and radius band.
fn validate_ring(r: &RingParams, e: &mut Vec<Invalid>) {
    if r.sectors < 8 || r.sectors > 720 {
        e.push(invalid(
            "detection.ring.sectors",
            "detection.ring.sectors must be 8..720",
        ));
    }
    in_range("detection.ring.min_coherence", r.min_coherence, 0.0, 1.0, e);
    finite_positive("detection.ring.min_contrast", r.min_contrast, e);
    if !(r.max_false_alarms > 0.0 && r.max_false_alarms <= 1e3) {
        e.push(invalid(
            "detection.ring.max_false_alarms",
            "detection.ring.max_false_alarms must be in (0, 1000]",
        ));
    }
    if r.centre_proposals < 1 || r.centre_proposals > 32 {
        e.push(invalid(
            "detection.ring.centre_proposals",
            "detection.ring.centre_proposals must be 1..32",
        ));
    }
    if !(r.band_frac[0] >= 0.0 && r.band_frac[0] < r.band_frac[1] && r.band_frac[1] <= 1.5) {
        e.push(invalid(
            "detection.ring.band_frac",
            "detection.ring.band_frac must be [lo, hi] with 0 <= lo < hi <= 1.5",
        ));
    }
}

/// `[detection.manhole]`: the chamber classifier's vocabulary, hysteresis and snap limits.
fn validate_manhole_detector(m: &ManholeParams, e: &mut Vec<Invalid>) {
    if m.vocabulary < 2 || m.vocabulary > 4096 {
        e.push(invalid(
            "detection.manhole.vocabulary",
            "detection.manhole.vocabulary must be 2..4096",
        ));
    }
    if m.n_w == 0 || m.raise > m.n_w || m.lower >= m.raise {
        e.push(invalid(
            "detection.manhole.raise",
            "detection.manhole needs lower < raise <= n_w",
        ));
    }
    finite_positive("detection.manhole.snap_tolerance_m", m.snap_tolerance_m, e);
    finite_positive("detection.manhole.svm_c", m.svm_c, e);
    in_range("detection.manhole.lead_m", m.lead_m, 0.0, 5.0, e);
    if let Some(sd) = m.lead_sd_m {
        in_range("detection.manhole.lead_sd_m", sd, 0.05, 5.0, e);
    }
    in_range("detection.manhole.lead_max_m", m.lead_max_m, 0.0, 20.0, e);
    if m.lead_max_m < m.lead_m {
        e.push(invalid(
            "detection.manhole.lead_max_m",
            "detection.manhole.lead_max_m must be at least detection.manhole.lead_m",
        ));
    }
    if m.every_n_frames == 0 || m.every_n_frames > m.n_w {
        e.push(invalid(
            "detection.manhole.every_n_frames",
            "detection.manhole.every_n_frames must be 1..=n_w",
        ));
    }
}

/// `[estimator]`: the particle count and each physical spread or rate within its range.
fn validate_estimator(est: &EstimatorParams, e: &mut Vec<Invalid>) {
    if !(16..=20_000).contains(&est.particles) {
        e.push(invalid(
            "estimator.particles",
            format!(
                "estimator.particles must be 16..=20000, found {}",
                est.particles
            ),
        ));
    }
    for (key, v, lo, hi) in [
        ("max_speed_m_s", est.max_speed_m_s, 0.01, 5.0),
        ("speed_change_m_s", est.speed_change_m_s, 0.0, 5.0),
        ("speed_jump_rate", est.speed_jump_rate, 0.0, 10.0),
        ("stop_rate", est.stop_rate, 0.0, 10.0),
        ("restart_rate", est.restart_rate, 0.001, 10.0),
        ("reverse_rate", est.reverse_rate, 0.0, 10.0),
        ("reverse_speed_m_s", est.reverse_speed_m_s, 0.0, 5.0),
        ("odometry_noise_frac", est.odometry_noise_frac, 0.0, 1.0),
        ("odometry_scale_sd", est.odometry_scale_sd, 0.0, 0.5),
        ("slips_per_m", est.slips_per_m, 0.0, 10.0),
        ("visual_scale_sd", est.visual_scale_sd, 0.0, 0.3),
        ("slip_length_m", est.slip_length_m, 0.01, 10.0),
        ("chamber_half_m", est.chamber_half_m, 0.0, 5.0),
        ("chamber_half_sd_m", est.chamber_half_sd_m, 0.01, 2.0),
        ("mouth_visible_prob", est.mouth_visible_prob, 0.0, 1.0),
        ("ring_radius_sd_px", est.ring_radius_sd_px, 0.1, 50.0),
        ("laying_sd_m", est.laying_sd_m, 0.001, 1.0),
        ("ring_clutter", est.ring_clutter, 0.0001, 0.99),
        ("joint_miss_prob", est.joint_miss_prob, 0.001, 1.0),
        ("ring_weight", est.ring_weight, 0.001, 1.0),
        ("manhole_false_rate", est.manhole_false_rate, 0.0001, 1.0),
    ] {
        in_range(&format!("estimator.{key}"), v, lo, hi, e);
    }
    for (key, [mean, sd]) in [
        ("ring_look_into_chamber", est.ring_look_into_chamber),
        ("ring_look_joint", est.ring_look_joint),
        ("ring_look_from_chamber", est.ring_look_from_chamber),
    ] {
        if !((-5.0..=3.0).contains(&mean) && (0.02..=3.0).contains(&sd)) {
            let key = format!("estimator.{key}");
            let msg = format!(
                "{key} must be [mean, sd] of ln(inside / outside) with mean -5..3 and sd 0.02..3, found [{mean}, {sd}]"
            );
            e.push(invalid(&key, &msg));
        }
    }
}

/// `[synth]`: the renderer's rates and named choices, `[synth.world]`, `[[synth.defects]]`.
fn validate_synth(s: &SynthParams, e: &mut Vec<Invalid>) {
    in_range("synth.fps", s.fps, 1.0, 120.0, e);
    in_range("synth.speed_m_s", s.speed_m_s, 0.01, 3.0, e);
    one_of(
        "synth.look",
        &s.look,
        &["concrete", "clay", "plastic", "brick", "random"],
        e,
    );
    one_of(
        "synth.odometry",
        &s.odometry,
        &["drift", "exact", "none"],
        e,
    );
    in_range(
        "synth.odometry_scale_error",
        s.odometry_scale_error,
        0.0,
        0.5,
        e,
    );
    if !(1..=100).contains(&s.jpeg_quality) {
        e.push(invalid(
            "synth.jpeg_quality",
            "synth.jpeg_quality must be 1..100",
        ));
    }
    one_of("synth.variation", &s.variation, &["plain", "world"], e);
    s.world.validate(e);
    for (i, df) in s.defects.iter().enumerate() {
        let key = format!("synth.defects[{i}]");
        if !DEFECT_CLASSES.iter().any(|(c, _)| *c == df.class) {
            let names: Vec<&str> = DEFECT_CLASSES.iter().map(|(c, _)| *c).collect();
            e.push(invalid(
                format!("{key}.class"),
                format!(
                    "{key}.class must be one of {}, found {:?}",
                    names.join(", "),
                    df.class
                ),
            ));
        }
        in_range(&format!("{key}.clock"), df.clock, 0.0, 12.0, e);
        in_range(&format!("{key}.size"), df.size, 0.05, 2.0, e);
        if !df.chainage_m.is_finite() {
            e.push(invalid(
                format!("{key}.chainage_m"),
                "defect chainage must be finite",
            ));
        }
    }
}

/// A named choice: `key must be a, b or c, found "x"` when `v` is none of `allowed`.
fn one_of(key: &str, v: &str, allowed: &[&str], e: &mut Vec<Invalid>) {
    if allowed.contains(&v) {
        return;
    }
    let list = match allowed.split_last() {
        Some((last, rest)) if !rest.is_empty() => format!("{} or {last}", rest.join(", ")),
        _ => allowed.join(", "),
    };
    e.push(invalid(key, format!("{key} must be {list}, found {v:?}")));
}
