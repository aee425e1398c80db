//! The two-view defect position on synthetic pairs: the synthesiser renders the demo pipe
//! with one defect of known place from two camera positions a known distance apart; the
//! measured range must be within tolerance of the truth, and a box with nothing in it must
//! fail with a typed reason. `-- --nocapture` prints the accuracy table docs/defects-geometry.md
//! quotes.

use nalgebra::Vector3;
use opencv::core::Mat;
use opencv::imgproc;
use opencv::prelude::*;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use pipescout::perception::geometry::bore::{intrusion, PipeAxis};
use pipescout::perception::geometry::two_view::{
    measure_through, BoxMatching, DefectPosition, TwoViewFailure, TwoViewParams, View, Waypoint,
};
use pipescout::perception::geometry::{CameraModel, PixelBox};
use pipescout::profile::{Profile, SynthDefect};
use pipescout::synth::look::Family;
use pipescout::synth::render::{project, CameraPose, Intrinsics};
use pipescout::synth::world::{self, Variation, World};

/// The demo pipe with one defect (nothing else within reach of the camera's view of it).
fn world_with(defect: SynthDefect, seed: u64) -> (Profile, World) {
    let mut profile = Profile::demo();
    let mut params = profile.synth.clone().unwrap_or_default();
    params.defects = vec![defect];
    profile.synth = Some(params.clone());
    let w = world::build(
        &profile,
        &params,
        Variation::Plain,
        Family::Concrete,
        &mut ChaCha8Rng::seed_from_u64(seed),
        &mut pipescout::synth::world_rng(seed),
    );
    (profile, w)
}

fn pose_at(w: &World, z_m: f64) -> CameraPose {
    CameraPose {
        z_m,
        x_m: w.mount.x_m,
        y_m: w.mount.y_m,
        yaw_rad: w.mount.yaw_rad,
        pitch_rad: w.mount.pitch_rad,
        gain: 1.0,
    }
}

/// The camera at `z_m`, turned from its mount by `sway_rad` (yaw, pitch): how a robot's
/// camera sways between two views.
fn swayed(w: &World, z_m: f64, sway_rad: (f64, f64)) -> CameraPose {
    let p = pose_at(w, z_m);
    CameraPose {
        yaw_rad: p.yaw_rad + sway_rad.0,
        pitch_rad: p.pitch_rad + sway_rad.1,
        ..p
    }
}

fn grey_frame(w: &World, k: &Intrinsics, pose: &CameraPose) -> Mat {
    let mut buf = Vec::new();
    w.scene.render(pose, k, &mut buf);
    let bgr = Mat::from_slice(&buf)
        .and_then(|m| m.reshape(3, k.height as i32).and_then(|m| m.try_clone()))
        .unwrap();
    let mut grey = Mat::default();
    imgproc::cvt_color_def(&bgr, &mut grey, imgproc::COLOR_BGR2GRAY).unwrap();
    grey
}

/// The box around a wall patch (clock angle ± `half_arc_rad`, chainage ± `half_len_m`) as the
/// camera at `z_m` sees it: what a detector would hand over.
fn wall_box(
    w: &World,
    k: &Intrinsics,
    pose: &CameraPose,
    d: &SynthDefect,
    half_arc: f64,
    half_len: f64,
) -> PixelBox {
    let r = w.scene.radius_m;
    let a0 = d.clock / 12.0 * std::f64::consts::TAU;
    let (mut x0, mut y0, mut x1, mut y1) = (f64::MAX, f64::MAX, f64::MIN, f64::MIN);
    for i in 0..=8 {
        for j in 0..=8 {
            let a = a0 + half_arc * (i as f64 / 4.0 - 1.0);
            let z = d.chainage_m + half_len * (j as f64 / 4.0 - 1.0);
            if let Some((u, v)) = project(pose, k, [r * a.sin(), -r * a.cos(), z]) {
                (x0, y0, x1, y1) = (x0.min(u), y0.min(v), x1.max(u), y1.max(v));
            }
        }
    }
    let (x0, y0) = (x0.max(0.0), y0.max(0.0));
    let (x1, y1) = (x1.min(k.width as f64 - 1.0), y1.min(k.height as f64 - 1.0));
    PixelBox::new(x0, y0, x1 - x0, y1 - y0)
}

/// The defect's centre on the wall in the camera frame of a camera at `z_m` (plain pipe: the
/// camera looks along the axis, `mount` below it).
fn truth_in_camera(w: &World, d: &SynthDefect, z_m: f64) -> Vector3<f64> {
    let r = w.scene.radius_m;
    let a = d.clock / 12.0 * std::f64::consts::TAU;
    Vector3::new(
        r * a.sin() - w.mount.x_m,
        -r * a.cos() - w.mount.y_m,
        d.chainage_m - z_m,
    )
}

/// The synthetic camera's model as OpenCV's convention has it: the renderer samples pixel
/// (u, v) at (u + ½, v + ½) of the profile's pinhole, OpenCV puts a pixel's centre at its
/// integer coordinates, so a calibration of the synthetic camera finds the principal point
/// half a pixel up and left of the profile's (a 0.5 px epipole error is 0.5–2 % of range,
/// left and right of the picture in opposite senses, measured).
fn camera_of(profile: &Profile) -> CameraModel {
    let cam = CameraModel::of(&profile.camera, profile.camera.width as i32);
    CameraModel {
        cx: cam.cx - 0.5,
        cy: cam.cy - 0.5,
        ..cam
    }
}

/// The two-view measurement with the default parameters and the bore's radius (what a
/// survey knows from its profile).
fn measure_pair(
    first: (&Mat, Option<PixelBox>),
    second: (&Mat, Option<PixelBox>),
    (cam, bore_radius_m): (&CameraModel, f64),
    travelled_m: f64,
    matching: BoxMatching,
) -> Result<DefectPosition, TwoViewFailure> {
    measure_via(
        first,
        &[],
        second,
        (cam, bore_radius_m),
        travelled_m,
        matching,
    )
}

/// [`measure_pair`] through the frames taken on the way (`between`: grey frame and metres
/// after the first view), as a survey keeps them.
fn measure_via(
    first: (&Mat, Option<PixelBox>),
    between: &[(Mat, f64)],
    second: (&Mat, Option<PixelBox>),
    (cam, bore_radius_m): (&CameraModel, f64),
    travelled_m: f64,
    matching: BoxMatching,
) -> Result<DefectPosition, TwoViewFailure> {
    let ways: Vec<Waypoint> = between
        .iter()
        .map(|(g, m)| Waypoint {
            grey: g,
            from_first_m: *m,
        })
        .collect();
    measure_through(
        (
            View {
                grey: first.0,
                bbox: first.1,
            },
            &ways,
            View {
                grey: second.0,
                bbox: second.1,
            },
        ),
        cam,
        travelled_m,
        &TwoViewParams {
            matching,
            bore_radius_m: Some(bore_radius_m),
            ..TwoViewParams::default()
        },
    )
}

/// Where the first camera's ray along `dir` (camera frame) meets the pipe wall: the true
/// place of whatever was triangulated in that direction (synthetic defects are painted on
/// the wall, so every matched point lies on it).
fn wall_along(w: &World, dir: &Vector3<f64>) -> Vector3<f64> {
    let (ox, oy) = (w.mount.x_m, w.mount.y_m);
    let d = dir.normalize();
    let a = d.x * d.x + d.y * d.y;
    let b = 2.0 * (ox * d.x + oy * d.y);
    let c = ox * ox + oy * oy - w.scene.radius_m.powi(2);
    let t = (-b + (b * b - 4.0 * a * c).sqrt()) / (2.0 * a);
    d * t
}

/// Survey cadence: the detector runs, and its frames are kept, every 5 cm of travel.
const FRAME_EVERY_M: f64 = 0.05;

/// The frames a survey keeps between a camera at `z1` and one at `z2`, every
/// [`FRAME_EVERY_M`], the camera's turn growing evenly to the second view's `sway_rad`:
/// (grey frame, metres after the first view).
fn frames_between(
    w: &World,
    k: &Intrinsics,
    (z1, z2): (f64, f64),
    sway_rad: (f64, f64),
) -> Vec<(Mat, f64)> {
    let mut out = Vec::new();
    let mut at_m = FRAME_EVERY_M;
    while at_m < z2 - z1 - 1e-6 {
        let f = at_m / (z2 - z1);
        let pose = swayed(w, z1 + at_m, (sway_rad.0 * f, sway_rad.1 * f));
        out.push((grey_frame(w, k, &pose), at_m));
        at_m += FRAME_EVERY_M;
    }
    out
}

/// One trial's truth and measurement.
struct Trial {
    world: World,
    /// Range of the defect patch's centre from the first camera, m.
    centre_m: f64,
    /// The measured position, the true range along its line of sight (m) and the measured
    /// intrusion (% of the diameter).
    got: Result<(DefectPosition, f64, f64), TwoViewFailure>,
}

/// Roots on the wall (the demo pipe, DN 450), seen from `ahead_m` along the pipe and again
/// `baseline_m` nearer with the camera turned by `sway_rad` (yaw, pitch), the world built
/// from `seed`.
fn roots_trial(
    (ahead_m, baseline_m, clock): (f64, f64, f64),
    sway_rad: (f64, f64),
    seed: u64,
    m: BoxMatching,
) -> Trial {
    roots_trial_spoilt((ahead_m, baseline_m, clock), sway_rad, seed, m, |_| {})
}

/// [`roots_trial`] with the frames on the way passed through `spoil` first (a frame lost
/// to a splash, a lamp's flicker).
fn roots_trial_spoilt(
    (ahead_m, baseline_m, clock): (f64, f64, f64),
    sway_rad: (f64, f64),
    seed: u64,
    m: BoxMatching,
    spoil: impl Fn(&mut Vec<(Mat, f64)>),
) -> Trial {
    let d = SynthDefect {
        class: "roots".into(),
        chainage_m: 10.6,
        clock,
        size: 0.4,
    };
    let (profile, w) = world_with(d.clone(), seed);
    let k = Intrinsics::of(&profile.camera);
    let cam = camera_of(&profile);
    let (z1, z2) = (d.chainage_m - ahead_m, d.chainage_m - ahead_m + baseline_m);
    let half_arc = 0.35 * d.size / w.scene.radius_m;
    let (c1, c2) = (pose_at(&w, z1), swayed(&w, z2, sway_rad));
    let (g1, g2) = (grey_frame(&w, &k, &c1), grey_frame(&w, &k, &c2));
    let b1 = wall_box(&w, &k, &c1, &d, half_arc, 0.5 * d.size);
    let b2 = wall_box(&w, &k, &c2, &d, half_arc, 0.5 * d.size);
    // The frames a survey keeps on the way: the motion is composed of short steps.
    let mut between = frames_between(&w, &k, (z1, z2), sway_rad);
    spoil(&mut between);
    let got = measure_via(
        (&g1, Some(b1)),
        &between,
        (&g2, Some(b2)),
        (&cam, w.scene.radius_m),
        baseline_m,
        m,
    );
    let centre_m = truth_in_camera(&w, &d, z1).norm();
    let got = got.map(|p| {
        let along = wall_along(&w, &p.position_m).norm();
        let pct = intrusion_pct(&w, &p);
        (p, along, pct)
    });
    Trial {
        world: w,
        centre_m,
        got,
    }
}

/// The accuracy table of docs/defects-geometry.md, on world seed `seed`: the range error
/// along the measured line of sight (what two views measure; the bearing comes from the
/// pixels), beside the patch centre's range, and the intrusion (truth 0 %: painted roots).
/// Returns the |range errors| by distance ahead and the number of pairs tried.
fn range_table(seed: u64, m: BoxMatching, sway: bool) -> (Vec<(f64, f64)>, Vec<f64>, usize) {
    let mut errors = Vec::new();
    let mut intrusions = Vec::new();
    let mut tried = 0;
    println!("world seed {seed}, {m:?} matching, sway {sway}:");
    println!("| ahead (m) | baseline (m) | clock | centre range (m) | range along sight: true → measured (m) | error | intrusion (% of D) | travel off truth (°) | points: median error, > 10 % off, with the true travel |");
    println!("|---|---|---|---|---|---|---|---|---|");
    for ahead in [0.3, 0.4, 0.6, 0.8, 1.0, 1.5, 2.0] {
        for base_frac in [0.1, 0.2, 0.3] {
            for clock in [2.0, 10.0] {
                let base = ahead * base_frac;
                tried += 1;
                let t = roots_trial((ahead, base, clock), sway_of(tried, sway), seed, m);
                let cell = match &t.got {
                    Ok((p, along, pct)) => {
                        let e = p.range_m / along - 1.0;
                        errors.push((ahead, e.abs()));
                        intrusions.push(*pct);
                        let split = error_split(&t.world, p, base);
                        format!(
                            "{along:.3} → {:.3} | {:+.1} % | {pct:.1} | {split}",
                            p.range_m,
                            e * 100.0
                        )
                    }
                    Err(e) => format!("— | {e} | — | —"),
                };
                println!(
                    "| {ahead} | {base:.2} | {clock} | {:.3} | {cell} |",
                    t.centre_m
                );
            }
        }
    }
    (errors, intrusions, tried)
}

/// Where the error of one measurement comes from (the synthetic camera drives along its
/// optical axis without turning, so the true travel is +z): how far the fitted direction of
/// travel is off it, the triangulated points' own range errors (each against the wall along
/// its own line of sight: matching and motion together), how many are more than 10 % off,
/// and the median point error once the same correspondences are triangulated with the true
/// travel (matching alone).
fn error_split(w: &World, p: &DefectPosition, base_m: f64) -> String {
    let truth = Vector3::z();
    let dir_err_deg = p.motion_dir.angle(&truth).to_degrees();
    let point_err = |q: &Vector3<f64>| q.norm() / wall_along(w, q).norm() - 1.0;
    let errs: Vec<f64> = p.points_m.iter().map(point_err).collect();
    let wild = errs.iter().filter(|e| e.abs() > 0.1).count();
    // The second view's ray of each point under the fitted motion (R = I), re-intersected
    // with the first view's ray for the true motion.
    let redone: Vec<f64> = p
        .points_m
        .iter()
        .filter_map(|q| {
            let b = q - p.motion_dir * base_m;
            let c2 = truth * base_m;
            let m = nalgebra::Matrix3x2::from_columns(&[*q, -b]);
            let x = (m.transpose() * m).try_inverse()? * m.transpose() * c2;
            let q2 = q * x[0];
            Some(point_err(&q2))
        })
        .collect();
    format!(
        "{dir_err_deg:.2} (sd {:.2} %) | {:+.1} %, {wild} of {}, {:+.1} %",
        p.range_sd_frac * 100.0,
        median(errs) * 100.0,
        p.points_m.len(),
        median(redone) * 100.0
    )
}

/// The second view's turn for pair `k` of a table with sway: 0.1–0.3° of yaw and pitch in
/// both senses, what the synthetic rig's random walk gives between frames a decimetre or two
/// apart (`truth.csv` of a survey run); none without.
fn sway_of(k: usize, sway: bool) -> (f64, f64) {
    if !sway {
        return (0.0, 0.0);
    }
    let yaw = [0.2, -0.3, 0.1, -0.15, 0.25][k % 5];
    let pitch = [-0.1, 0.2, 0.3, -0.25, 0.15][k % 5];
    (f64::to_radians(yaw), f64::to_radians(pitch))
}

/// The intrusion figure for a measured position: the axis where the rig's camera mount
/// puts it (camera frame = world − mount).
fn intrusion_pct(w: &World, p: &DefectPosition) -> f64 {
    let axis = PipeAxis::camera_parallel(w.mount.x_m, w.mount.y_m);
    intrusion(&p.points_m, &axis, 2.0 * w.scene.radius_m)
        .map_or(f64::NAN, |i| i.percent_of_diameter)
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v.get(v.len() / 2).copied().unwrap_or(f64::NAN)
}

/// What one seed's table measured.
struct Summary {
    measured: usize,
    tried: usize,
    /// Median |range error| of all, of those ≤ 1 m ahead and of those 1–2 m ahead.
    all: f64,
    near: f64,
    far: f64,
    intrusion: f64,
}

fn summary(seed: u64, m: BoxMatching, sway: bool) -> Summary {
    let (errors, intrusions, tried) = range_table(seed, m, sway);
    let within = |lo: f64, hi: f64| -> Vec<f64> {
        errors
            .iter()
            .filter(|(a, _)| *a > lo && *a <= hi)
            .map(|(_, e)| *e)
            .collect()
    };
    println!("seed {seed}, {m:?} matching, sway {sway}, by distance (as the paper's Fig. 12):");
    println!("| ahead (m) | measured | median abs error | worst |");
    println!("|---|---|---|---|");
    for ahead in [0.3, 0.4, 0.6, 0.8, 1.0, 1.5, 2.0] {
        let e = within(ahead - 0.01, ahead + 0.01);
        let worst = e.iter().copied().fold(f64::NAN, f64::max);
        println!(
            "| {ahead} | {} of 6 | {:.1} % | {:.1} % |",
            e.len(),
            median(e.clone()) * 100.0,
            worst * 100.0
        );
    }
    let s = Summary {
        measured: errors.len(),
        tried,
        all: median(errors.iter().map(|(_, e)| *e).collect()),
        near: median(within(0.0, 1.0)),
        far: median(within(1.0, 2.0)),
        intrusion: median(intrusions.iter().map(|v| v.abs()).collect()),
    };
    println!(
        "seed {seed} ({m:?}, sway {sway}): measured {} of {tried} pairs; median |range error| {:.1} % (≤ 1 m ahead {:.1} %, 1–2 m {:.1} %); median |intrusion error| {:.1} % of D",
        s.measured,
        s.all * 100.0,
        s.near * 100.0,
        s.far * 100.0,
        s.intrusion
    );
    s
}

/// What one seed's table must reach: at least `min_measured` pairs of 42 measured, the
/// medians within the bounds (fractions of range; intrusion in % of D).
struct Guard {
    min_measured: usize,
    near_max: f64,
    far_max: f64,
    intr_max: f64,
}

fn check(seed: u64, m: BoxMatching, sway: bool, g: &Guard) {
    let s = summary(seed, m, sway);
    assert!(
        s.measured >= g.min_measured,
        "seed {seed} (sway {sway}): only {} of {} measured",
        s.measured,
        s.tried
    );
    assert!(
        s.near <= g.near_max,
        "seed {seed} (sway {sway}): median range error to 1 m {:.1} %",
        s.near * 100.0
    );
    assert!(
        s.far <= g.far_max,
        "seed {seed} (sway {sway}): median range error 1–2 m {:.1} %",
        s.far * 100.0
    );
    assert!(
        s.intrusion <= g.intr_max,
        "seed {seed} (sway {sway}): median intrusion error {:.1} % of D",
        s.intrusion
    );
}

/// A frame on the way that gives no motion (a splash on the lens) is stepped round: the
/// chain ends that step at a neighbouring frame instead of failing the whole pair.
#[test]
fn a_frame_on_the_way_that_gives_no_motion_is_stepped_round() {
    // 1 m ahead, 0.45 m of travel: steps of 0.15 m through the frames kept every 5 cm. The
    // frame at the first step's end is blank (a splash on the lens): no step to it can be
    // fitted, so the chain steps to a neighbour instead of failing the whole pair.
    let blank_first_stop = |ways: &mut Vec<(Mat, f64)>| {
        let i = ways
            .iter()
            .position(|(_, m)| (m - 0.15).abs() < 1e-6)
            .expect("a frame at 0.15 m");
        let g = &ways[i].0;
        ways[i].0 = Mat::zeros(g.rows(), g.cols(), g.typ())
            .unwrap()
            .to_mat()
            .unwrap();
    };
    for seed in DEV_SEEDS {
        let t = roots_trial_spoilt(
            (1.0, 0.45, 2.0),
            (0.0, 0.0),
            seed,
            BoxMatching::Epipolar,
            blank_first_stop,
        );
        let (p, along, _) = t.got.unwrap_or_else(|e| panic!("seed {seed}: {e}"));
        let e = p.range_m / along - 1.0;
        assert!(
            e.abs() < 0.06,
            "seed {seed}: {:.3} m against {along:.3} m",
            p.range_m
        );
    }
}

/// The development seeds (the parameters were chosen looking at these). The bounds
/// asserted are what is measured (docs/defects-geometry.md), with a margin, so a
/// regression fails here.
#[test]
fn roots_range_on_synthetic_pairs_by_distance_dev_seeds() {
    for seed in DEV_SEEDS {
        check(seed, BoxMatching::Epipolar, false, &DEV);
    }
}

/// The same pairs with the second view's camera turned by 0.1–0.3° (a robot's sway): the
/// motion model must take it out. Measured 2026-12-22 with the frame's tracks unzoomed by
/// the wall's prediction: seeds 3 / 11 measured 38 / 39 of 42, to 1 m 1.5 / 0.9 %, 1–2 m
/// 3.1 / 3.0 % (before: 25 / 29, 2.7 / 2.6 %, 51.5 / 7.8 %); 2026-12-24 (s17) with the
/// joint ring's tracks masked: 39 / 40, 1.3 / 0.9 %, 1.4 / 1.9 % (without: 5.0 / 3.6 %
/// at 1–2 m).
#[test]
fn roots_range_with_the_camera_swaying_dev_seeds() {
    let g = Guard {
        min_measured: 32,
        near_max: 0.025,
        far_max: 0.04,
        intr_max: 5.0,
    };
    for seed in [3, 11] {
        check(seed, BoxMatching::Epipolar, true, &g);
    }
}

/// The paper's chain (ORB on the box's edges, Hamming matching) stays selectable and keeps
/// what it measured before the epipolar search replaced it as the default.
#[test]
fn the_orb_chain_still_ranges_the_dev_seeds() {
    for seed in [3, 11] {
        // Measured 2026-12-22 (the sway fit): 31 / 28 of 42, to 1 m 3.4 / 3.2 %, 1–2 m
        // 1.8 / 0.3 % (2026-12-20, R = I: 32 / 30, 4.4 / 4.0 %, 5.2 / 0.3 %).
        let g = Guard {
            min_measured: 25,
            near_max: 0.05,
            far_max: 0.10,
            intr_max: 5.0,
        };
        check(seed, BoxMatching::Orb, false, &g);
    }
}

/// Seeds 121, 122 and 123 are held out: run once with the final code, reported as such in
/// docs/defects-geometry.md; the guards were set before they were run.
#[test]
fn roots_range_on_synthetic_pairs_by_distance_held_out_seeds() {
    for seed in HELD_OUT_SEEDS {
        check(seed, BoxMatching::Epipolar, false, &HELD_OUT);
    }
}

/// The development worlds: 3 and 11 tuned on since 2026-12-18; 12, 31 and 32 were held out
/// on 2026-12-20, 51, 52 and 53 on 2026-12-22 (s9), 81, 82 and 83 on 2026-12-22 (s10), 91,
/// 92 and 93 on 2026-12-23 (s11, and seen again by the joint-ring mask's experiment of
/// s16), and once seen they became development seeds.
const DEV_SEEDS: [u64; 14] = [3, 11, 12, 31, 32, 51, 52, 53, 81, 82, 83, 91, 92, 93];
/// Chosen before session s17 landed the joint-ring mask, not looked at while developing.
const HELD_OUT_SEEDS: [u64; 3] = [121, 122, 123];
// Measured 2026-12-24 (s17) with the joint ring's tracks masked out of the motion fit
// (docs/defects-geometry.md): 1–2 m medians 1.1–2.8 % (without the mask 2.1–6.9 %: six
// of the fourteen seeds above 4 %, so this guard fails without it).
const DEV: Guard = Guard {
    min_measured: 32,
    near_max: 0.02,
    far_max: 0.04,
    intr_max: 5.0,
};
// Set before the held-out seeds 121, 122, 123 were run (2026-12-24, s17): the 1 m target
// (3 %) and the worst dev median at 1–2 m, each with a margin.
const HELD_OUT: Guard = Guard {
    min_measured: 34,
    near_max: 0.025,
    far_max: 0.045,
    intr_max: 5.0,
};

/// Two frames of bare wall (no defect drawn) 0.6 m ahead at 10 o'clock, 0.1 m apart, and
/// the box around half a metre of it (away from joints and the crack).
fn bare_wall() -> (World, CameraModel, Mat, Mat, PixelBox, PixelBox) {
    let d = SynthDefect {
        class: "crack".into(),
        chainage_m: 40.0,
        clock: 2.0,
        size: 0.3,
    };
    let (profile, w) = world_with(d.clone(), 3);
    let k = Intrinsics::of(&profile.camera);
    let cam = camera_of(&profile);
    let blank = SynthDefect {
        clock: 10.0,
        chainage_m: 10.9,
        ..d
    };
    let z1 = 10.3;
    let (c1, c2) = (pose_at(&w, z1), pose_at(&w, z1 + 0.1));
    let (g1, g2) = (grey_frame(&w, &k, &c1), grey_frame(&w, &k, &c2));
    let b1 = wall_box(&w, &k, &c1, &blank, 0.3, 0.1);
    let b2 = wall_box(&w, &k, &c2, &blank, 0.3, 0.1);
    (w, cam, g1, g2, b1, b2)
}

/// The first view's box measured, searched for in the second (no box there).
fn bare_measure(
    w: &World,
    cam: &CameraModel,
    (g1, g2): (&Mat, &Mat),
    b1: PixelBox,
) -> Result<DefectPosition, TwoViewFailure> {
    measure_pair(
        (g1, Some(b1)),
        (g2, None),
        (cam, w.scene.radius_m),
        0.1,
        BoxMatching::Epipolar,
    )
}

/// A box with nothing in it (the wall under it painted one flat grey in both views) gives
/// no position: a typed failure.
#[test]
fn a_textureless_box_gives_no_position() {
    let (w, cam, mut g1, mut g2, b1, b2) = bare_wall();
    for (g, b) in [(&mut g1, b1), (&mut g2, b2.grown(0.3, 320, 240))] {
        let rect = opencv::core::Rect::new(
            b.x_px as i32,
            b.y_px as i32,
            b.w_px.ceil() as i32 + 1,
            b.h_px.ceil() as i32 + 1,
        );
        imgproc::rectangle(
            g,
            rect,
            opencv::core::Scalar::all(90.0),
            -1,
            imgproc::LINE_8,
            0,
        )
        .unwrap();
    }
    let got = bare_measure(&w, &cam, (&g1, &g2), b1);
    assert!(
        matches!(
            got,
            Err(TwoViewFailure::TooFewEdges { .. }
                | TwoViewFailure::TooFewMatches { .. }
                | TwoViewFailure::TooFewInliers { .. })
        ),
        "{:?}",
        got.map(|p| (p.range_m, p.matches, p.inliers))
    );
}

/// Bare wall is not nothing: with Canny's thresholds relative to the box's contrast its
/// own texture has edges, and since the frame's tracks follow the wall's predicted zoom
/// the motion is good enough to range it (2026-12-22: 0.606 m, 191 points; before, a
/// typed failure). It must then be the wall's range along the measured line of sight.
#[test]
fn bare_wall_is_ranged_to_the_wall_or_refused() {
    let (w, cam, g1, g2, b1, _) = bare_wall();
    let got = bare_measure(&w, &cam, (&g1, &g2), b1);
    if let Ok(p) = got {
        let along = wall_along(&w, &p.position_m).norm();
        assert!(
            (p.range_m / along - 1.0).abs() <= 0.1,
            "ranged {:.3} m, the wall is {along:.3} m along that line",
            p.range_m
        );
    }
}
