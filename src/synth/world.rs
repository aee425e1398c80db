//! What is in a synthetic pipe, drawn from the seed: where its joints, chambers, mouths,
//! laterals and debris lie, its water, and how the camera sits on the robot. The synthesiser
//! and the simulated camera build their scene here, and the truth files are written from it.
//! `plain` is the renderer as it always was (joints at k·L from each manhole, equal chambers,
//! a camera near the axis); `world` varies what real pipes vary (profile `[synth.world]`).
//! Nothing here moves the robot or draws a pixel.

use super::look::{Family, JointLook, Look};
use super::render::{Scene, SceneChamber, SceneDebris, SceneLateral, Water};
use crate::profile::{Profile, Segment, SynthParams, WorldParams};
use rand::Rng;

/// Half-length of a manhole chamber along the pipe in the plain variation, m.
pub const CHAMBER_HALF_M: f64 = 0.55;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Variation {
    Plain,
    World,
}

impl Variation {
    pub fn parse(name: &str) -> Option<Variation> {
        match name {
            "plain" => Some(Variation::Plain),
            "world" => Some(Variation::World),
            _ => None,
        }
    }
}

/// A joint as the truth files tell it.
#[derive(Debug, Clone)]
pub struct TruthJoint {
    pub chainage_m: f64,
    /// A ring visible only over part of the circle.
    pub partial: bool,
    /// Degrees of the ring a camera can see (less water, debris and the hidden arc).
    pub visible_deg: f64,
}

/// A manhole chamber with its two pipe mouths.
#[derive(Debug, Clone)]
pub struct Chamber {
    pub manhole: String,
    /// The incoming pipe's mouth (start of the chamber) and the outgoing one (its end), m.
    pub z0_m: f64,
    pub z1_m: f64,
    /// Whether each mouth shows a ring.
    pub in_ring: bool,
    pub out_ring: bool,
}

/// Where the camera sits on the robot relative to the pipe axis (the robot wanders about it).
#[derive(Debug, Clone, Copy)]
pub struct Mount {
    pub x_m: f64,
    pub y_m: f64,
    pub yaw_rad: f64,
    pub pitch_rad: f64,
}

pub struct World {
    pub variation: Variation,
    pub scene: Scene,
    pub joints: Vec<TruthJoint>,
    pub chambers: Vec<Chamber>,
    pub mount: Mount,
}

impl World {
    pub fn joint_chainages(&self) -> Vec<f64> {
        self.joints.iter().map(|j| j.chainage_m).collect()
    }

    /// The chamber the camera at `z` is in, if any.
    pub fn in_chamber(&self, z: f64) -> bool {
        self.chambers.iter().any(|c| z > c.z0_m && z < c.z1_m)
    }

    /// In a chamber or looking into one from the pipe just before it.
    pub fn near_chamber(&self, z: f64) -> bool {
        self.chambers.iter().any(|c| z > c.z0_m - 0.6 && z < c.z1_m)
    }
}

/// The family a look name stands for; "random" draws one from `rng`.
pub fn pick_family(name: &str, rng: &mut impl Rng) -> Option<Family> {
    match name {
        "random" => Some(
            [
                Family::Concrete,
                Family::Clay,
                Family::Plastic,
                Family::Brick,
            ][rng.gen_range(0..4)],
        ),
        other => Family::parse(other),
    }
}

/// The joints of the segment from chainage `a` to `b` with spacing `l`, laid as in the plain
/// variation: at k·L from `a` (or from the profile's first joint), with a little laying error,
/// none in the last 0.7 m.
fn plain_segment_joints(
    seg: Option<&Segment>,
    a: f64,
    b: f64,
    l: f64,
    jitter_m: f64,
    rng: &mut impl Rng,
    out: &mut Vec<f64>,
) {
    if let Some(js) = seg.and_then(|s| s.joints_m.as_ref()) {
        out.extend(js);
        return;
    }
    let first = seg.and_then(|s| s.first_joint_m);
    let mut k = 1;
    loop {
        let nominal = match first {
            Some(f) => a + f + (k - 1) as f64 * l,
            None => a + k as f64 * l,
        };
        let z = nominal + rng.gen_range(-jitter_m..=jitter_m);
        if z > b - 0.7 {
            break;
        }
        out.push(z);
        k += 1;
    }
}

fn segment_entry<'a>(profile: &'a Profile, from: &str, to: &str) -> Option<&'a Segment> {
    profile
        .segments
        .iter()
        .find(|s| s.from == from && s.to == to)
}

/// Joint chainages as the plain variation lays them: per segment, whole multiples of the
/// segment's L from its upstream manhole (pipes laid manhole to manhole) with a little laying
/// error, or from the segment's `first_joint_m`, or its `joints_m` as given.
pub fn joint_chainages(profile: &Profile, jitter_m: f64, rng: &mut impl Rng) -> Vec<f64> {
    let mut out = Vec::new();
    for w in profile.manholes.windows(2) {
        let (a, b) = (w[0].chainage_m, w[1].chainage_m);
        let seg = segment_entry(profile, &w[0].id, &w[1].id);
        let Some(l) = profile
            .segment_at((a + b) / 2.0)
            .and_then(|s| s.joint_spacing_m)
            .or(profile.pipe.joint_spacing_m)
        else {
            continue;
        };
        plain_segment_joints(seg, a, b, l, jitter_m, rng, &mut out);
    }
    out
}

/// The joints of one segment as real pipes are laid: from the upstream chamber's mouth `m0`
/// a rocker pipe, then whole pipes of L, the last one cut to fit before the rocker at the
/// downstream mouth `m1`. The profile's `first_joint_m` (from manhole `a`) or `joints_m` win.
#[allow(clippy::too_many_arguments)]
fn world_segment_joints(
    seg: Option<&Segment>,
    a: f64,
    (m0, m1): (f64, f64),
    l: f64,
    w: &WorldParams,
    rng: &mut impl Rng,
    out: &mut Vec<f64>,
) {
    if let Some(js) = seg.and_then(|s| s.joints_m.as_ref()) {
        out.extend(js);
        return;
    }
    let rocker = |rng: &mut dyn rand::RngCore| {
        let r = if w.rocker_m[1] > w.rocker_m[0] {
            rng.gen_range(w.rocker_m[0]..=w.rocker_m[1])
        } else {
            w.rocker_m[0]
        };
        // No rocker shorter than 5 cm: a whole pipe from the mouth.
        if r < 0.05 {
            l
        } else {
            r.min(l)
        }
    };
    let first = match seg.and_then(|s| s.first_joint_m) {
        Some(f) => a + f,
        None => m0 + rocker(rng),
    };
    let last = m1 - rocker(rng);
    // Drawn only when it can go either way, so the default leaves the random stream as
    // it was. Without a downstream rocker whole pipes run to the wall and the last is cut
    // there; the rocker above is drawn all the same, for the same reason.
    let rate = w.downstream_rocker_rate;
    let rocker_laid = rate >= 1.0 || rng.gen::<f64>() < rate;
    if rocker_laid && first >= last {
        if first < m1 - 0.05 {
            out.push(first);
        }
        return;
    }
    let end = if rocker_laid { last } else { m1 };
    let mut z = first;
    // Whole pipes (each a centimetre off L at most) while a cut pipe of 0.2 m still fits.
    let mut prev = z;
    while z < end - 0.2 {
        out.push(z);
        prev = z;
        z += l + rng.gen_range(-0.01..=0.01);
    }
    if rocker_laid {
        // The cut pipe is at most L long: else the downstream rocker is that much longer.
        out.push(last.min(prev + l));
    }
}

/// A value in `[lo, hi]` (just `lo` when the range is empty).
pub(crate) fn draw(rng: &mut impl Rng, range: [f64; 2]) -> f64 {
    if range[1] > range[0] {
        rng.gen_range(range[0]..=range[1])
    } else {
        range[0]
    }
}

/// Bernoulli count with mean `mean`: the whole part, plus one with the fraction's chance.
fn count(rng: &mut impl Rng, mean: f64) -> usize {
    let whole = mean.floor();
    whole as usize + rng.gen_bool((mean - whole).clamp(0.0, 1.0)) as usize
}

/// Build the pipe of `profile` for a look `family`. `rng` draws what the plain variation
/// always drew, in the same order (so a plain run is what it always was); `world_rng` draws
/// everything the world variation adds.
pub fn build(
    profile: &Profile,
    params: &SynthParams,
    variation: Variation,
    family: Family,
    rng: &mut impl Rng,
    world_rng: &mut impl Rng,
) -> World {
    let look = Look::random(family, rng);
    let radius = profile.pipe.diameter_mm / 2000.0;
    let wp = &params.world;
    let world = variation == Variation::World;
    let wr = world_rng;

    let chambers = build_chambers(profile, wp, world, wr);
    let (joint_z, joint_looks, partial) =
        build_joints(profile, &chambers, &look, wp, world, rng, wr);

    // Rings drawn on the wall: the joints, and the rims of the mouths that show one.
    let mut rings: Vec<(f64, JointLook)> = joint_z
        .iter()
        .copied()
        .zip(joint_looks.iter().cloned())
        .collect();
    let mut lateral_list = Vec::new();
    let mut debris = Vec::new();
    let (water, invert_dark) = if world {
        for c in chambers.iter().filter(|c| c.in_ring) {
            let mut jl = look.joint(wr);
            jl.coverage = 1.0;
            jl.band_m = jl.band_m.max(0.02);
            rings.push((c.z0_m - jl.gap_m as f64 / 2.0 - jl.band_m as f64, jl));
        }
        let water = world_water(wp, wr);
        for w in chambers.windows(2) {
            let segment = PipeStretch {
                mouths_m: (w[0].z1_m, w[1].z0_m),
                joints_m: joint_z
                    .iter()
                    .copied()
                    .filter(|z| *z > w[0].z1_m && *z < w[1].z0_m)
                    .collect(),
            };
            segment.laterals(radius, wp, wr, &mut lateral_list);
            segment.debris(radius, water.level_frac, wp, wr, &mut debris);
        }
        (water, draw(wr, wp.dark_invert) as f32)
    } else {
        (Water::plain(look.water_frac), 0.0)
    };
    rings.sort_by(|a, b| a.0.total_cmp(&b.0));
    lateral_list.sort_by(|a, b| a.z_m.total_cmp(&b.z_m));

    let half_w = (4.0 * radius).max(0.6);
    let scene_chambers = chambers
        .iter()
        .map(|c| SceneChamber {
            z0_m: c.z0_m,
            z1_m: c.z1_m,
            half_width_m: half_w,
            out_rim_gain: c.out_ring.then(|| wr.gen_range(0.3..1.6)),
        })
        .collect();
    let mount = if world {
        world_mount(radius, wp, wr)
    } else {
        Mount {
            x_m: 0.0,
            y_m: radius * 0.1,
            yaw_rad: 0.0,
            pitch_rad: 0.0,
        }
    };
    let scene = Scene {
        radius_m: radius,
        joints: rings,
        chambers: scene_chambers,
        defects: super::scene_defects(params),
        laterals: lateral_list,
        debris,
        water,
        invert_dark,
        look,
    };
    let joints = joint_z
        .iter()
        .zip(&joint_looks)
        .zip(&partial)
        .map(|((z, jl), p)| TruthJoint {
            chainage_m: *z,
            partial: *p || jl.coverage < 1.0,
            visible_deg: scene.ring_visible_deg(*z, jl),
        })
        .collect();
    World {
        variation,
        scene,
        joints,
        chambers,
        mount,
    }
}

/// The chambers, each its own length in the world variation; a ring at each mouth or not.
fn build_chambers(
    profile: &Profile,
    wp: &WorldParams,
    world: bool,
    wr: &mut impl Rng,
) -> Vec<Chamber> {
    let n_mh = profile.manholes.len();
    profile
        .manholes
        .iter()
        .enumerate()
        .map(|(i, m)| {
            let half = if world {
                draw(wr, wp.chamber_half_m)
            } else {
                CHAMBER_HALF_M
            };
            let (in_ring, out_ring) = if world {
                (
                    i > 0 && wr.gen_bool(wp.mouth_ring_rate),
                    i + 1 < n_mh && wr.gen_bool(wp.mouth_ring_rate),
                )
            } else {
                (false, false)
            };
            Chamber {
                manhole: m.id.clone(),
                z0_m: m.chainage_m - half,
                z1_m: m.chainage_m + half,
                in_ring,
                out_ring,
            }
        })
        .collect()
}

/// The joints' chainages, looks, and which show only part of their ring.
fn build_joints(
    profile: &Profile,
    chambers: &[Chamber],
    look: &Look,
    wp: &WorldParams,
    world: bool,
    rng: &mut impl Rng,
    wr: &mut impl Rng,
) -> (Vec<f64>, Vec<JointLook>, Vec<bool>) {
    let joint_z = if world && wp.joint_phase {
        let mut out = Vec::new();
        for (i, w) in profile.manholes.windows(2).enumerate() {
            let (a, b) = (w[0].chainage_m, w[1].chainage_m);
            let Some(l) = profile.joint_spacing_at((a + b) / 2.0) else {
                continue;
            };
            let seg = segment_entry(profile, &w[0].id, &w[1].id);
            let mouths = (chambers[i].z1_m, chambers[i + 1].z0_m);
            world_segment_joints(seg, a, mouths, l, wp, wr, &mut out);
        }
        out
    } else {
        joint_chainages(profile, 0.02, rng)
    };
    let mut joint_looks: Vec<JointLook> = joint_z.iter().map(|_| look.joint(rng)).collect();
    let mut partial = vec![false; joint_z.len()];
    if world {
        for (jl, p) in joint_looks.iter_mut().zip(&mut partial) {
            // Water and debris hide rings where they lie; a ring is otherwise whole, or
            // (worn, silted) shows only its upper part.
            jl.coverage = 1.0;
            if wr.gen_bool(wp.partial_ring_rate) {
                jl.hide_bottom(draw(wr, wp.partial_ring_deg) as f32);
                *p = true;
            }
        }
    }
    (joint_z, joint_looks, partial)
}

/// The world variation's water: its level, surface and mirror.
fn world_water(wp: &WorldParams, wr: &mut impl Rng) -> Water {
    Water {
        level_frac: draw(wr, wp.water_frac) as f32,
        wobble: wr.gen_range(0.0..0.3),
        phase: wr.gen_range(0.0..std::f32::consts::TAU),
        albedo: [0.05, 0.06, 0.05],
        gloss: wr.gen_range(0.3..0.8),
        reflect: wr.gen_range(0.3..0.7),
        ripple: wr.gen_range(0.02..0.12),
    }
}

/// The camera's mount in the world variation: off the axis and tilted.
fn world_mount(radius: f64, wp: &WorldParams, wr: &mut impl Rng) -> Mount {
    let sign = |rng: &mut dyn rand::RngCore| if rng.gen_bool(0.5) { 1.0 } else { -1.0 };
    let f = wp.offset_frac;
    let off = |rng: &mut dyn rand::RngCore| if f > 0.0 { rng.gen_range(-f..=f) } else { 0.0 };
    Mount {
        x_m: off(wr) * radius,
        y_m: (0.1 + off(wr)) * radius,
        yaw_rad: sign(wr) * draw(wr, wp.tilt_deg).to_radians(),
        pitch_rad: sign(wr) * draw(wr, wp.tilt_deg).to_radians(),
    }
}

/// The pipe between two chambers' mouths, where laterals and debris go.
struct PipeStretch {
    mouths_m: (f64, f64),
    joints_m: Vec<f64>,
}

impl PipeStretch {
    /// Side connections, cored through the pipes' barrels, mostly at the sides.
    fn laterals(
        &self,
        radius: f64,
        wp: &WorldParams,
        wr: &mut impl Rng,
        out: &mut Vec<SceneLateral>,
    ) {
        let (m0, m1) = self.mouths_m;
        let len = m1 - m0;
        for _ in 0..count(wr, len / 10.0 * wp.laterals_per_10m) {
            if len < 1.2 {
                break;
            }
            let mut z = wr.gen_range(m0 + 0.5..m1 - 0.5);
            // Not on a joint: a connection is cored through a pipe's barrel.
            if let Some(j) = self.joints_m.iter().find(|j| (**j - z).abs() < 0.2) {
                z = if z < *j { j - 0.2 } else { j + 0.2 };
            }
            let hours = match wr.gen_range(0..5) {
                0 | 1 => wr.gen_range(1.5..4.5),
                2 | 3 => wr.gen_range(7.5..10.5),
                _ => wr.gen_range(11.0..13.0f64) % 12.0,
            };
            let hole = radius * draw(wr, wp.lateral_bore_frac);
            out.push(SceneLateral {
                z_m: z,
                clock_rad: hours / 12.0 * std::f64::consts::TAU,
                hole_radius_m: hole,
                collar: wr.gen_bool(0.4),
            });
        }
    }

    /// Debris on the invert, poking out of water at `level_frac` of the radius.
    fn debris(
        &self,
        radius: f64,
        level_frac: f32,
        wp: &WorldParams,
        wr: &mut impl Rng,
        out: &mut Vec<SceneDebris>,
    ) {
        let (m0, m1) = self.mouths_m;
        let len = m1 - m0;
        let joints = &self.joints_m;
        for k in 0..count(wr, len / 10.0 * wp.debris_per_10m) {
            // Half the debris collects at a joint (the gap catches it).
            let centre = match joints.len() {
                n if n > 0 && k % 2 == 0 => joints[wr.gen_range(0..n)] + wr.gen_range(-0.1..0.1),
                _ => wr.gen_range(m0..m1),
            };
            let half_len = wr.gen_range(0.05..0.25);
            // Poking out of the water.
            let h = (level_frac as f64 * 1.3 * radius + radius * wr.gen_range(0.05..0.2))
                .max(radius * wr.gen_range(0.08..0.25))
                .min(0.6 * radius);
            let chord = (radius * radius - (radius - h) * (radius - h)).sqrt();
            let g = wr.gen_range(0.7..1.3f32);
            out.push(SceneDebris {
                z0_m: centre - half_len,
                z1_m: centre + half_len,
                height_m: h,
                half_width_m: chord * wr.gen_range(0.4..0.9),
                albedo: [0.20 * g, 0.32 * g, 0.45 * g],
            });
        }
    }
}
