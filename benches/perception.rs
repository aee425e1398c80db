//! Criterion benches of the per-frame stages on one core: the ring detector, Hough circles,
//! ORB features and the whole pipeline (decode → records), at 320×240 and 720×576, on frames
//! rendered by the synthesiser. `cargo bench --bench perception`.

use criterion::{criterion_group, criterion_main, Criterion};
use pipescout::perception::ring::RingDetector;
use pipescout::perception::{to_working_grey, Geometry};
use pipescout::profile::{DetectorKind, Profile};
use pipescout::source::{decode_image, Frame};
use pipescout::survey::Pipeline;
use pipescout::synth::{synthesize, SynthOptions};

fn frames_for(profile: &Profile) -> Vec<Vec<u8>> {
    let dir = std::env::temp_dir().join(format!(
        "pipescout-crit-{}-{}",
        std::process::id(),
        profile.camera.width
    ));
    let _ = std::fs::remove_dir_all(&dir);
    let opts = SynthOptions {
        seed: 9,
        max_length_m: Some(4.0),
        ..SynthOptions::default()
    };
    synthesize(profile, &dir, &opts).expect("render bench frames");
    let mut names: Vec<_> = std::fs::read_dir(dir.join("frames"))
        .expect("frames")
        .filter_map(|e| e.ok())
        .map(|e| e.path())
        .collect();
    names.sort();
    let out = names
        .iter()
        .step_by(4)
        .map(|p| std::fs::read(p).expect("frame"))
        .collect();
    let _ = std::fs::remove_dir_all(&dir);
    out
}

fn pal(profile: &Profile) -> Profile {
    let mut p = profile.clone();
    let s = 720.0 / p.camera.width as f64;
    p.camera.fx *= s;
    p.camera.fy *= s;
    p.camera.cx = 360.0;
    p.camera.cy = 288.0;
    p.camera.width = 720;
    p.camera.height = 576;
    p
}

fn bench(c: &mut Criterion) {
    opencv::core::set_num_threads(1).expect("single-threaded OpenCV");
    let demo = Profile::demo();
    for profile in [demo.clone(), pal(&demo)] {
        let size = format!("{}x{}", profile.camera.width, profile.camera.height);
        let jpegs = frames_for(&profile);
        let decoded: Vec<_> = jpegs
            .iter()
            .map(|b| decode_image(b).expect("decode"))
            .collect();
        let g = Geometry::for_profile(&profile);
        let greys: Vec<_> = decoded
            .iter()
            .map(|m| {
                let (mut s, mut out) = (opencv::core::Mat::default(), opencv::core::Mat::default());
                to_working_grey(m, g.width, g.height, &mut s, &mut out).expect("grey");
                out
            })
            .collect();
        let half_h = g.height as f64 / 2.0;
        let band = profile.detection.ring.band_frac;
        let mut ring = RingDetector::new(&profile.detection.ring);
        let mut i = 0;
        c.bench_function(&format!("ring_detector_{size}"), |b| {
            b.iter(|| {
                i = (i + 1) % greys.len();
                ring.detect_pair(
                    &greys[i],
                    band[0] * half_h * 0.5,
                    band[0] * half_h,
                    band[1] * half_h,
                )
                .expect("ring")
            })
        });
        let mut hough = pipescout::perception::hough::HoughDetector::new(&profile.detection.hough);
        c.bench_function(&format!("hough_circles_{size}"), |b| {
            b.iter(|| {
                i = (i + 1) % greys.len();
                hough
                    .detect(&greys[i], band[0] * half_h, band[1] * half_h)
                    .expect("hough")
            })
        });
        let mut orb = pipescout::perception::features::FeatureExtractor::new(
            pipescout::profile::Extractor::Orb,
            300,
        )
        .expect("orb");
        c.bench_function(&format!("orb_features_{size}"), |b| {
            b.iter(|| {
                i = (i + 1) % greys.len();
                orb.extract(&greys[i], 0.12).expect("orb")
            })
        });
        let mut pipe = Pipeline::new(&profile, None, DetectorKind::Ring).expect("pipeline");
        let mut k = 0u64;
        c.bench_function(&format!("whole_pipeline_ring_{size}"), |b| {
            b.iter(|| {
                i = (i + 1) % jpegs.len();
                k += 1;
                let img = decode_image(&jpegs[i]).expect("decode");
                let f = Frame {
                    index: k,
                    t_s: k as f64 * 0.1,
                    odometry_m: Some(k as f64 * 0.03),
                    image: Some(img),
                    encoded: None,
                    problem: None,
                };
                pipe.process(&f).expect("process")
            })
        });
    }
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(20).measurement_time(std::time::Duration::from_secs(3));
    targets = bench
}
criterion_main!(benches);
