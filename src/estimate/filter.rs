//! A particle filter over the pipe map (as SIAR localizes on sewer graphs): each particle is
//! one hypothesis of where the camera is (chainage), how fast it goes, how wrong the
//! odometry's scale is, and how the current segment's joints are laid (phase, spacing).
//! Motion comes from odometry increments (with scale error and slips) or, with none, from a
//! random-walk speed that may stop and reverse; evidence weighs the hypotheses: the range
//! to a ring from its image radius against the rings each hypothesis expects (joints,
//! chamber mouths, clutter), and the manhole classifier's window edges against the
//! chambers. A missed joint needs no rule: hypotheses that count it survive because the
//! next rings agree with them.

use super::map::{
    rocker_for, JointHypothesis, JointLayout, PipeMap, MIN_ROCKER_M, SPACING_PRIOR_M,
};
use super::motion::{Habits, Regime, StopGo};
use super::relocate::{self, LostTest};
use crate::profile::EstimatorParams;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

/// One hypothesis.
#[derive(Debug, Clone, Copy)]
pub struct Particle {
    pub x: f64,
    /// How far the last prediction moved it, m.
    pub moved: f64,
    /// The speed it drives at when driving (vision only), and whether it drives, stands
    /// or backs off.
    pub cruise: f64,
    pub regime: Regime,
    /// The wheels are slipping (odometry runs ahead of the robot).
    pub slipping: bool,
    pub v: f64,
    pub scale: f64,
    /// How wrong the visual step's scale is (vision only): the step is this times the
    /// motion.
    pub visual_scale: f64,
    /// How many times the move the visual step reads while the wall it reads is the
    /// chamber ahead's (≥ 1: that wall is further than the pipe's radius, by how much the
    /// chamber's size says; drawn with the segment).
    pub chamber_read: f64,
    pub seg: usize,
    pub h: JointHypothesis,
    /// The chamber mouths this hypothesis believes in: the segment's upstream and
    /// downstream mouth and the next segment's upstream one, each with whether it shows
    /// as a ring (None: it does not). Chambers differ; these are fixed once drawn, so a
    /// mouth seen over many frames is not a fresh surprise in each.
    pub mouths: [Option<f64>; 3],
}

/// A lost estimate re-placed at a chamber's mouth ([`relocate`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Relocation {
    /// The segment whose downstream mouth took most of the fresh hypotheses.
    pub segment: usize,
    /// The share of the hypotheses drawn afresh.
    pub share: f64,
    /// The estimate before, m.
    pub before_m: f64,
}

/// What explains a ring seen at a chainage, under one hypothesis.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum RingCause {
    /// Joint at this chainage (segment index, chainage, distance to its nearer neighbour
    /// joint).
    Joint(usize, f64, f64),
    /// A chamber's pipe mouth at this chainage.
    Mouth(f64),
    /// Nothing expected there: clutter (a lateral, a stain, a partial ring).
    Clutter,
}

/// The weighted particle set after one frame, as the smoother needs it.
#[derive(Debug, Clone)]
pub struct Snapshot {
    pub x: Vec<f32>,
    pub w: Vec<f32>,
    /// Each hypothesis's speed, odometry scale and visual-step scale, which carry it into
    /// the next frame.
    pub v: Vec<f32>,
    pub scale: Vec<f32>,
    pub visual_scale: Vec<f32>,
    /// The step into this frame: seconds, the odometry increment (None: vision only),
    /// and the motion noise it had.
    pub dt_s: f64,
    pub odometry_step_m: Option<f64>,
    pub step_sd_m: f64,
    /// The visual step that moved every hypothesis (vision only), m.
    pub visual_step_m: Option<f64>,
    /// The chance that a hypothesis's move into this frame was not the one its speed or
    /// step predicts (it stopped, restarted, changed speed, slipped, or the step was an
    /// outlier), and how far such a move may reach, m: the smoother's transition density
    /// keeps that mixture component, so a switch is not ruled out.
    pub switch_prob: f64,
    pub reach_m: f64,
}

/// A chamber's classifier window rose (`Rise`) or fell (`Fall`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ChamberEdge {
    Rise,
    Fall,
}

/// What the camera and detectors make of the pipe's geometry.
#[derive(Debug, Clone, Copy)]
pub struct Sight {
    /// f·R: image radius × distance of a ring, px·m.
    pub focal_radius: f64,
    /// Distances ahead between which a ring lies in the counting band, m.
    pub band_near_m: f64,
    pub band_far_m: f64,
    /// Where before a manhole the camera typically is when the classifier's window rises,
    /// and the spread of that, m (None: not measured, anywhere up to `lead_max_m`).
    pub lead_m: f64,
    pub lead_sd_m: Option<f64>,
    /// How far before a manhole its chamber may be recognised, m.
    pub lead_max_m: f64,
    /// The nearest wall the visual step reads, m ahead (the unrolled wall's near edge).
    pub wall_near_m: f64,
}

impl Sight {
    /// The furthest before a manhole that the classifier's window plausibly rises for it:
    /// three spreads before the usual lead, never beyond `lead_max_m`.
    fn lead_reach_m(&self) -> f64 {
        self.lead_sd_m.map_or(self.lead_max_m, |sd| {
            (self.lead_m + 3.0 * sd).min(self.lead_max_m)
        })
    }
}

/// Of the classifier's rises, the share that are the window rising again inside a chamber
/// it had briefly dropped in (a flicker, the robot backing), rather than the camera
/// starting to look into one: 14 of the 60 rises within 1.6 m before to 1.2 m past A2 and
/// A3 on the 23 development runs with the classifier (docs/accuracy.md, eighteenth
/// session).
const RERISE_SHARE: f64 = 0.2;

/// Chance per resampling that a hypothesis's belief about a chamber mouth is redrawn.
const MOUTH_REDRAW: f64 = 0.03;

/// Random walk of the visual scale per step (profile `visual_scale_sd` > 0). Why a visual
/// scale at all: the wall's image motion becomes metres through the pipe's radius and the
/// camera's tilt and offset, each known to some percent; over the development runs the
/// step summed to 0.95–1.15 of the true travel, a bias that adds up between rings where the
/// per-frame noise averages out. Rings calibrate it: hypotheses with the wrong scale reach
/// the next joint at the wrong time.
const VISUAL_SCALE_WALK: f64 = 0.0005;

/// Mixed into the seed for the visual scale's random stream (the letters VISUAL).
const VISUAL_STREAM: u64 = 0x5649_5355_414c;

/// Distances over which a clutter ring may be seen, m.
const CLUTTER_SPAN_M: f64 = 5.0;

/// How a ring looks under each cause that may explain it, as densities of the log of the
/// ring's inside-over-outside grey ratio (perception::ring::inside): each cause a normal in
/// the log ratio (the profile's `ring_look_*`: a pipe's downstream mouth has the dark
/// chamber behind it, a joint the pipe going on, a pipe's upstream mouth seen from inside a
/// chamber is a lit pipe in the chamber's dark wall), mixed with a share `LOOK_FLOOR` of
/// "any look" so that no single odd frame decides; clutter (a lateral's opening, a stain)
/// may look like anything.
const LOOK_FLOOR: f64 = 0.1;
/// The log ratios a ring's look is spread over when it could be anything.
const LOOK_SPAN: (f64, f64) = (-4.0, 1.5);

/// How likely a ring's look is under each cause (all 1 when the look is unknown).
struct RingLooks {
    /// A pipe's downstream mouth, the camera in the pipe: the chamber behind it.
    into_chamber: f64,
    /// A joint: the pipe behind it.
    joint: f64,
    /// A pipe's upstream mouth seen from inside a chamber.
    from_chamber: f64,
    clutter: f64,
}

impl RingLooks {
    /// The ring looks more like a pipe's mouth into a chamber than like anything else.
    fn looks_into_chamber(&self) -> bool {
        self.into_chamber > self.joint && self.into_chamber > self.from_chamber
    }

    fn of(inside: Option<f64>, p: &EstimatorParams) -> RingLooks {
        let Some(r) = inside.filter(|r| *r > 0.0 && r.is_finite()) else {
            return RingLooks {
                into_chamber: 1.0,
                joint: 1.0,
                from_chamber: 1.0,
                clutter: 1.0,
            };
        };
        let x = r.ln().clamp(LOOK_SPAN.0, LOOK_SPAN.1);
        let any = 1.0 / (LOOK_SPAN.1 - LOOK_SPAN.0);
        let cause =
            |[mean, sd]: [f64; 2]| (1.0 - LOOK_FLOOR) * normal_pdf(x - mean, sd) + LOOK_FLOOR * any;
        RingLooks {
            into_chamber: cause(p.ring_look_into_chamber),
            joint: cause(p.ring_look_joint),
            from_chamber: cause(p.ring_look_from_chamber),
            clutter: any,
        }
    }
}

pub struct ParticleFilter {
    pub map: PipeMap,
    p: EstimatorParams,
    sight: Sight,
    pub particles: Vec<Particle>,
    logw: Vec<f64>,
    rng: ChaCha8Rng,
    /// The visual-step scale's own random stream: its draws (prior, walk, roughening) are
    /// then never taken from `rng`, so switching `visual_scale_sd` on or off leaves every
    /// other draw as it was (an odometry run, where the scale plays no part, gives the
    /// same log either way).
    visual_rng: ChaCha8Rng,
    /// The last prediction's seconds, odometry increment, motion noise and visual step
    /// (when it moved the hypotheses).
    last_step: (f64, Option<f64>, f64, Option<f64>),
    /// The last prediction's chance of a switched move and that move's reach (see
    /// [`Snapshot::switch_prob`]).
    last_switch: (f64, f64),
    /// The run's regime-change rates and back-off speed, learned from the frames with a
    /// visual step.
    stop_go: StopGo,
    /// Whether the cloud is lost, tested while a ring that looks like a chamber's mouth
    /// is in view ([`relocate`]).
    lost: LostTest,
}

fn normal_pdf(r: f64, sd: f64) -> f64 {
    (-0.5 * (r / sd).powi(2)).exp() / (sd * (std::f64::consts::TAU).sqrt())
}

/// A box from `lo` to `hi` with Gaussian shoulders of width `soft`.
fn soft_box(x: f64, lo: f64, hi: f64, soft: f64) -> f64 {
    if x < lo {
        (-0.5 * ((lo - x) / soft).powi(2)).exp()
    } else if x > hi {
        (-0.5 * ((x - hi) / soft).powi(2)).exp()
    } else {
        1.0
    }
}

impl ParticleFilter {
    pub fn new(map: PipeMap, p: &EstimatorParams, sight: Sight) -> Self {
        ParticleFilter {
            map,
            p: p.clone(),
            sight,
            particles: Vec::new(),
            logw: Vec::new(),
            rng: ChaCha8Rng::seed_from_u64(p.seed),
            visual_rng: ChaCha8Rng::seed_from_u64(p.seed ^ VISUAL_STREAM),
            last_step: (0.0, None, 0.0, None),
            last_switch: (0.0, 0.0),
            stop_go: StopGo::new(Habits {
                stop_rate: p.stop_rate,
                restart_rate: p.restart_rate,
                reverse_rate: p.reverse_rate,
                reverse_speed_m_s: p.reverse_speed_m_s,
            }),
            lost: LostTest::default(),
        }
    }

    fn gauss(&mut self) -> f64 {
        self.rng.sample(StandardNormal)
    }

    /// A standard normal draw from the visual scale's own stream.
    fn visual_gauss(&mut self) -> f64 {
        self.visual_rng.sample(StandardNormal)
    }

    /// Uniform draws for a segment's joint hypothesis (the third, the downstream rocker's,
    /// only when it is modelled: the random stream stays as it was without it).
    fn uniforms(&mut self) -> [f64; 3] {
        let (u1, u2) = (self.rng.gen(), self.rng.gen());
        let u3 = if self.p.downstream_rocker {
            self.rng.gen()
        } else {
            0.0
        };
        [u1, u2, u3]
    }

    /// A visual-step scale from its prior (1 when the step is taken at its word).
    fn draw_visual_scale(&mut self) -> f64 {
        let sd = self.p.visual_scale_sd;
        if sd <= 0.0 {
            return 1.0;
        }
        (1.0 + sd * self.visual_gauss()).clamp(1.0 - 3.0 * sd, 1.0 + 3.0 * sd)
    }

    /// How short the visual step reads the chamber ahead, from its prior: uniform from 1
    /// to 2 (the dev chambers' 10–90 % range was 1.04–1.59, the largest 2.89:
    /// `scripts/chamber-steps.py`). From the visual stream: odometry runs are unchanged.
    fn draw_chamber_read(&mut self) -> f64 {
        self.visual_rng.gen_range(1.0..2.0)
    }

    /// Spread the particles about a known start.
    pub fn start_at(&mut self, x0: f64, sd_m: f64) {
        let n = self.p.particles as usize;
        self.particles.clear();
        for _ in 0..n {
            let x = x0 + sd_m * self.gauss();
            let seg = self.map.segment_index(x).unwrap_or(0);
            let u = self.uniforms();
            let scale = 1.0 + self.p.odometry_scale_sd * self.gauss();
            let visual_scale = self.draw_visual_scale();
            let chamber_read = self.draw_chamber_read();
            let v = self.rng.gen_range(0.0..=self.p.max_speed_m_s * 0.5);
            let mut q = Particle {
                x,
                moved: 0.0,
                cruise: v,
                regime: Regime::Drive,
                slipping: false,
                v,
                scale,
                visual_scale,
                chamber_read,
                seg,
                h: self.map.draw_hypothesis(seg, u),
                mouths: [None; 3],
            };
            self.draw_mouths(&mut q, None);
            self.particles.push(q);
        }
        self.logw = vec![0.0; n];
    }

    /// Move every hypothesis by `dt` seconds, with the odometry increment when there is one;
    /// `visual` is the visual odometry's step and its standard deviation, when it gave one.
    /// With no odometry the visual step is the motion (a proposal, as odometry is); with
    /// odometry it weighs each hypothesis's move (a slipping wheel turns, the wall stands).
    pub fn predict(&mut self, dt: f64, odometry_step_m: Option<f64>, visual: Option<(f64, f64)>) {
        if odometry_step_m.is_none() {
            self.stop_go.observe(dt, visual.map(|v| v.0));
        }
        for i in 0..self.particles.len() {
            let mut q = self.particles[i];
            let step = match (odometry_step_m, visual) {
                (Some(d), _) => self.move_by_odometry(&mut q, dt, d),
                (None, Some((d, sd))) => self.move_by_vision(&mut q, dt, d, sd),
                (None, None) => self.drive_without_odometry(&mut q, dt),
            };
            q.x += step;
            q.moved = step;
            self.enter_segment(&mut q);
            self.particles[i] = q;
        }
        if let (Some(_), Some(v)) = (odometry_step_m, visual) {
            if self.p.visual_with_odometry {
                self.weigh_by_visual_step(v);
            }
        }
        let p = &self.p;
        let noise = match (odometry_step_m, visual) {
            (Some(d), _) => p.odometry_noise_frac * d.abs() + 0.001,
            (None, Some((_, sd))) => sd,
            (None, None) => 0.002 + p.speed_change_m_s * dt.sqrt() * dt,
        };
        let visual_step = visual.filter(|_| odometry_step_m.is_none()).map(|v| v.0);
        self.last_step = (dt, odometry_step_m, noise, visual_step);
        let switch = match (odometry_step_m, visual) {
            (Some(d), _) => p.slips_per_m * d.abs(),
            (None, Some(_)) => p.visual_outlier_prob,
            (None, None) => (self.stop_go.total_rate() + p.speed_jump_rate) * dt,
        };
        let reach = (p.max_speed_m_s * dt).max(odometry_step_m.map_or(0.0, f64::abs));
        self.last_switch = (switch.clamp(0.0, 0.5), reach.max(0.01));
    }

    /// One odometry increment `d`: scaled by the hypothesis's scale error, or lost to a slip.
    fn move_by_odometry(&mut self, q: &mut Particle, dt: f64, d: f64) -> f64 {
        let p = &self.p;
        // Wheels that did not turn: the robot stands (a slip is the wheels turning further,
        // never a robot moving on its own).
        let floor = if d == 0.0 { 0.0 } else { 0.001 };
        let noise_sd = p.odometry_noise_frac * d.abs() + floor;
        let (slips_per_m, slip_length_m) = (p.slips_per_m, p.slip_length_m);
        let noise = noise_sd * self.gauss();
        // Slips last: the wheels spin on for a stretch while the robot stands or creeps
        // (entered per metre turned, left per metre turned).
        let u = self.rng.gen::<f64>();
        if q.slipping {
            q.slipping = u >= d.abs() / slip_length_m;
        } else {
            q.slipping = u < slips_per_m * d.abs();
        }
        let moved = if q.slipping {
            self.rng.gen::<f64>() * q.scale * d
        } else {
            q.scale * d + noise
        };
        q.scale += 0.0005 * self.gauss();
        if dt > 0.0 {
            q.v = moved / dt;
        }
        moved
    }

    /// Vision only, a visual step `d` ± `sd`: the hypothesis moves by it (now and then, the
    /// step being wrong, by its own speed instead), and its speed follows, so that it drives
    /// on sensibly when the visual odometry falls silent.
    fn move_by_vision(&mut self, q: &mut Particle, dt: f64, d: f64, sd: f64) -> f64 {
        if self.rng.gen::<f64>() < self.p.visual_outlier_prob {
            return self.drive_without_odometry(q, dt);
        }
        let scale = if self.step_reads_a_chamber(q) {
            q.visual_scale * q.chamber_read
        } else {
            q.visual_scale
        };
        let moved = scale * d + sd * self.gauss();
        // The scale wanders a little as the look of the wall changes.
        if self.p.visual_scale_sd > 0.0 {
            q.visual_scale += VISUAL_SCALE_WALK * self.visual_gauss();
        }
        if dt > 0.0 {
            q.v = moved / dt;
            // A stand or a back-off keeps the cruise speed the robot will drive on at.
            q.regime = Regime::of_speed(d / dt);
            if q.regime == Regime::Drive {
                q.cruise = q.v.clamp(0.0, self.p.max_speed_m_s);
            }
        }
        moved
    }

    /// Whether the wall the visual step reads lies, for this hypothesis, in the chamber it
    /// drives into: there the wall is not at the pipe's radius, so the step reads short
    /// (`Particle::chamber_read`). On the dev runs it read 0.23–0.83 of the true move from
    /// 0.2 m before an entry mouth to 0.4 m past it, and was absent on 52–91 % of those
    /// frames; from the manhole on, the camera looking into the next pipe, it read
    /// 0.92–1.03 (`scripts/chamber-steps.py`).
    fn step_reads_a_chamber(&self, q: &Particle) -> bool {
        self.map
            .segments
            .get(q.seg)
            .is_some_and(|s| q.x + self.sight.wall_near_m > s.mouth_down_m && q.x < s.end_m)
    }

    /// With odometry, the visual step weighs how far each hypothesis moved: those that
    /// slipped when the wall moved (or did not when it stood) lose weight. A step can be
    /// wrong altogether (`visual_outlier_prob`), so it never rules a hypothesis out.
    fn weigh_by_visual_step(&mut self, (d, sd): (f64, f64)) {
        let eps = self.p.visual_outlier_prob;
        let sd = (sd * sd + 0.002f64.powi(2)).sqrt();
        // The outlier's density: a step anywhere within half a metre.
        let wide = eps / 0.5;
        for i in 0..self.particles.len() {
            let r = self.particles[i].moved - d;
            let l = (1.0 - eps) * normal_pdf(r, sd) + wide;
            self.logw[i] += l.ln();
        }
    }

    /// A hypothesis that crossed into another segment draws that segment's joint layout and
    /// mouths.
    fn enter_segment(&mut self, q: &mut Particle) {
        let seg = self.map.segment_index(q.x).unwrap_or(0);
        if seg == q.seg {
            return;
        }
        let h = self.draw_layout(seg, q.h.spacing_m);
        let carried = (seg == q.seg + 1).then_some(q.mouths[2]);
        q.seg = seg;
        q.h = h;
        q.chamber_read = self.draw_chamber_read();
        self.draw_mouths(q, carried);
    }

    /// A fresh joint layout for segment `seg` from its prior; where the profile lacks the
    /// spacing, the hypothesis's `spacing_m` holds (one pipe product: a spacing learned
    /// upstream holds here too).
    fn draw_layout(&mut self, seg: usize, spacing_m: f64) -> JointHypothesis {
        let u = self.uniforms();
        let mut h = self.map.draw_hypothesis(seg, u);
        if !self.map.segments[seg].spacing_known() {
            h.spacing_m = spacing_m;
            h.phase_m = h.spacing_m * (1.0 - u[1]);
            h.rocker_down_m = rocker_for(h.spacing_m, u[2]);
        }
        h
    }

    /// Draw where the particle's chambers' mouths are and whether each shows; `upstream`
    /// carries the one already believed in when driving on from the segment before.
    fn draw_mouths(&mut self, q: &mut Particle, upstream: Option<Option<f64>>) {
        for i in 0..3 {
            q.mouths[i] = self.draw_mouth(q.seg, i);
        }
        if let Some(up) = upstream {
            q.mouths[0] = up;
        }
    }

    /// One mouth from the prior: `which` is 0 (the segment's upstream mouth), 1 (its
    /// downstream one) or 2 (the next segment's upstream one).
    fn draw_mouth(&mut self, seg: usize, which: usize) -> Option<f64> {
        let s = self.map.segments.get(seg)?;
        // Mouths move with the chamber's size: up-side mouths downstream of the manhole,
        // down-side ones upstream of it.
        let (nominal, sign) = match which {
            0 => (s.mouth_up_m, 1.0),
            1 => (s.mouth_down_m, -1.0),
            _ => (self.map.segments.get(seg + 1)?.mouth_up_m, 1.0),
        };
        let shows = self.rng.gen::<f64>() < self.p.mouth_visible_prob;
        let shift = self.p.chamber_half_sd_m * self.gauss();
        shows.then_some(nominal + sign * shift)
    }

    /// Vision-only motion, as an operator drives: a cruise speed that wanders a little and
    /// now and then changes; stands, and back-offs from a stand, as often and as long as
    /// the run has shown (`StopGo`).
    fn drive_without_odometry(&mut self, q: &mut Particle, dt: f64) -> f64 {
        let p = &self.p;
        let jump = p.speed_jump_rate * dt;
        let vmax = p.max_speed_m_s;
        let wander = p.speed_change_m_s * dt.sqrt();
        let change = self.stop_go.change(q.regime, dt, self.rng.gen::<f64>());
        match change {
            Some(Regime::Drive) => q.v = q.cruise,
            Some(Regime::Stand) => q.v = 0.0,
            // Back-offs differ: half to one and a half times the run's speed.
            Some(Regime::Back) => q.v = -self.stop_go.back_speed() * self.rng.gen_range(0.5..1.5),
            None if q.regime != Regime::Drive => {}
            None if self.rng.gen::<f64>() < jump => {
                // A new speed is a nudge of the old one (half to one and a half times).
                q.cruise = (q.cruise * self.rng.gen_range(0.5..1.5)).clamp(0.02, vmax);
                q.v = q.cruise;
            }
            None => {
                q.cruise = (q.cruise + wander * self.gauss()).clamp(0.0, vmax);
                q.v = q.cruise;
            }
        }
        if let Some(to) = change {
            q.regime = to;
        }
        q.v * dt + 0.002 * self.gauss()
    }

    /// The ring expected nearest to chainage `z` under hypothesis `q`, with the chance of
    /// seeing such a ring: joints of the particle's segment and, across the chamber ahead,
    /// the mouths either side of it and the next segment's joints (unknown phase: spread).
    /// `clutter` is the chance that such a ring is no landmark at all (spread over the
    /// range the detector sees, `CLUTTER_SPAN_M`); `looks` how likely the ring's look is
    /// under each cause (worked out once a frame, not per hypothesis).
    fn likelihood_of_ring(
        &self,
        q: &Particle,
        z: f64,
        sd: f64,
        clutter: f64,
        looks: &RingLooks,
    ) -> (f64, RingCause) {
        let floor = looks.clutter * clutter / CLUTTER_SPAN_M;
        let keep = 1.0 - clutter;
        let mut best = (floor, RingCause::Clutter);
        let mut total = floor;
        let Some(seg) = self.map.segments.get(q.seg) else {
            return best;
        };
        let mut consider = |l: f64, cause: RingCause, best: &mut (f64, RingCause)| {
            let l = keep * l;
            total += l;
            if l > best.0 {
                *best = (l, cause);
            }
        };
        if let Some((k, j)) = seg.nearest_joint(&q.h, z) {
            let lay_sd = (sd * sd + self.p.laying_sd_m.powi(2)).sqrt();
            consider(
                looks.joint * normal_pdf(z - j, lay_sd),
                RingCause::Joint(q.seg, j, seg.neighbour_gap(&q.h, k)),
                &mut best,
            );
        }
        for (i, m) in q.mouths.iter().enumerate() {
            let Some(m) = m else { continue };
            // The segment's downstream mouth opens onto its chamber; the others are seen
            // from inside a chamber, a lit pipe in the chamber's wall.
            let look = if i == 1 {
                looks.into_chamber
            } else {
                looks.from_chamber
            };
            consider(
                look * normal_pdf(z - m, sd),
                RingCause::Mouth(*m),
                &mut best,
            );
        }
        if let Some(next) = self.map.segments.get(q.seg + 1) {
            if z > next.mouth_up_m && !next.phase_known() {
                // Joints of a segment not yet entered: any phase, so a density of 1/L.
                let l_next = match &next.joints {
                    super::map::JointLayout::Spaced {
                        spacing_m: Some(l), ..
                    } => *l,
                    _ => 2.0,
                };
                consider(looks.joint / l_next, RingCause::Clutter, &mut best);
            }
        }
        (total, best.1)
    }

    /// The standard deviation of a ring's range `d` from its image radius, m.
    pub fn range_sd(&self, d: f64) -> f64 {
        self.p.ring_radius_sd_px * d * d / self.sight.focal_radius + 0.02
    }

    /// The nearest joint a hypothesis expects in the counting band, as a distance ahead.
    fn joint_expected_in_band(&self, q: &Particle) -> Option<f64> {
        let seg = self.map.segments.get(q.seg)?;
        let (near, far) = (self.sight.band_near_m, self.sight.band_far_m);
        let (k, j) = seg.nearest_joint(&q.h, q.x + near)?;
        let j = if j < q.x + near {
            seg.joint(&q.h, k + 1)?
        } else {
            j
        };
        (j - q.x <= far).then_some(j - q.x)
    }

    /// Weigh by this frame's ring: `seen` is the range of the nearest ring reported (None:
    /// none). A hypothesis is weighed by how well its expected rings explain the range
    /// (`weight` tempers evidence repeated over consecutive frames; 1 = one independent
    /// observation) and, where it expects a joint in the band nearer than anything
    /// reported, by `miss_prob`, the chance the detector misses a joint altogether (learned
    /// over the run, [`super::misses`]) — spread over the band's length as the hypothesis
    /// moves through it, since one faint joint is missed in every frame alike, and a robot
    /// stopped at it adds no new evidence.
    pub fn observe_ring(
        &mut self,
        seen: Option<f64>,
        in_band: bool,
        inside: Option<f64>,
        weight: f64,
        miss_prob: f64,
    ) -> Option<Relocation> {
        // Rings beyond the band are small, and on real pipes often the pipe's dark far end
        // or a stain at a constant range: by default they are not evidence.
        let seen = seen.filter(|_| in_band || self.p.use_far_rings);
        let weight = if in_band { weight } else { weight * 0.25 };
        let sd = seen.map(|d| self.range_sd(d));
        // A ring beyond the band is small and often something else (a lateral, a stain).
        let clutter = if in_band {
            self.p.ring_clutter
        } else {
            self.p.far_ring_clutter
        };
        let band = (self.sight.band_far_m - self.sight.band_near_m).max(0.05);
        let miss = miss_prob.max(1e-6).ln() / band;
        let looks = RingLooks::of(inside, &self.p);
        // The cloud's own likelihood of the ring (its weights before this frame), for the
        // test of whether it is lost: only a ring that looks like a mouth into a chamber
        // can say so.
        let mouth_like = self.p.relocate_at_mouths && in_band && looks.looks_into_chamber();
        let prior = if mouth_like {
            self.weights()
        } else {
            Vec::new()
        };
        let mut cloud = 0.0;
        for i in 0..self.particles.len() {
            let q = self.particles[i];
            let expected = self.joint_expected_in_band(&q);
            let unseen = match (seen, sd) {
                (Some(d), Some(sd)) => expected.is_some_and(|e| e < d - 3.0 * sd),
                _ => expected.is_some(),
            };
            let mut logl = if unseen { miss * q.moved.abs() } else { 0.0 };
            if let (Some(d), Some(sd)) = (seen, sd) {
                let (l, _) = self.likelihood_of_ring(&q, q.x + d, sd, clutter, &looks);
                logl += weight * l.max(1e-300).ln();
                if let Some(w) = prior.get(i) {
                    cloud += w * l;
                }
            }
            self.logw[i] += logl;
        }
        match (seen, sd) {
            (Some(d), Some(sd)) if mouth_like => self.test_lost(d, sd, &looks, cloud, weight),
            _ => {
                self.lost.quiet();
                None
            }
        }
    }

    /// The downstream mouths a lost camera seeing a mouth `d` ahead could be at: each
    /// segment's whose camera position lies within `relocate::REACH_M` of the cloud.
    fn mouths_in_reach(&self, d: f64) -> Vec<usize> {
        let (mean, _) = self.moments(|q| q.x);
        (0..self.map.segments.len())
            .filter(|k| (self.map.segments[*k].mouth_down_m - d - mean).abs() <= relocate::REACH_M)
            .collect()
    }

    /// One frame of the lost test with a mouth-looking ring `d` ± `sd` ahead, whose
    /// likelihood under the cloud is `cloud`; re-place the lost share at the mouth.
    fn test_lost(
        &mut self,
        d: f64,
        sd: f64,
        looks: &RingLooks,
        cloud: f64,
        weight: f64,
    ) -> Option<Relocation> {
        let mouths = self.mouths_in_reach(d);
        // Re-placing needs survivors to take the motion from.
        if mouths.is_empty() || self.particles.len() < 2 {
            self.lost.quiet();
            return None;
        }
        // The weights once: the spacing's mean, the mean position before and the choice
        // of hypotheses to replace all read them.
        let w = self.weights();
        let mean_spacing = self.weighted_mean(&w, |q| q.h.spacing_m);
        let clutter = self.p.ring_clutter;
        let lost = relocate::lost_likelihood(
            mouths.len(),
            self.p.mouth_visible_prob,
            (looks.into_chamber, looks.joint),
            mean_spacing.max(0.3),
            1.0 - clutter,
            looks.clutter * clutter / CLUTTER_SPAN_M,
        );
        let share = lost.at_a_mouth(self.lost.observe(lost.total, cloud, weight)?);
        // Less than one hypothesis's worth at a mouth (no mouth shows, the profile says):
        // nothing to re-place.
        if share * (self.particles.len() as f64) < 0.5 {
            return None;
        }
        let before = self.weighted_mean(&w, |q| q.x);
        let segment = self.relocate(d, sd, share, &mouths, &w);
        Some(Relocation {
            segment,
            share,
            before_m: before,
        })
    }

    /// Draw `share` of the hypotheses afresh at one of `mouths` (segments whose downstream
    /// mouth the ring `d` ± `sd` ahead is), replacing the least likely ones; they keep a
    /// random survivor's motion (speed, scales), and the weights are split `share` to
    /// them and the rest to the survivors.
    fn relocate(&mut self, d: f64, sd: f64, share: f64, mouths: &[usize], w: &[f64]) -> usize {
        let n = self.particles.len();
        let fresh = ((share * n as f64).round() as usize).clamp(1, n - 1);
        let mut order: Vec<usize> = (0..n).collect();
        order.sort_by(|a, b| w[*a].total_cmp(&w[*b]));
        let (replaced, kept) = order.split_at(fresh);
        let kept_mass: f64 = kept.iter().map(|i| w[*i]).sum::<f64>().max(1e-300);
        // Where the hypotheses were in the previous frame: the smoother's switched move
        // starts from there.
        let (lo, hi) = self
            .particles
            .iter()
            .map(|q| q.x - q.moved)
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), x| {
                (lo.min(x), hi.max(x))
            });
        let mut farthest: f64 = 0.0;
        for &i in replaced {
            let donor = self.particles[kept[self.rng.gen_range(0..kept.len())]];
            let seg = mouths[self.rng.gen_range(0..mouths.len())];
            let mouth =
                self.map.segments[seg].mouth_down_m - self.p.chamber_half_sd_m * self.gauss();
            let x = mouth - d + sd * self.gauss();
            let h = self.draw_layout(seg, donor.h.spacing_m);
            let mut q = Particle {
                x,
                moved: 0.0,
                slipping: false,
                seg,
                h,
                ..donor
            };
            self.draw_mouths(&mut q, None);
            q.mouths[1] = Some(mouth);
            farthest = farthest.max((x - lo).max(4.0 * (hi - x)));
            self.particles[i] = q;
            self.logw[i] = (share / fresh as f64).ln();
        }
        for &i in kept {
            self.logw[i] = (w[i] * (1.0 - share) / kept_mass).max(1e-300).ln();
        }
        // The smoother's transition must allow the jump (its switched move reaches a
        // quarter as far back as ahead).
        let (switch, reach) = self.last_switch;
        self.last_switch = (switch.max(share), reach.max(farthest));
        // The chamber most of the fresh hypotheses went to.
        let mut votes = vec![0usize; self.map.segments.len()];
        for &i in replaced {
            votes[self.particles[i].seg] += 1;
        }
        (0..votes.len()).max_by_key(|k| votes[*k]).unwrap_or(0)
    }

    /// Weighted probabilities of what explains a ring `d` ahead: (joint, mouth, clutter)
    /// and the weighted mean chainage of the joint it would be.
    pub fn explain_ring(&self, d: f64, inside: Option<f64>) -> RingExplanation {
        let sd = self.range_sd(d);
        let w = self.weights();
        let looks = RingLooks::of(inside, &self.p);
        let mut e = RingExplanation::default();
        let mut joints = Vec::new();
        let mut gaps = Vec::new();
        for (q, wi) in self.particles.iter().zip(&w) {
            match self
                .likelihood_of_ring(q, q.x + d, sd, self.p.ring_clutter, &looks)
                .1
            {
                RingCause::Joint(_, z, gap) => {
                    e.joint += wi;
                    joints.push((z, *wi));
                    gaps.push((gap, *wi));
                }
                RingCause::Mouth(_) => e.mouth += wi,
                RingCause::Clutter => e.clutter += wi,
            }
        }
        if !joints.is_empty() {
            e.joint_m = Some(super::weighted_median(&mut joints));
            e.joint_gap_m = Some(super::weighted_median(&mut gaps));
        }
        e
    }

    /// Weigh by the manhole classifier's window rising or falling. A rise is the camera
    /// starting to look into a chamber: with a measured lead, about `lead_m` before the
    /// manhole (a normal of `lead_sd_m`) or now and then the window rising again while
    /// inside one; unmeasured, anywhere from `lead_max_m` before the manhole to its far
    /// mouth. A fall is the camera leaving the chamber into the next pipe. Either may be a
    /// false alarm (`manhole_false_rate`) anywhere.
    pub fn observe_chamber(&mut self, edge: ChamberEdge) {
        let half = self.map.chamber_half_m;
        let sight = self.sight;
        let reach = sight.lead_reach_m();
        let likelihood = |x: f64, m: f64| match (edge, sight.lead_sd_m) {
            (ChamberEdge::Rise, None) => soft_box(x, m - sight.lead_max_m, m + half + 0.3, 0.3),
            (ChamberEdge::Rise, Some(sd)) => {
                let z = (x - (m - sight.lead_m)) / sd;
                let entry = if x >= m - reach {
                    (-0.5 * z * z).exp()
                } else {
                    0.0
                };
                let inside = soft_box(x, m - half - 0.3, m + half + 0.3, 0.3);
                (1.0 - RERISE_SHARE) * entry + RERISE_SHARE * inside
            }
            (ChamberEdge::Fall, _) => soft_box(x, m - 0.3, m + half + 1.5, 0.3),
        };
        for i in 0..self.particles.len() {
            let x = self.particles[i].x;
            let hit = self
                .map
                .manhole_m
                .iter()
                .map(|m| likelihood(x, *m))
                .fold(0.0, f64::max);
            self.logw[i] += (self.p.manhole_false_rate + hit).ln();
        }
    }

    /// Share of the weight whose camera lies in manhole `i`'s recognition region.
    pub fn chamber_probability(&self, i: usize) -> f64 {
        let m = self.map.manhole_m[i];
        let (lo, hi) = (
            m - self.sight.lead_reach_m() - 0.3,
            m + self.map.chamber_half_m + 1.8,
        );
        self.particles
            .iter()
            .zip(self.weights())
            .filter(|(q, _)| q.x >= lo && q.x <= hi)
            .map(|(_, w)| w)
            .sum()
    }

    /// Normalised weights.
    pub fn weights(&self) -> Vec<f64> {
        let max = self.logw.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let w: Vec<f64> = self.logw.iter().map(|l| (l - max).exp()).collect();
        let s: f64 = w.iter().sum();
        w.into_iter().map(|v| v / s).collect()
    }

    /// Weighted mean of a particle quantity under the normalised weights `w`.
    fn weighted_mean(&self, w: &[f64], f: impl Fn(&Particle) -> f64) -> f64 {
        self.particles.iter().zip(w).map(|(q, w)| w * f(q)).sum()
    }

    /// Weighted mean and standard deviation of a particle quantity.
    pub fn moments(&self, f: impl Fn(&Particle) -> f64) -> (f64, f64) {
        let w = self.weights();
        let mean = self.weighted_mean(&w, &f);
        let var: f64 = self
            .particles
            .iter()
            .zip(&w)
            .map(|(q, w)| w * (f(q) - mean).powi(2))
            .sum();
        (mean, var.max(0.0).sqrt())
    }

    /// Weighted mean and standard deviation of a quantity over the particles in segment
    /// `seg` (None when none is there).
    pub fn moments_in_segment(
        &self,
        seg: usize,
        f: impl Fn(&Particle) -> f64,
    ) -> Option<(f64, f64)> {
        let w = self.weights();
        let inside: Vec<(f64, f64)> = self
            .particles
            .iter()
            .zip(&w)
            .filter(|(q, _)| q.seg == seg)
            .map(|(q, w)| (f(q), *w))
            .collect();
        let total: f64 = inside.iter().map(|p| p.1).sum();
        if total <= 0.0 {
            return None;
        }
        let mean = inside.iter().map(|(v, w)| v * w).sum::<f64>() / total;
        let var = inside
            .iter()
            .map(|(v, w)| w * (v - mean).powi(2))
            .sum::<f64>()
            / total;
        Some((mean, var.max(0.0).sqrt()))
    }

    pub fn params(&self) -> &EstimatorParams {
        &self.p
    }

    /// Share of the weight for which `pred` holds.
    pub fn probability(&self, pred: impl Fn(&Particle) -> bool) -> f64 {
        self.particles
            .iter()
            .zip(self.weights())
            .filter(|(q, _)| pred(q))
            .map(|(_, w)| w)
            .sum()
    }

    /// The weighted set as it stands, for the smoother.
    pub fn snapshot(&self) -> Snapshot {
        Snapshot {
            x: self.particles.iter().map(|q| q.x as f32).collect(),
            w: self.weights().into_iter().map(|w| w as f32).collect(),
            v: self.particles.iter().map(|q| q.v as f32).collect(),
            scale: self.particles.iter().map(|q| q.scale as f32).collect(),
            // The scale the next visual step is taken at (the chamber's shortfall included).
            visual_scale: self
                .particles
                .iter()
                .map(|q| {
                    let read = if self.step_reads_a_chamber(q) {
                        q.chamber_read
                    } else {
                        1.0
                    };
                    (q.visual_scale * read) as f32
                })
                .collect(),
            dt_s: self.last_step.0,
            odometry_step_m: self.last_step.1,
            step_sd_m: self.last_step.2,
            visual_step_m: self.last_step.3,
            switch_prob: self.last_switch.0,
            reach_m: self.last_switch.1,
        }
    }

    /// Resample (systematic) when the effective sample size falls below half, then
    /// roughen the static parameters a little so they keep some diversity.
    pub fn maybe_resample(&mut self) {
        let w = self.weights();
        let ess = 1.0 / w.iter().map(|v| v * v).sum::<f64>();
        let n = self.particles.len();
        if ess >= n as f64 / 2.0 {
            return;
        }
        let step = 1.0 / n as f64;
        let mut u = self.rng.gen::<f64>() * step;
        let mut c = w[0];
        let mut i = 0;
        let mut out = Vec::with_capacity(n);
        for _ in 0..n {
            while u > c && i < n - 1 {
                i += 1;
                c += w[i];
            }
            out.push(self.particles[i]);
            u += step;
        }
        // Regularise: jitter the static unknowns by a fraction of their current spread, so
        // a broad posterior keeps exploring and a settled one stays put.
        let spread = |f: fn(&Particle) -> f64| {
            let m = out.iter().map(f).sum::<f64>() / n as f64;
            (out.iter().map(|q| (f(q) - m).powi(2)).sum::<f64>() / n as f64).sqrt()
        };
        let phase_sd = 0.2 * spread(|q| q.h.phase_m) + 0.002;
        let spacing_sd = 0.2 * spread(|q| q.h.spacing_m) + 0.001;
        let rocker_sd = 0.2 * spread(|q| q.h.rocker_down_m) + 0.002;
        for q in &mut out {
            if let Some(seg) = self.map.segments.get(q.seg) {
                if seg.downstream_rocker && !matches!(seg.joints, JointLayout::Known(_)) {
                    q.h.rocker_down_m += rocker_sd * self.rng.sample::<f64, _>(StandardNormal);
                    q.h.rocker_down_m = q.h.rocker_down_m.clamp(MIN_ROCKER_M, q.h.spacing_m);
                }
                if !seg.phase_known() {
                    q.h.phase_m += phase_sd * self.rng.sample::<f64, _>(StandardNormal);
                }
                if !seg.spacing_known() {
                    q.h.spacing_m += spacing_sd * self.rng.sample::<f64, _>(StandardNormal);
                    q.h.spacing_m = q.h.spacing_m.clamp(SPACING_PRIOR_M.0, SPACING_PRIOR_M.1);
                }
            }
            q.scale += 0.001 * self.rng.sample::<f64, _>(StandardNormal);
            if self.p.visual_scale_sd > 0.0 {
                q.visual_scale += 0.001 * self.visual_gauss();
            }
        }
        // Mouths not yet seen would lose their prior's variety to copying: now and then one
        // is drawn afresh (rejuvenation), the rest jittered a little.
        for q in &mut out {
            for i in 0..3 {
                if self.rng.gen::<f64>() < MOUTH_REDRAW {
                    q.mouths[i] = self.draw_mouth(q.seg, i);
                } else if let Some(m) = &mut q.mouths[i] {
                    *m += 0.005 * self.rng.sample::<f64, _>(StandardNormal);
                }
            }
        }
        self.particles = out;
        self.logw = vec![0.0; n];
    }
}

/// What a ring seen now most likely is.
#[derive(Debug, Clone, Copy, Default)]
pub struct RingExplanation {
    pub joint: f64,
    pub mouth: f64,
    pub clutter: f64,
    pub joint_m: Option<f64>,
    /// How far that joint lies from its nearer neighbour (weighted median), m.
    pub joint_gap_m: Option<f64>,
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The cause a look favours most, of the three landmarks.
    fn favoured(inside: f64) -> &'static str {
        let l = RingLooks::of(Some(inside), &EstimatorParams::default());
        let mut causes = [
            (l.into_chamber, "into a chamber"),
            (l.joint, "joint"),
            (l.from_chamber, "from a chamber"),
        ];
        causes.sort_by(|a, b| b.0.total_cmp(&a.0));
        causes[0].1
    }

    #[test]
    fn a_rings_look_tells_a_mouth_into_a_chamber_a_joint_and_a_mouth_seen_from_one_apart() {
        // The renders' 5–95 % of each cause (docs/accuracy.md, twenty-first session).
        for r in [0.04, 0.10, 0.30] {
            assert_eq!(favoured(r), "into a chamber", "{r}");
        }
        for r in [0.56, 0.64, 0.75] {
            assert_eq!(favoured(r), "joint", "{r}");
        }
        for r in [0.93, 1.06, 1.48] {
            assert_eq!(favoured(r), "from a chamber", "{r}");
        }
    }

    #[test]
    fn no_look_is_ruled_out_by_one_frame_and_an_unknown_look_weighs_nothing() {
        let unknown = RingLooks::of(None, &EstimatorParams::default());
        assert_eq!(
            (
                unknown.into_chamber,
                unknown.joint,
                unknown.from_chamber,
                unknown.clutter
            ),
            (1.0, 1.0, 1.0, 1.0)
        );
        for r in [1e-6, 0.01, 0.2, 0.5, 0.8, 1.2, 3.0, 50.0, f64::NAN, -1.0] {
            let l = RingLooks::of(Some(r), &EstimatorParams::default());
            for v in [l.into_chamber, l.joint, l.from_chamber, l.clutter] {
                // At worst the floor: a tenth of "any look".
                assert!(v.is_finite() && v >= 0.1 / 5.5 - 1e-9, "{r}: {v}");
            }
        }
    }
}
