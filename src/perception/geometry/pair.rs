//! Which two views of a tracked defect to triangulate from. Depth comes from parallax, so the
//! camera must have moved enough between them (distance travelled, and the box grown as the
//! camera closed in), but not so much that the defect's look changed past matching; and the
//! box must lie wholly inside both frames (a box cut by the border has lost the features the
//! other view still shows).

use super::PixelBox;

/// One view of a track: the frame, the defect's box in it and the chainage it was taken at.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackView {
    pub frame: u64,
    pub bbox: PixelBox,
    pub chainage_m: f64,
}

#[derive(Debug, Clone, PartialEq)]
pub struct PairParams {
    /// Distance travelled between the two views, metres.
    pub min_baseline_m: f64,
    pub max_baseline_m: f64,
    /// Growth of the box's linear size from the farther view to the nearer one: enough to
    /// show the camera closed in, and no more than ORB's pyramid matches across.
    pub min_growth: f64,
    pub max_growth: f64,
    /// A box closer than this to the frame's border counts as cut by it, pixels.
    pub margin_px: f64,
}

impl Default for PairParams {
    fn default() -> Self {
        PairParams {
            min_baseline_m: 0.05,
            max_baseline_m: 1.0,
            min_growth: 1.08,
            max_growth: 1.8,
            margin_px: 2.0,
        }
    }
}

/// The chosen views, as indices into the track's views (`first` the earlier frame).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FramePair {
    pub first: usize,
    pub second: usize,
    pub travelled_m: f64,
    pub growth: f64,
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PairFailure {
    #[error("the track has {0} view(s) with the box inside the frame; two are needed")]
    TooFewViews(usize),
    #[error("no two views have enough parallax: the best pair travelled {best_travelled_m:.3} m with the box grown ×{best_growth:.2} (need {min_baseline_m}–{max_baseline_m} m and ×{min_growth}–×{max_growth})")]
    NoParallax {
        best_travelled_m: f64,
        best_growth: f64,
        min_baseline_m: f64,
        max_baseline_m: f64,
        min_growth: f64,
        max_growth: f64,
    },
}

/// The pair of views with the longest baseline that meets `params`, from frames of
/// `width`×`height` pixels.
pub fn choose(
    views: &[TrackView],
    width: i32,
    height: i32,
    params: &PairParams,
) -> Result<FramePair, PairFailure> {
    let inside: Vec<usize> = (0..views.len())
        .filter(|i| {
            let b = &views[*i].bbox;
            b.area_px2() > 0.0 && b.inside(width, height, params.margin_px)
        })
        .collect();
    if inside.len() < 2 {
        return Err(PairFailure::TooFewViews(inside.len()));
    }
    let mut best: Option<FramePair> = None;
    let mut closest = (0.0f64, 1.0f64);
    for (n, &i) in inside.iter().enumerate() {
        for &j in &inside[n + 1..] {
            let (a, b) = if views[i].frame <= views[j].frame {
                (i, j)
            } else {
                (j, i)
            };
            let travelled_m = (views[b].chainage_m - views[a].chainage_m).abs();
            let (sa, sb) = (views[a].bbox.area_px2(), views[b].bbox.area_px2());
            // Whichever way the robot drove, the nearer view has the larger box.
            let growth = (sa.max(sb) / sa.min(sb)).sqrt();
            if travelled_m > closest.0 && travelled_m <= params.max_baseline_m {
                closest = (travelled_m, growth);
            }
            let ok = (params.min_baseline_m..=params.max_baseline_m).contains(&travelled_m)
                && (params.min_growth..=params.max_growth).contains(&growth);
            if ok && best.is_none_or(|p| travelled_m > p.travelled_m) {
                best = Some(FramePair {
                    first: a,
                    second: b,
                    travelled_m,
                    growth,
                });
            }
        }
    }
    best.ok_or(PairFailure::NoParallax {
        best_travelled_m: closest.0,
        best_growth: closest.1,
        min_baseline_m: params.min_baseline_m,
        max_baseline_m: params.max_baseline_m,
        min_growth: params.min_growth,
        max_growth: params.max_growth,
    })
}

/// Up to `max_pairs` pairs that meet `params`, for ranging a track from several pairs and
/// combining them: for each view (in the track's order) its longest-baseline partner, then
/// an even spread over those (the longest baseline of all always among them). Empty when no
/// pair qualifies ([`choose`] says why).
pub fn candidates(
    views: &[TrackView],
    width: i32,
    height: i32,
    params: &PairParams,
    max_pairs: usize,
) -> Vec<FramePair> {
    let mut per_first: Vec<FramePair> = Vec::new();
    for a in 0..views.len() {
        let mut best: Option<FramePair> = None;
        for b in 0..views.len() {
            if views[b].frame <= views[a].frame {
                continue;
            }
            let Ok(p) = choose(&[views[a], views[b]], width, height, params) else {
                continue;
            };
            if best.is_none_or(|q| p.travelled_m > q.travelled_m) {
                best = Some(FramePair {
                    first: a,
                    second: b,
                    ..p
                });
            }
        }
        per_first.extend(best);
    }
    if per_first.len() <= max_pairs || max_pairs == 0 {
        return per_first;
    }
    let longest = per_first
        .iter()
        .enumerate()
        .max_by(|x, y| x.1.travelled_m.total_cmp(&y.1.travelled_m))
        .map_or(0, |(i, _)| i);
    let step = per_first.len() as f64 / max_pairs as f64;
    let mut picked: Vec<usize> = (0..max_pairs)
        .map(|k| ((k as f64 + 0.5) * step) as usize)
        .collect();
    if !picked.contains(&longest) {
        // Replace the nearest pick: the count stays `max_pairs`.
        if let Some(near) = picked.iter_mut().min_by_key(|i| i.abs_diff(longest)) {
            *near = longest;
        }
    }
    picked.sort_unstable();
    picked.dedup();
    picked.into_iter().map(|i| per_first[i]).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn view(frame: u64, chainage_m: f64, x: f64, size: f64) -> TrackView {
        TrackView {
            frame,
            bbox: PixelBox::new(x, 100.0, size, size),
            chainage_m,
        }
    }

    #[test]
    fn picks_the_longest_baseline_with_the_box_inside_both_frames() {
        let views = [
            view(10, 5.00, 200.0, 20.0),
            view(12, 5.04, 203.0, 21.0),
            view(15, 5.20, 210.0, 26.0),
            view(18, 5.40, 220.0, 33.0),
            // Nearest, largest, but cut by the right border of a 320-wide frame.
            view(21, 5.60, 290.0, 45.0),
        ];
        let p = choose(&views, 320, 240, &PairParams::default()).unwrap();
        assert_eq!((p.first, p.second), (0, 3), "{p:?}");
        assert!((p.travelled_m - 0.40).abs() < 1e-9);
        assert!((p.growth - 33.0 / 20.0).abs() < 1e-9);
    }

    #[test]
    fn refuses_a_track_without_parallax_or_without_two_whole_views() {
        let still = [view(1, 3.0, 100.0, 30.0), view(2, 3.01, 100.0, 30.2)];
        match choose(&still, 320, 240, &PairParams::default()) {
            Err(PairFailure::NoParallax {
                best_travelled_m, ..
            }) => assert!((best_travelled_m - 0.01).abs() < 1e-9),
            other => panic!("expected NoParallax, got {other:?}"),
        }
        let cut = [view(1, 3.0, 300.0, 30.0), view(2, 3.3, 100.0, 40.0)];
        assert_eq!(
            choose(&cut, 320, 240, &PairParams::default()),
            Err(PairFailure::TooFewViews(1))
        );
    }

    #[test]
    fn candidates_give_each_view_its_longest_partner_within_the_limits() {
        let views: Vec<TrackView> = (0..10)
            .map(|i| {
                view(
                    i,
                    5.0 + 0.05 * i as f64,
                    150.0,
                    20.0 * 1.05f64.powi(i as i32),
                )
            })
            .collect();
        // 0.205: the chainages 0.05 apart add up to a hair over 0.2.
        let params = PairParams {
            max_baseline_m: 0.205,
            ..PairParams::default()
        };
        let all = candidates(&views, 320, 240, &params, 0);
        assert!(!all.is_empty());
        for p in &all {
            assert!(
                p.travelled_m <= 0.2 + 1e-9 && p.travelled_m >= 0.05,
                "{p:?}"
            );
            assert!(views[p.first].frame < views[p.second].frame);
        }
        // The first view's partner is four views on (0.2 m).
        assert_eq!((all[0].first, all[0].second), (0, 4));
        let few = candidates(&views, 320, 240, &params, 3);
        assert_eq!(few.len(), 3, "{few:?}");
    }

    #[test]
    fn a_reversing_robot_pairs_the_same_way() {
        let views = [view(1, 6.0, 100.0, 40.0), view(5, 5.7, 110.0, 28.0)];
        let p = choose(&views, 320, 240, &PairParams::default()).unwrap();
        assert_eq!((p.first, p.second), (0, 1));
        assert!((p.travelled_m - 0.3).abs() < 1e-9);
    }
}
