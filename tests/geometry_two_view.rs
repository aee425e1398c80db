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

use pipescout::perception::geometry::two_view::{
    measure, DefectPosition, TwoViewFailure, TwoViewParams, View,
};
use pipescout::perception::geometry::{CameraModel, PixelBox};
use pipescout::profile::{Profile, SynthDefect};
use pipescout::synth::look::Family;
use pipescout::synth::render::{project, CameraPose, Intrinsics};
use pipescout::synth::world::{self, Variation, World};

/// The demo pipe with one defect (nothing else within reach of the camera's view of it).
fn world_with(defect: SynthDefect) -> (Profile, World) {
    let mut profile = Profile::demo();
    let mut params = profile.synth.clone().unwrap_or_default();
    params.defects = vec![defect];
    profile.synth = Some(params.clone());
    let w = world::build(
        &profile,
        &params,
        Variation::Plain,
        Family::Concrete,
        &mut ChaCha8Rng::seed_from_u64(3),
        &mut pipescout::synth::world_rng(3),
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

fn grey_frame(w: &World, k: &Intrinsics, z_m: f64) -> Mat {
    let mut buf = Vec::new();
    w.scene.render(&pose_at(w, z_m), k, &mut buf);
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
    z_m: f64,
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
            if let Some((u, v)) = project(&pose_at(w, z_m), k, [r * a.sin(), -r * a.cos(), z]) {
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

/// The two-view measurement with the default parameters.
fn measure_pair(
    first: (&Mat, Option<PixelBox>),
    second: (&Mat, Option<PixelBox>),
    cam: &CameraModel,
    travelled_m: f64,
) -> Result<DefectPosition, TwoViewFailure> {
    measure(
        View {
            grey: first.0,
            bbox: first.1,
        },
        View {
            grey: second.0,
            bbox: second.1,
        },
        cam,
        travelled_m,
        &TwoViewParams::default(),
    )
}

/// Roots on the wall (the demo pipe, DN 450), seen from `ahead_m` along the pipe and again
/// `baseline_m` nearer; the measured range against the true range of the patch's centre.
fn roots_trial(ahead_m: f64, baseline_m: f64, clock: f64) -> (f64, Result<f64, TwoViewFailure>) {
    let d = SynthDefect {
        class: "roots".into(),
        chainage_m: 10.6,
        clock,
        size: 0.4,
    };
    let (profile, w) = world_with(d.clone());
    let k = Intrinsics::of(&profile.camera);
    let cam = CameraModel::of(&profile.camera, profile.camera.width as i32);
    let (z1, z2) = (d.chainage_m - ahead_m, d.chainage_m - ahead_m + baseline_m);
    let half_arc = 0.35 * d.size / w.scene.radius_m;
    let (g1, g2) = (grey_frame(&w, &k, z1), grey_frame(&w, &k, z2));
    let b1 = wall_box(&w, &k, z1, &d, half_arc, 0.5 * d.size);
    let b2 = wall_box(&w, &k, z2, &d, half_arc, 0.5 * d.size);
    let got = measure_pair((&g1, Some(b1)), (&g2, Some(b2)), &cam, baseline_m);
    (truth_in_camera(&w, &d, z1).norm(), got.map(|p| p.range_m))
}

/// The accuracy table of docs/defects-geometry.md. The bound asserted is today's, far from
/// the paper's 3 % (see the doc): it keeps a regression from passing unseen, and it checks
/// that no trial gives a position without a reason or a failure without a type.
#[test]
fn roots_range_on_synthetic_pairs_by_distance() {
    let mut errors = Vec::new();
    println!("| range ahead (m) | baseline (m) | clock | true range (m) | measured (m) | error |");
    println!("|---|---|---|---|---|---|");
    for ahead in [0.3, 0.4, 0.6, 0.8, 1.0, 1.5, 2.0] {
        for base_frac in [0.1, 0.2, 0.3] {
            for clock in [2.0, 10.0] {
                let base = ahead * base_frac;
                let (truth, got) = roots_trial(ahead, base, clock);
                let cell = match &got {
                    Ok(r) => {
                        let e = r / truth - 1.0;
                        errors.push(e.abs());
                        format!("{r:.3} | {:+.1} %", e * 100.0)
                    }
                    Err(e) => format!("— | {e}"),
                };
                println!("| {ahead} | {base:.2} | {clock} | {truth:.3} | {cell} |");
            }
        }
    }
    errors.sort_by(f64::total_cmp);
    let median = errors.get(errors.len() / 2).copied().unwrap_or(f64::NAN);
    println!(
        "measured {} of 42 pairs; median |range error| {:.1} %",
        errors.len(),
        median * 100.0
    );
    assert!(errors.len() >= 4, "only {} pairs measured", errors.len());
    assert!(median < 0.25, "median range error {:.1} %", median * 100.0);
}

/// A box on bare wall (no defect, nothing drawn) has no edges to match: a typed failure,
/// not a position.
#[test]
fn a_textureless_box_is_refused_for_too_few_edges() {
    let d = SynthDefect {
        class: "crack".into(),
        chainage_m: 40.0,
        clock: 2.0,
        size: 0.3,
    };
    let (profile, w) = world_with(d.clone());
    let k = Intrinsics::of(&profile.camera);
    let cam = CameraModel::of(&profile.camera, profile.camera.width as i32);
    // Half a metre of wall at 10 o'clock, 0.6 m ahead, away from joints and the crack.
    let blank = SynthDefect {
        clock: 10.0,
        chainage_m: 10.9,
        ..d
    };
    let z1 = 10.3;
    let (g1, g2) = (grey_frame(&w, &k, z1), grey_frame(&w, &k, z1 + 0.1));
    let b1 = wall_box(&w, &k, z1, &blank, 0.3, 0.1);
    let got = measure_pair((&g1, Some(b1)), (&g2, None), &cam, 0.1);
    assert!(
        matches!(got, Err(TwoViewFailure::TooFewEdges { view: 1, .. })),
        "{got:?}"
    );
}
