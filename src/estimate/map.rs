//! The pipe as the estimator expects to see it: per segment (a pair of consecutive
//! manholes) the ordered ring-like landmarks a forward camera passes — the upstream
//! chamber's pipe mouth, the joints, the downstream chamber's mouth — built from the
//! profile alone. Joints are *not* assumed at k·L from the manhole: a segment's joints are
//! either known (a list of chainages from an earlier survey), or spaced L apart from an
//! unknown first joint (the rocker pipe next to the chamber wall), whose distance past the
//! mouth — the phase — the filter estimates; L itself may be unknown too. The pipes are
//! laid from both chambers: the last joint sits a rocker pipe's length short of the
//! downstream mouth, the whole pipes before it end in one cut to fit, so the last joint is
//! off the grid of L and its rocker length is a second unknown of the segment.

use crate::profile::Profile;

/// How a segment's joints are laid, as far as the profile knows.
#[derive(Debug, Clone, PartialEq)]
pub enum JointLayout {
    /// Every joint's chainage is known (profile `joints_m`).
    Known(Vec<f64>),
    /// Joints every `spacing_m` (None: unknown) from a first joint `first_m` past the
    /// upstream manhole (None: unknown phase).
    Spaced {
        spacing_m: Option<f64>,
        first_m: Option<f64>,
    },
}

/// One segment's expectations.
#[derive(Debug, Clone)]
pub struct SegmentModel {
    pub upstream: String,
    pub downstream: String,
    pub start_m: f64,
    pub end_m: f64,
    /// Where the pipe leaves the upstream chamber and enters the downstream one.
    pub mouth_up_m: f64,
    pub mouth_down_m: f64,
    pub joints: JointLayout,
    /// Whether the last joint is a downstream rocker's length short of the mouth (profile
    /// `estimator.downstream_rocker`); else joints lie on the grid of L up to
    /// `LAST_JOINT_CLEAR_M` short of the mouth.
    pub downstream_rocker: bool,
}

/// Without the downstream rocker modelled: a grid joint is laid at least this far short of
/// the downstream mouth.
const LAST_JOINT_CLEAR_M: f64 = 0.3;

/// A segment's joint parameters as one hypothesis (particle) holds them.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointHypothesis {
    /// Distance from the upstream mouth to the first joint, m (unused for known layouts).
    pub phase_m: f64,
    pub spacing_m: f64,
    /// Length of the downstream rocker pipe: the last joint lies this far short of the
    /// downstream mouth, m (unused for known layouts).
    pub rocker_down_m: f64,
}

/// Joint spacings the filter considers when a profile gives none, m.
pub const SPACING_PRIOR_M: (f64, f64) = (0.8, 3.2);

/// The shortest piece a pipe is cut to fit, m: a whole pipe's joint closer than this to
/// the last joint is not laid (the cut pipe replaces it).
const MIN_CUT_M: f64 = 0.2;

/// Shortest downstream rocker pipe the filter considers, m: a joint is not laid in the
/// chamber's wall.
pub const MIN_ROCKER_M: f64 = 0.05;

impl SegmentModel {
    /// The joint with index `k` (0 = first), if it exists in this segment.
    pub fn joint(&self, h: &JointHypothesis, k: i64) -> Option<f64> {
        if k < 0 {
            return None;
        }
        match &self.joints {
            JointLayout::Known(list) => list.get(k as usize).copied(),
            JointLayout::Spaced { .. } => {
                let whole = self.whole_pipe_joints(h) as i64;
                if k < whole {
                    Some(self.grid(h, k))
                } else if k == whole {
                    self.last_joint(h)
                } else {
                    None
                }
            }
        }
    }

    /// Joint `k` of the grid of whole pipes from the first joint.
    fn grid(&self, h: &JointHypothesis, k: i64) -> f64 {
        self.mouth_up_m + h.phase_m + k as f64 * h.spacing_m
    }

    /// How many joints of the grid are laid before the last joint (the cut pipe's).
    fn whole_pipe_joints(&self, h: &JointHypothesis) -> usize {
        let end = if self.downstream_rocker {
            self.mouth_down_m - h.rocker_down_m - MIN_CUT_M
        } else {
            self.mouth_down_m - LAST_JOINT_CLEAR_M
        };
        let room = end - self.mouth_up_m - h.phase_m;
        if room <= 0.0 {
            0
        } else {
            (room / h.spacing_m).ceil() as usize
        }
    }

    /// The last joint: a rocker's length short of the downstream mouth, the pipe before it
    /// cut to at most L; with no whole pipe laid, the first joint is the only one.
    fn last_joint(&self, h: &JointHypothesis) -> Option<f64> {
        if !self.downstream_rocker {
            return None;
        }
        let whole = self.whole_pipe_joints(h) as i64;
        if whole == 0 {
            let first = self.grid(h, 0);
            return (first < self.mouth_down_m - MIN_ROCKER_M).then_some(first);
        }
        let last = self.mouth_down_m - h.rocker_down_m;
        Some(last.min(self.grid(h, whole - 1) + h.spacing_m))
    }

    /// The joint nearest to chainage `z` under a hypothesis: (index, chainage).
    pub fn nearest_joint(&self, h: &JointHypothesis, z: f64) -> Option<(i64, f64)> {
        match &self.joints {
            JointLayout::Known(list) => list
                .iter()
                .enumerate()
                .min_by(|a, b| (a.1 - z).abs().total_cmp(&(b.1 - z).abs()))
                .map(|(k, j)| (k as i64, *j)),
            JointLayout::Spaced { .. } => {
                let whole = self.whole_pipe_joints(h) as i64;
                let last = self.last_joint(h).map(|j| (whole, j));
                if whole == 0 {
                    return last;
                }
                let raw = ((z - self.mouth_up_m - h.phase_m) / h.spacing_m).round() as i64;
                let k = raw.clamp(0, whole - 1);
                let on_grid = (k, self.grid(h, k));
                match last {
                    Some(l) if (l.1 - z).abs() < (on_grid.1 - z).abs() => Some(l),
                    _ => Some(on_grid),
                }
            }
        }
    }

    /// Distance from joint `k` to the nearer of its neighbours in the segment (infinite
    /// when it has none).
    pub fn neighbour_gap(&self, h: &JointHypothesis, k: i64) -> f64 {
        let Some(j) = self.joint(h, k) else {
            return f64::INFINITY;
        };
        let before = self.joint(h, k - 1).map_or(f64::INFINITY, |b| j - b);
        let after = self.joint(h, k + 1).map_or(f64::INFINITY, |a| a - j);
        before.min(after)
    }

    /// How many joints the segment has under a hypothesis.
    pub fn joint_count(&self, h: &JointHypothesis) -> usize {
        match &self.joints {
            JointLayout::Known(list) => list.len(),
            JointLayout::Spaced { .. } => {
                self.whole_pipe_joints(h) + usize::from(self.last_joint(h).is_some())
            }
        }
    }

    /// Whether the profile gives the spacing (or every joint).
    pub fn spacing_known(&self) -> bool {
        !matches!(
            &self.joints,
            JointLayout::Spaced {
                spacing_m: None,
                ..
            }
        )
    }

    /// Whether the phase (and the spacing) is known, not to be estimated.
    pub fn phase_known(&self) -> bool {
        matches!(
            &self.joints,
            JointLayout::Known(_)
                | JointLayout::Spaced {
                    spacing_m: Some(_),
                    first_m: Some(_)
                }
        )
    }
}

/// The whole pipe: manholes in chainage order and the segments between them.
#[derive(Debug, Clone)]
pub struct PipeMap {
    pub manhole_ids: Vec<String>,
    pub manhole_m: Vec<f64>,
    pub segments: Vec<SegmentModel>,
    pub chamber_half_m: f64,
}

/// A downstream rocker length from a uniform draw `u` ∈ [0, 1), for spacing `l`.
pub fn rocker_for(l: f64, u: f64) -> f64 {
    MIN_ROCKER_M + u * (l - MIN_ROCKER_M).max(0.0)
}

impl PipeMap {
    pub fn from_profile(profile: &Profile) -> PipeMap {
        let half = profile.estimator.chamber_half_m;
        let manhole_ids: Vec<String> = profile.manholes.iter().map(|m| m.id.clone()).collect();
        let manhole_m: Vec<f64> = profile.manholes.iter().map(|m| m.chainage_m).collect();
        let mut segments = Vec::new();
        for w in profile.manholes.windows(2) {
            let view = profile.segment_at((w[0].chainage_m + w[1].chainage_m) / 2.0);
            let seg_cfg = profile
                .segments
                .iter()
                .find(|s| s.from == w[0].id && s.to == w[1].id);
            let joints = match seg_cfg.and_then(|s| s.joints_m.clone()) {
                Some(list) => JointLayout::Known(list),
                None => JointLayout::Spaced {
                    spacing_m: view.and_then(|v| v.joint_spacing_m),
                    first_m: seg_cfg.and_then(|s| s.first_joint_m),
                },
            };
            segments.push(SegmentModel {
                upstream: w[0].id.clone(),
                downstream: w[1].id.clone(),
                start_m: w[0].chainage_m,
                end_m: w[1].chainage_m,
                mouth_up_m: w[0].chainage_m + half,
                mouth_down_m: w[1].chainage_m - half,
                joints,
                downstream_rocker: profile.estimator.downstream_rocker,
            });
        }
        PipeMap {
            manhole_ids,
            manhole_m,
            segments,
            chamber_half_m: half,
        }
    }

    /// The segment holding chainage `x`, clamped to the ends (None: fewer than 2 manholes).
    pub fn segment_index(&self, x: f64) -> Option<usize> {
        if self.segments.is_empty() {
            return None;
        }
        Some(
            self.segments
                .iter()
                .position(|s| x < s.end_m)
                .unwrap_or(self.segments.len() - 1),
        )
    }

    /// A first hypothesis for a segment's joints, from the profile where it knows them and
    /// from `u1`, `u2` ∈ [0, 1) (uniform draws) where it does not: the spacing from the
    /// prior range, the phase anywhere in (0, L]; `u3` the downstream rocker's length,
    /// anywhere in [`MIN_ROCKER_M`, L].
    pub fn draw_hypothesis(&self, seg: usize, u: [f64; 3]) -> JointHypothesis {
        let [u1, u2, u3] = u;
        let Some(s) = self.segments.get(seg) else {
            return JointHypothesis {
                phase_m: 0.0,
                spacing_m: 1.0,
                rocker_down_m: 0.0,
            };
        };
        match &s.joints {
            JointLayout::Known(_) => JointHypothesis {
                phase_m: 0.0,
                spacing_m: 1.0,
                rocker_down_m: 0.0,
            },
            JointLayout::Spaced { spacing_m, first_m } => {
                let l = spacing_m
                    .unwrap_or(SPACING_PRIOR_M.0 + u1 * (SPACING_PRIOR_M.1 - SPACING_PRIOR_M.0));
                let phase = match first_m {
                    Some(f) => f - (s.mouth_up_m - s.start_m),
                    None => l * (1.0 - u2),
                };
                JointHypothesis {
                    phase_m: phase,
                    spacing_m: l,
                    rocker_down_m: rocker_for(l, u3),
                }
            }
        }
    }
}
