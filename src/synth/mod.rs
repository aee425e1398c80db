//! `pipescout synth`: render a recorded run (CONTRACT section 1, with labels.csv and
//! truth.csv) of a forward camera travelling down a profile's pipe. The robot's speed
//! varies and it stops; odometry drifts, slips, or is absent; every joint and chamber looks
//! a little different. Deterministic for a seed. The demo, the tests and training all use it.

pub mod camera;
pub mod dataset;
pub mod look;
mod motion;
pub mod render;
pub mod world;

use crate::profile::{Profile, SynthParams, DEFECT_CLASSES};
use anyhow::{Context, Result};
use look::Look;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use render::{CameraPose, Intrinsics, SceneDefect};
use std::io::Write;
use std::path::Path;
pub use world::{joint_chainages, Variation, World, CHAMBER_HALF_M};

/// Options beyond the profile's `[synth]` section.
#[derive(Debug, Clone)]
pub struct SynthOptions {
    pub seed: u64,
    /// Override the profile's look ("random" picks a family from the seed).
    pub look: Option<String>,
    /// Override the odometry mode ("drift", "exact", "none").
    pub odometry: Option<String>,
    /// Override the profile's variation ("plain", "world").
    pub variation: Option<String>,
    /// Render only the first metres (for quick tests).
    pub max_length_m: Option<f64>,
    pub fps: Option<f64>,
}

impl Default for SynthOptions {
    fn default() -> Self {
        SynthOptions {
            seed: 1,
            look: None,
            odometry: None,
            variation: None,
            max_length_m: None,
            fps: None,
        }
    }
}

#[derive(Debug, Clone)]
pub struct SynthSummary {
    pub frames: u64,
    pub joints: usize,
    pub bytes: u64,
    pub seconds: f64,
    pub look: String,
}

/// The defects a profile's `[synth]` section places, as the renderer draws them.
pub(crate) fn scene_defects(params: &crate::profile::SynthParams) -> Vec<SceneDefect> {
    params
        .defects
        .iter()
        .map(|d| SceneDefect {
            class: d.class.clone(),
            z_m: d.chainage_m,
            clock_rad: d.clock / 12.0 * std::f64::consts::TAU,
            size_m: d.size,
            shade: 1.0,
        })
        .collect()
}

/// The generator of everything `variation = "world"` adds, for a seed: its own ChaCha8
/// stream, so the plain variation draws exactly what it always drew.
pub fn world_rng(seed: u64) -> ChaCha8Rng {
    let mut r = ChaCha8Rng::seed_from_u64(seed);
    r.set_stream(1);
    r
}

pub fn synthesize(profile: &Profile, out: &Path, opts: &SynthOptions) -> Result<SynthSummary> {
    let started = std::time::Instant::now();
    let params = profile.synth.clone().unwrap_or_default();
    let mut rng = ChaCha8Rng::seed_from_u64(opts.seed);
    let mut wrng = world_rng(opts.seed);
    let look_name = opts.look.clone().unwrap_or_else(|| params.look.clone());
    let family = world::pick_family(&look_name, &mut rng)
        .with_context(|| format!("unknown look {look_name:?}"))?;
    let variation_name = opts
        .variation
        .clone()
        .unwrap_or_else(|| params.variation.clone());
    let variation = Variation::parse(&variation_name)
        .with_context(|| format!("unknown variation {variation_name:?}: use plain or world"))?;
    let mut world = world::build(profile, &params, variation, family, &mut rng, &mut wrng);
    let mut files = RunFiles::create(out)?;
    let mut sight = DefectSight::new(world.scene.defects.len());

    let cam = &profile.camera;
    let k = Intrinsics::of(cam);
    let fps = opts.fps.unwrap_or(params.fps);
    let odo_mode = opts
        .odometry
        .clone()
        .unwrap_or_else(|| params.odometry.clone());
    let start = profile.start_chainage_m();
    let end = profile
        .manholes
        .last()
        .map(|m| m.chainage_m)
        .unwrap_or(start + profile.pipe.length_m);
    let end = opts.max_length_m.map_or(end, |m| end.min(start + m));
    let scale_err = 1.0 + rng.gen_range(-params.odometry_scale_error..=params.odometry_scale_error);
    let in_band = JointBand::new(profile, &world);

    let mut z = start;
    let mut t = 0.0;
    let mut drive = motion::Drive::new(params.speed_m_s, start, variation == Variation::World);
    let mut odometer = motion::Odometer::new(&odo_mode, scale_err);
    let mut sway = motion::CameraSway::at(world.mount);
    let mut buf = Vec::new();
    let mut frame = 0u64;
    let mut bytes = 0u64;
    let mut gain = 1.0;
    let min_boxed_radius_px = cam.height as f64 / 2.0 * MIN_BOXED_RADIUS_FRAC;
    while z <= end {
        let in_chamber = world.in_chamber(z);
        // Auto-gain creeps up in the big dark chamber.
        let want_gain = if in_chamber { 2.5 } else { 1.0 };
        gain += (want_gain - gain) * 0.2;
        let pose = CameraPose {
            z_m: z,
            x_m: sway.x_m,
            y_m: sway.y_m,
            yaw_rad: sway.yaw_rad,
            pitch_rad: sway.pitch_rad,
            gain,
        };
        world.scene.render(&pose, &k, &mut buf);
        let jpg = finish_image(
            &buf,
            &k,
            &world.scene.look,
            params.jpeg_quality as i32,
            &mut rng,
        )?;
        bytes += jpg.len() as u64;
        std::fs::write(out.join("frames").join(format!("{frame:06}.jpg")), &jpg)?;
        if frame.is_multiple_of(SIGHT_EVERY_FRAMES) {
            sight.look(&mut world.scene, &pose, &k, &buf);
        }
        let odometry_m = (odo_mode != "none").then_some(odometer.odometry_m);
        files.frame(frame, t, odometry_m)?;
        write_joint_boxes(&world, &pose, &k, min_boxed_radius_px, out, frame)?;
        files.labels(
            frame,
            in_band.any(&world, &pose, &k, z),
            world.near_chamber(z),
        )?;
        files.truth(frame, z, &drive, in_chamber, &sway)?;

        // Motion for the next frame.
        let dt = (1.0 / fps) * rng.gen_range(0.97..1.03);
        let travel = drive.step(z, dt, fps, &params.world, &mut rng, &mut wrng);
        z += travel.dz_m;
        t += dt;
        odometer.count(travel, dt, &mut rng);
        sway.step(world.mount, world.scene.radius_m, &mut rng);
        frame += 1;
    }
    files.flush()?;
    write_truth_extras(&params, &world, &sight, out)?;
    Ok(SynthSummary {
        frames: frame,
        joints: world.joints.len(),
        bytes,
        seconds: started.elapsed().as_secs_f64(),
        look: format!("{family:?}").to_lowercase(),
    })
}

/// A run's CSV files (CONTRACT section 1's run.csv, labels.csv, truth.csv), one row a frame.
struct RunFiles {
    run: std::io::BufWriter<std::fs::File>,
    labels: std::io::BufWriter<std::fs::File>,
    truth: std::io::BufWriter<std::fs::File>,
}

impl RunFiles {
    /// Create `out`'s directories and files, refusing a directory that already holds a run.
    fn create(out: &Path) -> Result<RunFiles> {
        std::fs::create_dir_all(out.join("boxes"))
            .with_context(|| format!("{}: cannot create", out.join("boxes").display()))?;
        std::fs::create_dir_all(out.join("frames"))
            .with_context(|| format!("{}: cannot create", out.display()))?;
        if out.join("run.csv").exists() {
            anyhow::bail!(
                "{}: already holds a run; choose an empty directory",
                out.display()
            );
        }
        let create = |name: &str| -> Result<std::io::BufWriter<std::fs::File>> {
            let path = out.join(name);
            let f = std::fs::File::create(&path)
                .with_context(|| format!("{}: cannot create", path.display()))?;
            Ok(std::io::BufWriter::new(f))
        };
        let mut files = RunFiles {
            run: create("run.csv")?,
            labels: create("labels.csv")?,
            truth: create("truth.csv")?,
        };
        writeln!(files.run, "frame,t_s,odometry_m")?;
        writeln!(files.labels, "frame,joint,manhole")?;
        writeln!(
            files.truth,
            "frame,chainage_m,speed_m_s,in_chamber,cam_x_m,cam_y_m,yaw_deg,pitch_deg,odometry_slip"
        )?;
        Ok(files)
    }

    fn frame(&mut self, frame: u64, t_s: f64, odometry_m: Option<f64>) -> Result<()> {
        let odo = odometry_m.map(|o| format!("{o:.4}")).unwrap_or_default();
        writeln!(self.run, "{frame},{t_s:.4},{odo}")?;
        Ok(())
    }

    fn labels(&mut self, frame: u64, joint_in_band: bool, near_chamber: bool) -> Result<()> {
        writeln!(
            self.labels,
            "{frame},{},{}",
            joint_in_band as u8, near_chamber as u8
        )?;
        Ok(())
    }

    fn truth(
        &mut self,
        frame: u64,
        z: f64,
        drive: &motion::Drive,
        in_chamber: bool,
        sway: &motion::CameraSway,
    ) -> Result<()> {
        writeln!(
            self.truth,
            "{frame},{z:.4},{:.4},{},{:.4},{:.4},{:.3},{:.3},{}",
            drive.speed_m_s,
            in_chamber as u8,
            sway.x_m,
            sway.y_m,
            sway.yaw_rad.to_degrees(),
            sway.pitch_rad.to_degrees(),
            drive.stuck() as u8
        )?;
        Ok(())
    }

    fn flush(&mut self) -> Result<()> {
        self.run.flush()?;
        self.labels.flush()?;
        self.truth.flush()?;
        Ok(())
    }
}

/// labels.csv's `joint` column: a joint is "in the band" when its ring's image radius lies
/// in the ring detector's band (profile `detection.ring.band_frac` of the half-height).
struct JointBand {
    is_world: bool,
    /// Plain variation: the band as distances ahead of an on-axis camera, f·R/r.
    near_m: f64,
    far_m: f64,
    lo_px: f64,
    hi_px: f64,
}

impl JointBand {
    fn new(profile: &Profile, world: &World) -> JointBand {
        let cam = &profile.camera;
        let ring = &profile.detection.ring;
        let half_h = cam.height as f64 / 2.0;
        let radius = world.scene.radius_m;
        JointBand {
            is_world: world.variation == Variation::World,
            near_m: cam.fy * radius / (ring.band_frac[1] * half_h),
            far_m: cam.fy * radius / (ring.band_frac[0] * half_h),
            lo_px: ring.band_frac[0] * half_h,
            hi_px: ring.band_frac[1] * half_h,
        }
    }

    fn any(&self, world: &World, pose: &CameraPose, k: &Intrinsics, z: f64) -> bool {
        if self.is_world {
            // The ring as this tilted, off-axis camera sees it: its mean image radius.
            world.joints.iter().any(|j| {
                j.visible_deg >= MIN_VISIBLE_DEG
                    && render::ring_in_image(pose, k, world.scene.radius_m, j.chainage_m)
                        .is_some_and(|ring| ring.r >= self.lo_px && ring.r <= self.hi_px)
            })
        } else {
            world.joints.iter().any(|j| {
                let d = j.chainage_m - z;
                d >= self.near_m && d <= self.far_m
            })
        }
    }
}

/// Sensor noise, optional blur, JPEG.
pub(crate) fn finish_image(
    buf: &[u8],
    k: &Intrinsics,
    look: &Look,
    quality: i32,
    rng: &mut impl Rng,
) -> Result<Vec<u8>> {
    use opencv::core::{Mat, Size, Vector};
    use opencv::prelude::*;
    let mut noisy = Vec::with_capacity(buf.len());
    let sigma = look.noise_sigma;
    for &b in buf {
        // Sum of uniforms ≈ Gaussian, cheap and deterministic.
        let n: f32 = (rng.gen::<f32>() + rng.gen::<f32>() + rng.gen::<f32>() - 1.5) * 2.0 * sigma;
        noisy.push((b as f32 + n).clamp(0.0, 255.0) as u8);
    }
    let flat = Mat::from_slice(&noisy)?;
    let img = flat.reshape(3, k.height as i32)?.try_clone()?;
    let img = if look.blur {
        let mut b = Mat::default();
        opencv::imgproc::gaussian_blur(
            &img,
            &mut b,
            Size::new(3, 3),
            0.0,
            0.0,
            opencv::core::BORDER_DEFAULT,
        )?;
        b
    } else {
        img
    };
    let mut out = Vector::<u8>::new();
    let params = Vector::<i32>::from_slice(&[opencv::imgcodecs::IMWRITE_JPEG_QUALITY, quality]);
    opencv::imgcodecs::imencode(".jpg", &img, &mut out, &params)?;
    Ok(out.to_vec())
}

/// A joint shows "visibly" (counts in labels.csv) when at least this much of its ring can
/// be seen: partial rings and rings under water still do.
const MIN_VISIBLE_DEG: f64 = 90.0;

/// Joint rings smaller than this fraction of the half-height are not boxed: a person
/// labelling frames would not box the far pipe's specks either.
const MIN_BOXED_RADIUS_FRAC: f64 = 0.2;

/// `boxes/<frame>.txt` (CONTRACT section 1): every joint ring in view that is seen over at
/// least MIN_VISIBLE_DEG and is at least `min_r_px` in radius, boxed where it is in the image.
fn write_joint_boxes(
    world: &World,
    pose: &CameraPose,
    k: &Intrinsics,
    min_r_px: f64,
    out: &Path,
    frame: u64,
) -> Result<()> {
    let lines: Vec<String> = world
        .joints
        .iter()
        .filter(|j| j.visible_deg >= MIN_VISIBLE_DEG)
        .filter_map(|j| render::ring_box(pose, k, world.scene.radius_m, j.chainage_m, min_r_px))
        .map(|b| b.to_line() + "\n")
        .collect();
    let path = out.join("boxes").join(format!("{frame:06}.txt"));
    std::fs::write(&path, lines.concat())
        .with_context(|| format!("{}: cannot write", path.display()))
}

/// Every this many frames the run checks which defects the camera can see.
const SIGHT_EVERY_FRAMES: u64 = 5;
/// How far ahead of the camera a defect is checked for, m: beyond it a defect is a few
/// pixels at the vanishing point.
const SIGHT_AHEAD_M: f64 = 4.5;

/// Whether the camera ever sees each of a run's defects: a defect on the invert under the
/// water line, or behind debris, is in the profile but no camera can find it, and a score
/// of the survey must not count it as missed. A defect is seen in a frame when taking it
/// out of the scene changes at least [`dataset::MIN_PIXELS`] pixels (the dataset's rule
/// for a box), checked every [`SIGHT_EVERY_FRAMES`] frames while it is 0–[`SIGHT_AHEAD_M`]
/// ahead.
struct DefectSight {
    /// The most pixels each defect changed in a frame checked (0: never seen).
    most_px: Vec<usize>,
    without: Vec<u8>,
}

impl DefectSight {
    fn new(defects: usize) -> DefectSight {
        DefectSight {
            most_px: vec![0; defects],
            without: Vec::new(),
        }
    }

    /// Compare the frame as rendered (`full`) with the scene rendered without each defect
    /// in range in turn.
    fn look(&mut self, scene: &mut render::Scene, pose: &CameraPose, k: &Intrinsics, full: &[u8]) {
        let all = std::mem::take(&mut scene.defects);
        for (i, d) in all.iter().enumerate() {
            let ahead = d.z_m - pose.z_m;
            if !(0.0..=SIGHT_AHEAD_M).contains(&ahead) {
                continue;
            }
            scene.defects = dataset::all_but(&all, i);
            scene.render(pose, k, &mut self.without);
            if let Some(b) = dataset::changed_box(full, &self.without, k.width, k.height) {
                self.most_px[i] = self.most_px[i].max(b.pixels);
            }
        }
        scene.defects = all;
    }
}

/// Ground truth that is not per frame: joints, landmarks and defects with their 3D positions.
fn write_truth_extras(
    params: &SynthParams,
    world: &World,
    sight: &DefectSight,
    out: &Path,
) -> Result<()> {
    let radius = world.scene.radius_m;
    let mut j = std::io::BufWriter::new(std::fs::File::create(out.join("truth_joints.csv"))?);
    writeln!(j, "joint,chainage_m,kind,visible_deg")?;
    for (i, tj) in world.joints.iter().enumerate() {
        let kind = if tj.partial { "partial" } else { "joint" };
        writeln!(
            j,
            "{},{:.4},{kind},{:.0}",
            i + 1,
            tj.chainage_m,
            tj.visible_deg
        )?;
    }
    j.flush()?;
    let mut l = std::io::BufWriter::new(std::fs::File::create(out.join("truth_landmarks.csv"))?);
    writeln!(l, "kind,chainage_m,end_m,clock,size_m,visible,manhole")?;
    let n = world.chambers.len();
    for (i, c) in world.chambers.iter().enumerate() {
        let id = &c.manhole;
        writeln!(l, "chamber,{:.4},{:.4},,,1,{id}", c.z0_m, c.z1_m)?;
        if i > 0 {
            writeln!(l, "mouth,{:.4},,,,{},{id}", c.z0_m, c.in_ring as u8)?;
        }
        if i + 1 < n {
            writeln!(l, "mouth,{:.4},,,,{},{id}", c.z1_m, c.out_ring as u8)?;
        }
    }
    for lat in &world.scene.laterals {
        writeln!(
            l,
            "lateral,{:.4},,{:.1},{:.3},1,",
            lat.z_m,
            lat.clock_rad / std::f64::consts::TAU * 12.0,
            2.0 * lat.hole_radius_m
        )?;
    }
    for d in &world.scene.debris {
        writeln!(
            l,
            "debris,{:.4},{:.4},6.0,{:.3},1,",
            d.z0_m, d.z1_m, d.height_m
        )?;
    }
    l.flush()?;
    let mut d = std::io::BufWriter::new(std::fs::File::create(out.join("truth_defects.csv"))?);
    writeln!(
        d,
        "class,code,chainage_m,clock,x_m,y_m,z_m,size_m,visible_px"
    )?;
    for (i, df) in params.defects.iter().enumerate() {
        let code = DEFECT_CLASSES
            .iter()
            .find(|(c, _)| *c == df.class)
            .map_or("", |(_, c)| c);
        let a = df.clock / 12.0 * std::f64::consts::TAU;
        writeln!(
            d,
            "{},{code},{:.3},{:.1},{:.4},{:.4},{:.4},{:.3},{}",
            df.class,
            df.chainage_m,
            df.clock,
            radius * a.sin(),
            -radius * a.cos(),
            df.chainage_m,
            df.size,
            sight.most_px.get(i).copied().unwrap_or(0)
        )?;
    }
    d.flush()?;
    Ok(())
}

#[cfg(test)]
mod tests;
