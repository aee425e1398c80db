//! How the wheel odometry errs, measured on labelled runs: each frame's odometry increment
//! against the truth's move. A robot's scale error, its counting noise and how often and
//! how far its wheels slip on a wet, greasy invert are properties of that robot in that
//! kind of pipe, not constants; the estimator's motion model (`estimator.odometry_*`,
//! `slips_per_m`, `slip_length_m`) takes them as the profile gives them, and the defaults
//! are a guess. A run without odometry teaches nothing here.
//!
//! Per run: the scale is the ratio of odometry to true travel over the frames that move
//! (a median, so slips do not pull it); a frame's excess is its increment less the scaled
//! true move, noise where it is within a few spreads of the moving frames' own (a median
//! absolute deviation), a slip beyond that. Consecutive slipping frames are one slip, its
//! length the odometry it counted — the model's `slip_length_m` is the metres turned while
//! slipping, and `slips_per_m` slips per metre turned.

use crate::perception::flow::median;

/// A frame moves when the truth moved at least this, m.
const MOVING_M: f64 = 0.002;
/// An excess beyond this many noise spreads (and `MIN_SLIP_M`) is a slip.
const SLIP_SPREADS: f64 = 4.0;
/// The smallest excess counted as slipping in one frame, m.
const MIN_SLIP_M: f64 = 0.003;
/// Fewer moving frames than this in all runs teach nothing.
const MIN_FRAMES: usize = 100;
/// The spread of the scale between runs needs this many runs; with fewer the profile's is kept.
pub const MIN_RUNS_FOR_SCALE_SD: usize = 3;

/// What the runs' odometry did.
#[derive(Debug, Clone, PartialEq)]
pub struct MeasuredOdometry {
    /// Each run's scale (odometry over true travel).
    pub scales: Vec<f64>,
    /// Their spread about 1, where the estimator's prior is centred (None: fewer than
    /// `MIN_RUNS_FOR_SCALE_SD` runs).
    pub scale_sd: Option<f64>,
    /// Counting noise as a share of the increment.
    pub noise_frac: f64,
    pub slips: usize,
    pub turned_m: f64,
    pub slips_per_m: f64,
    /// Mean odometry counted during one slip, m (None: no slip seen).
    pub slip_length_m: Option<f64>,
}

/// One run's per-frame odometry (None where the frame has none) and true chainage.
pub struct OdometryRun<'a> {
    pub odometry_m: &'a [Option<f64>],
    pub chainage_m: &'a [f64],
}

/// Frame-to-frame (odometry increment, true move) of one run, where both are known.
fn increments(run: &OdometryRun) -> Vec<(f64, f64)> {
    let n = run.odometry_m.len().min(run.chainage_m.len());
    (1..n)
        .filter_map(|i| {
            let (a, b) = (run.odometry_m[i - 1]?, run.odometry_m[i]?);
            Some((b - a, run.chainage_m[i] - run.chainage_m[i - 1]))
        })
        .collect()
}

/// Measure the runs' odometry; None when they hold too few moving frames with odometry.
pub fn measure(runs: &[OdometryRun]) -> Option<MeasuredOdometry> {
    let per_run: Vec<Vec<(f64, f64)>> = runs.iter().map(increments).collect();
    let moving = |v: &[(f64, f64)]| -> Vec<(f64, f64)> {
        v.iter()
            .copied()
            .filter(|(_, dx)| dx.abs() >= MOVING_M)
            .collect()
    };
    if per_run.iter().map(|v| moving(v).len()).sum::<usize>() < MIN_FRAMES {
        return None;
    }
    // Each run's scale (None: the run never moved with odometry), in run order.
    let mut run_scales: Vec<Option<f64>> = Vec::new();
    let mut residual_fracs = Vec::new();
    for v in &per_run {
        let mut ratios: Vec<f64> = moving(v).iter().map(|(d, dx)| d / dx).collect();
        if ratios.is_empty() {
            run_scales.push(None);
            continue;
        }
        let s = median(&mut ratios);
        residual_fracs.extend(moving(v).iter().map(|(d, dx)| (d - s * dx) / dx.abs()));
        run_scales.push(Some(s));
    }
    let scales: Vec<f64> = run_scales.iter().flatten().copied().collect();
    // The noise: a robust spread of the moving frames' relative residual (MAD × 1.4826).
    let mut abs_dev: Vec<f64> = residual_fracs.iter().map(|r| r.abs()).collect();
    let noise_frac = 1.4826 * median(&mut abs_dev);
    let (mut slips, mut turned, mut counted) = (0usize, 0.0, Vec::new());
    for (v, s) in per_run.iter().zip(&run_scales) {
        let Some(s) = s else { continue };
        let mut current: Option<f64> = None;
        for (d, dx) in v {
            turned += d.abs();
            let excess = d - s * dx;
            let limit = (SLIP_SPREADS * noise_frac * dx.abs()).max(MIN_SLIP_M);
            if excess > limit {
                *current.get_or_insert(0.0) += d.abs();
            } else if let Some(len) = current.take() {
                slips += 1;
                counted.push(len);
            }
        }
        if let Some(len) = current {
            slips += 1;
            counted.push(len);
        }
    }
    // About 1, not about the runs' mean: the estimator draws each hypothesis's scale
    // about 1, so a robot that reads 3 % long on every run needs a prior that reaches it.
    let scale_sd = (scales.len() >= MIN_RUNS_FOR_SCALE_SD).then(|| {
        (scales.iter().map(|s| (s - 1.0).powi(2)).sum::<f64>() / scales.len() as f64).sqrt()
    });
    Some(MeasuredOdometry {
        scales,
        scale_sd,
        noise_frac,
        slips,
        turned_m: turned,
        slips_per_m: slips as f64 / turned.max(1e-9),
        slip_length_m: (!counted.is_empty())
            .then(|| counted.iter().sum::<f64>() / counted.len() as f64),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// A run at 0.03 m a frame with odometry `scale` × the move, ±0.2 % noise, and slips
    /// that over-count 0.025 m a frame over `slip_frames` frames starting at each of `at`.
    fn run(
        scale: f64,
        at: &[usize],
        slip_frames: usize,
        seed: u64,
    ) -> (Vec<Option<f64>>, Vec<f64>) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let (mut x, mut o) = (vec![0.0], vec![Some(0.0)]);
        for i in 1..1000 {
            // Stands still a tenth of the time.
            let dx = if i % 10 == 0 { 0.0 } else { 0.03 };
            let slip = at.iter().any(|a| i >= *a && i < a + slip_frames);
            let d =
                scale * dx * (1.0 + rng.gen_range(-0.002..0.002)) + if slip { 0.025 } else { 0.0 };
            x.push(x[i - 1] + dx);
            o.push(Some(o[i - 1].unwrap() + d));
        }
        (o, x)
    }

    #[test]
    fn scale_noise_and_slips_are_measured_from_the_truth() {
        let runs = [
            run(1.04, &[100, 500], 8, 1),
            run(0.97, &[300], 8, 2),
            run(1.01, &[200, 600, 800], 8, 3),
        ];
        let refs: Vec<OdometryRun> = runs
            .iter()
            .map(|(o, x)| OdometryRun {
                odometry_m: o,
                chainage_m: x,
            })
            .collect();
        let m = measure(&refs).expect("enough frames");
        for (got, want) in m.scales.iter().zip([1.04, 0.97, 1.01]) {
            assert!((got - want).abs() < 0.002, "scale {got} for {want}");
        }
        // √((0.04² + 0.03² + 0.01²) / 3) about 1.
        let sd = m.scale_sd.expect("three runs");
        assert!((sd - 0.0294).abs() < 0.002, "{sd}");
        assert!(m.noise_frac < 0.003, "{}", m.noise_frac);
        assert_eq!(m.slips, 6);
        // Each slip turned 8 frames of a scaled 0.03 m move plus 0.025 m, standing frames
        // included (0.025 alone).
        let len = m.slip_length_m.unwrap();
        assert!(len > 0.38 && len < 0.46, "{len}");
        assert!((m.slips_per_m - 6.0 / m.turned_m).abs() < 1e-12);
    }

    #[test]
    fn a_run_without_odometry_among_others_does_not_shift_their_scales() {
        let x: Vec<f64> = (0..1000).map(|i| i as f64 * 0.03).collect();
        let none = vec![None; 1000];
        let (o, xs) = run(1.05, &[400], 8, 5);
        let m = measure(&[
            OdometryRun {
                odometry_m: &none,
                chainage_m: &x,
            },
            OdometryRun {
                odometry_m: &o,
                chainage_m: &xs,
            },
        ])
        .unwrap();
        assert_eq!(m.scales.len(), 1);
        assert!((m.scales[0] - 1.05).abs() < 0.002, "{:?}", m.scales);
        assert_eq!(m.slips, 1);
    }

    #[test]
    fn runs_without_odometry_teach_nothing() {
        let x: Vec<f64> = (0..1000).map(|i| i as f64 * 0.03).collect();
        let o = vec![None; 1000];
        let r = OdometryRun {
            odometry_m: &o,
            chainage_m: &x,
        };
        assert_eq!(measure(&[r]), None);
    }

    #[test]
    fn one_run_keeps_the_profiles_scale_spread() {
        let (o, x) = run(1.02, &[], 8, 4);
        let m = measure(&[OdometryRun {
            odometry_m: &o,
            chainage_m: &x,
        }])
        .unwrap();
        assert_eq!(m.scale_sd, None);
        assert_eq!(m.slips, 0);
        assert_eq!(m.slip_length_m, None);
    }
}
