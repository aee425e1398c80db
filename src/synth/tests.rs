//! Unit tests of the synthesiser's world variation: joint phase and the profile's known
//! joints, truth that agrees with the labels, a tilted camera's off-centre ring, reversals
//! and slips, and determinism for a seed.

use super::render::{ring_in_image, CameraPose, Intrinsics};
use super::world::{self, Variation};
use super::*;
use crate::profile::Segment;

fn world_of(profile: &Profile, variation: Variation, seed: u64) -> World {
    let params = profile.synth.clone().unwrap_or_default();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    world::build(
        profile,
        &params,
        variation,
        look::Family::Concrete,
        &mut rng,
        &mut world_rng(seed),
    )
}

fn intrinsics(profile: &Profile) -> Intrinsics {
    Intrinsics::of(&profile.camera)
}

fn segment(from: &str, to: &str) -> Segment {
    Segment {
        from: from.into(),
        to: to.into(),
        joint_spacing_m: None,
        diameter_mm: None,
        material: None,
        flow: None,
        first_joint_m: None,
        joints_m: None,
    }
}

/// The joints of `z` strictly between chainages `a` and `b`.
fn between(z: &[f64], a: f64, b: f64) -> Vec<f64> {
    z.iter().copied().filter(|j| *j > a && *j < b).collect()
}

#[test]
fn without_a_downstream_rocker_whole_pipes_run_to_the_chamber_wall() {
    let mut profile = Profile::demo();
    let l = profile.pipe.joint_spacing_m.unwrap();
    let mut params = profile.synth.clone().unwrap_or_default();
    params.world.downstream_rocker_rate = 0.0;
    profile.synth = Some(params);
    for seed in 1..=10 {
        let w = world_of(&profile, Variation::World, seed);
        let z = w.joint_chainages();
        for (i, mh) in profile.manholes.windows(2).enumerate() {
            let seg = between(&z, mh[0].chainage_m, mh[1].chainage_m);
            // Every pipe whole (L within a centimetre): no cut pipe, no rocker before the wall.
            for p in seg.windows(2) {
                assert!((p[1] - p[0] - l).abs() <= 0.011, "seed {seed}: {p:?}");
            }
            // The last pipe is cut at the wall: at least 0.2 m of it, at most a whole one.
            let into_wall = w.chambers[i + 1].z0_m - seg.last().unwrap();
            assert!(
                into_wall >= 0.2 && into_wall <= l + 0.21,
                "seed {seed}, segment {i}: last joint {into_wall:.3} m short of the mouth"
            );
        }
    }
}

#[test]
fn world_first_joint_lies_within_l_past_the_mouth_and_mostly_not_at_l() {
    let profile = Profile::demo();
    let l = profile.pipe.joint_spacing_m.unwrap();
    let (mut off_grid, mut segments) = (0, 0);
    for seed in 1..=20 {
        let w = world_of(&profile, Variation::World, seed);
        let z = w.joint_chainages();
        for (i, mh) in profile.manholes.windows(2).enumerate() {
            let mouth = w.chambers[i].z1_m;
            let first = z
                .iter()
                .copied()
                .find(|j| *j > mh[0].chainage_m && *j < mh[1].chainage_m)
                .expect("every segment has joints");
            let past = first - mouth;
            assert!(
                past > 0.0 && past <= l,
                "seed {seed}, segment {i}: first joint {past} m past the mouth"
            );
            segments += 1;
            off_grid +=
                usize::from(((first - mh[0].chainage_m) - l).abs() > 0.05 && past < l - 0.05);
            // Consecutive joints: whole pipes, a cut one, rockers; never longer than L.
            let seg = between(&z, mh[0].chainage_m, mh[1].chainage_m);
            for p in seg.windows(2) {
                assert!(p[1] - p[0] > 0.0 && p[1] - p[0] <= l + 0.011, "{p:?}");
            }
            let last_rocker = w.chambers[i + 1].z0_m - seg.last().unwrap();
            assert!(last_rocker > 0.0 && last_rocker <= 1.21, "{last_rocker}");
        }
    }
    assert!(
        off_grid * 10 >= segments * 8,
        "{off_grid} of {segments} segments start off the k·L grid"
    );
    // The plain variation keeps the grid.
    let plain = world_of(&profile, Variation::Plain, 1).joint_chainages();
    assert!((plain[0] - l).abs() <= 0.02, "{}", plain[0]);
}

#[test]
fn profile_first_joint_and_joint_list_are_honoured() {
    let mut profile = Profile::demo();
    let mut s1 = segment("MH1", "MH2");
    s1.first_joint_m = Some(1.3);
    let mut s2 = segment("MH2", "MH3");
    s2.joints_m = Some(vec![21.1, 22.5, 25.0, 31.75]);
    profile.segments = vec![s1, s2];
    profile.validate().unwrap();
    for variation in [Variation::Plain, Variation::World] {
        for seed in [1, 2] {
            let z = world_of(&profile, variation, seed).joint_chainages();
            let first = z[0];
            assert!((first - 1.3).abs() <= 0.02, "{variation:?}: first {first}");
            let second: Vec<f64> = z.iter().copied().filter(|j| *j > 20.0).collect();
            assert_eq!(second, vec![21.1, 22.5, 25.0, 31.75], "{variation:?}");
        }
    }
    // eval's fallback (no truth_joints.csv) reads the same layout.
    let z = joint_chainages(&profile, 0.0, &mut rand::rngs::mock::StepRng::new(0, 0));
    assert_eq!(z[0], 1.3);
    assert_eq!(z[1], 3.3);
}

#[test]
fn tilted_off_axis_camera_sees_an_off_centre_ring() {
    let profile = Profile::demo();
    let k = intrinsics(&profile);
    let mut w = world_of(&profile, Variation::Plain, 3);
    let r = w.scene.radius_m;
    let jz = 6.0;
    let mut jl = w.scene.look.joint(&mut ChaCha8Rng::seed_from_u64(9));
    (jl.coverage, jl.gap_m, jl.gap_albedo, jl.band_m) = (1.0, 0.03, 0.05, 0.0);
    w.scene.chambers.clear();
    w.scene.defects.clear();
    w.scene.water.level_frac = 0.0;
    let pose = CameraPose {
        z_m: jz - 0.7,
        x_m: 0.15 * r,
        y_m: -0.1 * r,
        yaw_rad: 5f64.to_radians(),
        pitch_rad: (-4f64).to_radians(),
        gain: 1.0,
    };
    w.scene.joints = Vec::new();
    let (mut without, mut with) = (Vec::new(), Vec::new());
    w.scene.render(&pose, &k, &mut without);
    w.scene.joints = vec![(jz, jl)];
    w.scene.render(&pose, &k, &mut with);
    // The ring is where the joint darkened the picture.
    let (mut n, mut su, mut sv) = (0.0, 0.0, 0.0);
    let (mut umin, mut umax, mut vmin, mut vmax) = (f64::MAX, 0.0f64, f64::MAX, 0.0f64);
    for v in 0..k.height {
        for u in 0..k.width {
            let i = (v * k.width + u) * 3;
            if (without[i + 1] as i32 - with[i + 1] as i32) > 12 {
                let (uf, vf) = (u as f64, v as f64);
                n += 1.0;
                su += uf;
                sv += vf;
                (umin, umax, vmin, vmax) = (umin.min(uf), umax.max(uf), vmin.min(vf), vmax.max(vf));
            }
        }
    }
    assert!(n > 200.0, "the ring darkened only {n} pixels");
    // The ring is whole in the image here: its box's middle is its centre.
    let (cu, cv) = ((umin + umax) / 2.0, (vmin + vmax) / 2.0);
    let predicted = ring_in_image(&pose, &k, r, jz).unwrap();
    let off = ((cu - k.cx).powi(2) + (cv - k.cy).powi(2)).sqrt();
    assert!(
        off > 15.0,
        "ring centre ({cu}, {cv}) is {off} px from the principal point"
    );
    assert!(
        (cu - predicted.cx).abs() < 6.0 && (cv - predicted.cy).abs() < 6.0,
        "ring centre ({cu}, {cv}), projection says ({}, {})",
        predicted.cx,
        predicted.cy
    );
    assert!((su / n - cu).abs() < 25.0 && (sv / n - cv).abs() < 25.0);
}

fn csv_rows(path: &Path) -> Vec<Vec<String>> {
    std::fs::read_to_string(path)
        .unwrap()
        .lines()
        .skip(1)
        .map(|l| l.split(',').map(str::to_string).collect())
        .collect()
}

fn num(s: &str) -> f64 {
    s.parse().unwrap_or_else(|_| panic!("not a number: {s:?}"))
}

/// A few metres of the demo pipe in the world variation, with frequent stops, reversals and
/// slips so a short run shows them.
fn short_world_run(dir: &Path, seed: u64) -> PathBuf {
    let mut profile = Profile::demo();
    let synth = profile.synth.as_mut().unwrap();
    synth.variation = "world".into();
    synth.world.reversal_rate = 1.0;
    synth.world.slips_per_10m = 8.0;
    let out = dir.join(format!("run{seed}"));
    let opts = SynthOptions {
        seed,
        max_length_m: Some(5.0),
        fps: Some(4.0),
        ..SynthOptions::default()
    };
    synthesize(&profile, &out, &opts).unwrap();
    out
}
use std::path::PathBuf;

#[test]
fn world_truth_agrees_with_labels_and_shows_reversals_and_slips() {
    let tmp = tempfile::tempdir().unwrap();
    let run = short_world_run(tmp.path(), 4);
    let profile = Profile::demo();
    let k = intrinsics(&profile);
    let r = profile.pipe.diameter_mm / 2000.0;
    let band = profile.detection.ring.band_frac;
    let half_h = profile.camera.height as f64 / 2.0;
    let labels = csv_rows(&run.join("labels.csv"));
    let truth = csv_rows(&run.join("truth.csv"));
    let odo = csv_rows(&run.join("run.csv"));
    let joints: Vec<f64> = csv_rows(&run.join("truth_joints.csv"))
        .iter()
        .map(|j| num(&j[1]))
        .collect();
    assert_eq!(labels.len(), truth.len());
    let (mut labelled, mut reversed, mut slipped) = (0, false, false);
    for (i, (lab, t)) in labels.iter().zip(&truth).enumerate() {
        let pose = CameraPose {
            z_m: num(&t[1]),
            x_m: num(&t[4]),
            y_m: num(&t[5]),
            yaw_rad: num(&t[6]).to_radians(),
            pitch_rad: num(&t[7]).to_radians(),
            gain: 1.0,
        };
        let in_band = joints.iter().any(|j| {
            ring_in_image(&pose, &k, r, *j).is_some_and(|ring| {
                ring.r >= band[0] * half_h - 1.0 && ring.r <= band[1] * half_h + 1.0
            })
        });
        if lab[1] == "1" {
            labelled += 1;
            assert!(
                in_band,
                "frame {i} is labelled a joint with no truth joint in the band"
            );
            // And independently of the projection: a joint a plausible distance ahead.
            assert!(joints.iter().any(|j| {
                let d = j - pose.z_m;
                d > 0.5 * profile.camera.fy * r / (band[1] * half_h)
                    && d < 1.5 * profile.camera.fy * r / (band[0] * half_h)
            }));
        }
        if i > 0 {
            let (z0, z1) = (num(&truth[i - 1][1]), num(&t[1]));
            let (o0, o1) = (num(&odo[i - 1][2]), num(&odo[i][2]));
            reversed |= z1 < z0 - 1e-4;
            slipped |= (z1 - z0).abs() < 1e-5 && o1 > o0 + 0.005;
        }
    }
    assert!(labelled > 0, "no joint frames in 5 m");
    assert!(
        reversed,
        "no reversal in a run where every stop ends in one"
    );
    assert!(
        slipped,
        "no frame where odometry ran on while the robot stood"
    );
    let landmarks = std::fs::read_to_string(run.join("truth_landmarks.csv")).unwrap();
    assert!(landmarks.starts_with("kind,chainage_m,end_m,clock,size_m,visible,manhole\n"));
    assert!(landmarks.contains("\nchamber,") && landmarks.contains("\nmouth,"));
}

#[test]
fn world_run_is_deterministic_for_a_seed() {
    let tmp = tempfile::tempdir().unwrap();
    let (a, b) = (tmp.path().join("a"), tmp.path().join("b"));
    for out in [&a, &b] {
        std::fs::create_dir_all(out).unwrap();
        let r = short_world_run(out, 6);
        assert!(r.exists());
    }
    let (a, b) = (a.join("run6"), b.join("run6"));
    for f in [
        "run.csv",
        "labels.csv",
        "truth.csv",
        "truth_joints.csv",
        "truth_landmarks.csv",
        "frames/000000.jpg",
        "frames/000030.jpg",
    ] {
        assert!(
            std::fs::read(a.join(f)).unwrap() == std::fs::read(b.join(f)).unwrap(),
            "{f} differs"
        );
    }
    let plain = world_of(&Profile::demo(), Variation::Plain, 6).joint_chainages();
    let world = world_of(&Profile::demo(), Variation::World, 6).joint_chainages();
    assert_ne!(plain, world);
}

/// `cargo test --release --lib save_world_samples -- --ignored`: a few world frames as PNG in
/// /tmp/synth-samples, to look at.
#[test]
#[ignore = "writes sample frames for a person to look at"]
fn save_world_samples() {
    use opencv::prelude::*;
    let dir = Path::new("/tmp/synth-samples");
    std::fs::create_dir_all(dir).unwrap();
    for (name, toml) in [
        ("demo", None),
        ("pipe2", Some("profiles/pipe2-300mm-50m.toml")),
    ] {
        let mut profile = match toml {
            None => Profile::demo(),
            Some(p) => Profile::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join(p)).unwrap(),
        };
        let synth = profile.synth.get_or_insert_with(Default::default);
        synth.variation = "world".into();
        synth.look = "concrete".into();
        let k = intrinsics(&profile);
        for seed in [2, 5] {
            let w = world_of(&profile, Variation::World, seed);
            let mut spots: Vec<(String, f64)> = Vec::new();
            if let Some(l) = w.scene.laterals.first() {
                spots.push(("lateral".into(), l.z_m - 0.9));
            }
            if let Some(d) = w.scene.debris.first() {
                spots.push(("debris".into(), d.z0_m - 0.8));
            }
            let j = w
                .joints
                .iter()
                .find(|j| j.partial)
                .or(w.joints.get(2))
                .unwrap();
            spots.push(("joint".into(), j.chainage_m - 0.8));
            spots.push(("chamber".into(), w.chambers[1].z0_m - 0.9));
            for (what, z) in spots {
                let m = w.mount;
                let pose = CameraPose {
                    z_m: z,
                    x_m: m.x_m,
                    y_m: m.y_m,
                    yaw_rad: m.yaw_rad,
                    pitch_rad: m.pitch_rad,
                    gain: 1.0,
                };
                let mut buf = Vec::new();
                w.scene.render(&pose, &k, &mut buf);
                let img = opencv::core::Mat::from_slice(&buf).unwrap();
                let img = img
                    .reshape(3, k.height as i32)
                    .unwrap()
                    .try_clone()
                    .unwrap();
                let path = dir.join(format!("{name}-seed{seed}-{what}.png"));
                opencv::imgcodecs::imwrite(
                    path.to_str().unwrap(),
                    &img,
                    &opencv::core::Vector::new(),
                )
                .unwrap();
            }
        }
    }
}

/// A settled deposit under the water line is never seen (`visible_px` 0), the roots on
/// the wall beside it are, and with the water let out the deposit is seen too.
#[test]
fn a_defect_under_the_water_line_is_never_in_view() {
    let profile = Profile::demo();
    let k = intrinsics(&profile);
    let mut w = world_of(&profile, Variation::Plain, 3);
    w.scene.chambers.clear();
    let defect = |class: &str, z_m: f64, clock: f64| SceneDefect {
        class: class.into(),
        z_m,
        clock_rad: clock / 12.0 * std::f64::consts::TAU,
        size_m: 0.5,
        shade: 1.0,
    };
    // A deposit of size 0.5 stands 0.175 of the radius above the invert.
    w.scene.defects = vec![
        defect("settled_deposit", 4.0, 6.0),
        defect("roots", 4.0, 2.0),
    ];
    w.scene.water.wobble = 0.0;
    let mut seen_with_water = |level: f32| {
        w.scene.water.level_frac = level;
        let mut sight = DefectSight::new(2);
        let mut full = Vec::new();
        for step in 0..20 {
            let pose = CameraPose {
                z_m: 1.5 + 0.1 * step as f64,
                x_m: 0.0,
                y_m: 0.0,
                yaw_rad: 0.0,
                pitch_rad: 0.0,
                gain: 1.0,
            };
            w.scene.render(&pose, &k, &mut full);
            sight.look(&mut w.scene, &pose, &k, &full);
        }
        assert_eq!(w.scene.defects.len(), 2, "the scene keeps its defects");
        sight.most_px
    };
    let deep = seen_with_water(0.3);
    assert_eq!(
        deep[0], 0,
        "a deposit under 0.3 of the radius of water was seen"
    );
    assert!(deep[1] > 100, "the roots showed {} px", deep[1]);
    let dry = seen_with_water(0.0);
    assert!(
        dry[0] > 100,
        "the deposit in a dry pipe showed {} px",
        dry[0]
    );
}
