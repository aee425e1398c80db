//! A simulated camera: the profile's synthetic pipe rendered, frame by frame, from where the
//! simulated robot actually is. It is a live [`FrameSource`] like `camera:N`, so the demo is
//! a live survey like any other (the same session, the real safety gate, the simulated
//! robot's drivers and bytes); only the pictures are drawn instead of taken.
//!
//! The robot's position comes from a closure (the simulated wheels' travel), so nothing here
//! knows the hardware layer, and nothing the survey sees comes from the scene's truth.

use std::time::{Duration, Instant};

use opencv::core::Mat;
use opencv::prelude::*;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::look::Family;
use super::render::{CameraPose, Intrinsics};
use super::world::{self, Variation, World};
use crate::profile::Profile;
use crate::source::{Frame, FrameSource, SourceError};

/// Where the robot is, metres of travel from the start (the simulated wheels' true travel).
pub type Position = Box<dyn Fn() -> f64 + Send>;

pub struct SimCamera {
    world: World,
    k: Intrinsics,
    start_m: f64,
    end_m: f64,
    position: Position,
    period: Duration,
    /// Render as fast as possible instead of at the frame rate (measurements).
    full_speed: bool,
    next_due: Option<Instant>,
    index: u64,
    buf: Vec<u8>,
}

impl SimCamera {
    /// The profile's pipe (its `[synth]` look and defects), rendered at the profile camera's
    /// size and frame rate.
    pub fn new(profile: &Profile, seed: u64, position: Position, full_speed: bool) -> SimCamera {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let params = profile.synth.clone().unwrap_or_default();
        let family = Family::parse(&params.look).unwrap_or(Family::Concrete);
        let variation = Variation::parse(&params.variation).unwrap_or(Variation::Plain);
        let world = world::build(
            profile,
            &params,
            variation,
            family,
            &mut rng,
            &mut super::world_rng(seed),
        );
        let cam = &profile.camera;
        let k = Intrinsics::of(cam);
        let start_m = profile.start_chainage_m();
        let end_m = profile
            .manholes
            .last()
            .map_or(start_m + profile.pipe.length_m, |m| m.chainage_m);
        let fps = params.fps.max(1.0);
        SimCamera {
            world,
            k,
            start_m,
            end_m,
            position,
            period: Duration::from_secs_f64(1.0 / fps),
            full_speed,
            next_due: None,
            index: 0,
            buf: Vec::new(),
        }
    }

    fn render(&mut self) -> Result<Mat, String> {
        let z_m = (self.start_m + (self.position)()).clamp(self.start_m, self.end_m);
        let m = self.world.mount;
        let pose = CameraPose {
            z_m,
            x_m: m.x_m,
            y_m: m.y_m,
            yaw_rad: m.yaw_rad,
            pitch_rad: m.pitch_rad,
            gain: if self.world.in_chamber(z_m) { 2.5 } else { 1.0 },
        };
        self.world.scene.render(&pose, &self.k, &mut self.buf);
        let m = Mat::from_slice(&self.buf).map_err(|e| e.to_string())?;
        m.reshape(3, self.k.height as i32)
            .and_then(|m| m.try_clone())
            .map_err(|e| e.to_string())
    }
}

impl FrameSource for SimCamera {
    fn next_frame(&mut self) -> Option<Result<Frame, SourceError>> {
        // A camera delivers at its frame rate: wait for the next frame's time.
        if !self.full_speed {
            let due = *self.next_due.get_or_insert_with(Instant::now);
            if let Some(wait) = due.checked_duration_since(Instant::now()) {
                std::thread::sleep(wait);
            }
            self.next_due = Some(due.max(Instant::now() - self.period) + self.period);
        }
        let image = self.render();
        let frame = Frame {
            index: self.index,
            t_s: 0.0,
            odometry_m: None,
            problem: image.as_ref().err().cloned(),
            image: image.ok(),
            encoded: None,
        };
        self.index += 1;
        Some(Ok(frame))
    }

    fn len_hint(&self) -> Option<u64> {
        None
    }

    fn describe(&self) -> String {
        "simulated camera (synthetic pipe)".into()
    }

    fn is_live(&self) -> bool {
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frames_follow_the_position_and_come_at_the_frame_rate() {
        let profile = Profile::demo();
        let pos = std::sync::Arc::new(std::sync::Mutex::new(0.0f64));
        let p = pos.clone();
        let mut cam = SimCamera::new(&profile, 1, Box::new(move || *p.lock().unwrap()), false);
        let t = Instant::now();
        let a = cam.next_frame().unwrap().unwrap();
        *pos.lock().unwrap() = 3.0;
        let b = cam.next_frame().unwrap().unwrap();
        let _c = cam.next_frame().unwrap().unwrap();
        assert!(cam.is_live());
        assert_eq!((a.index, b.index), (0, 1));
        let (ia, ib) = (a.image.unwrap(), b.image.unwrap());
        assert_eq!(ia.cols() as u32, profile.camera.width);
        // Another place in the pipe, another picture.
        let diff = opencv::core::norm2(&ia, &ib, opencv::core::NORM_L1, &opencv::core::no_array())
            .unwrap();
        assert!(diff > 0.0);
        let fps = profile.synth.as_ref().map_or(10.0, |s| s.fps);
        assert!(t.elapsed().as_secs_f64() >= 1.9 / fps, "{:?}", t.elapsed());
    }
}
