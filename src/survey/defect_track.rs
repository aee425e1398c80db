//! One defect, one event: the detector's boxes, frame after frame, associated into tracks
//! (box overlap with the track's last view, or the same place along the pipe and around
//! it), each track ending as one [`DefectEvent`] once the camera has gone on past it. Where
//! along the pipe a defect lies comes from one view: a wall point seen ρ pixels from the
//! image centre lies f·R/ρ ahead of the camera (the same pinhole relation the joint rings
//! use), added to the estimator's chainage of that frame. Plain data in and out: no image,
//! no OpenCV, no log.

use crate::perception::defects::decode::{clock_of, BoxPx};
use crate::perception::defects::Detection;

/// How the tracker sees the camera and pipe, in the detection frames' own pixels.
#[derive(Debug, Clone, Copy)]
pub struct TrackGeometry {
    pub fy_px: f64,
    pub cx_px: f64,
    pub cy_px: f64,
    pub width: i32,
    pub height: i32,
    pub radius_m: f64,
}

/// The tracker's rules, with the reasons for their values.
#[derive(Debug, Clone, Copy)]
pub struct TrackParams {
    /// A detection joins a track whose last box it overlaps this much (IoU)…
    pub match_iou: f32,
    /// …or whose place it is within this far along the pipe (plus a quarter of the
    /// distance ahead: a far view places less well), m…
    pub match_m: f64,
    /// …and this far around it, clock hours.
    pub match_clock_h: f64,
    /// A track ends when the camera has travelled this far since it was last seen, m (a
    /// defect leaves the picture when the camera is about 0.3 m from it).
    pub end_after_m: f64,
    /// A track with fewer views than this is dropped as a false alarm: a real defect is in
    /// view for a metre or more of travel, so in many detection frames.
    pub min_views: usize,
    /// …or seen over less camera travel than this, m (first view to last): a defect on the
    /// wall stays a defect from 2.5 m ahead to 0.4 m, while a joint or a chamber's mouth
    /// that the detector misreads looks like one only from about one distance.
    pub min_travel_m: f64,
    /// …or whose views of the voted class sum to less confidence than this: several
    /// confident views, not one lucky frame and a few doubtful ones.
    pub min_evidence: f32,
    /// Nearest ahead a single view may place a defect, m, and farthest a detection is
    /// taken from, m: near the image centre a few pixels are metres of pipe, and the
    /// detector was trained on defects 0.4 to 2.6 m ahead.
    pub ahead_m: (f64, f64),
}

impl Default for TrackParams {
    fn default() -> Self {
        TrackParams {
            match_iou: 0.2,
            match_m: 0.5,
            match_clock_h: 1.5,
            end_after_m: 1.0,
            min_views: 3,
            min_travel_m: MIN_TRAVEL_M,
            min_evidence: MIN_EVIDENCE,
            ahead_m: (0.2, 3.5),
        }
    }
}

/// The default [`TrackParams::min_travel_m`], m. Chosen on the development runs (demo seeds
/// 4 and 6, the seed-21 six-defect set-up; docs/defects.md): the 12 true defects there were
/// seen over 0.79 m of travel or more, the 3 false ones on joints over 0.21–0.39 m.
pub const MIN_TRAVEL_M: f64 = 0.5;
/// The default [`TrackParams::min_evidence`] (summed confidence of the voted class): a floor
/// of about five views at the detector's usual 0.4–0.5 on a doubtful one. On the development
/// runs the true defects summed 3.4 or more; no false one was below it.
pub const MIN_EVIDENCE: f32 = 2.0;

/// One view of a defect: the frame, the camera's chainage then, the box.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct View {
    pub frame: u64,
    pub t_s: f64,
    pub camera_chainage_m: f64,
    pub class_id: usize,
    pub confidence: f32,
    pub bbox: BoxPx,
}

/// A finished track: what the log's `defect` line says.
#[derive(Debug, Clone, PartialEq)]
pub struct DefectEvent {
    /// The track's id (in the order tracks began), for the snapshot it was given.
    pub track: u64,
    /// The class by confidence-weighted vote of the views.
    pub class_id: usize,
    /// The best view (highest confidence of the voted class): frame, box, confidence.
    pub best: View,
    /// Where it lies along the pipe (from the view that places it best), m.
    pub chainage_m: f64,
    /// Where it begins and ends along the pipe, from the same view, m.
    pub start_m: f64,
    pub finish_m: f64,
    /// Clock position of the best view's box centre, hours (12 = crown).
    pub clock_h: f64,
    /// Every view, in frame order: a later stage can range the defect from two of them.
    pub views: Vec<View>,
}

#[derive(Debug, Clone)]
struct Track {
    id: u64,
    views: Vec<View>,
    /// The place estimate of the view that places it best, m, and that view's ρ.
    chainage_m: f64,
    placed_rho_px: f64,
    /// Index in `views` of the view that placed it.
    placed_by: usize,
    clock_h: f64,
    last_seen_camera_m: f64,
}

#[derive(Debug, Clone)]
pub struct DefectTracker {
    geometry: TrackGeometry,
    params: TrackParams,
    tracks: Vec<Track>,
    next_id: u64,
}

/// The result of one frame: tracks that just ended (as events), and the tracks whose best
/// view is now this frame (their snapshot should be taken from it).
#[derive(Debug, Clone, Default)]
pub struct TrackUpdate {
    pub finished: Vec<DefectEvent>,
    pub new_best: Vec<(u64, BoxPx)>,
}

impl DefectTracker {
    pub fn new(geometry: TrackGeometry, params: TrackParams) -> DefectTracker {
        DefectTracker {
            geometry,
            params,
            tracks: Vec::new(),
            next_id: 1,
        }
    }

    /// Radius of a box's centre from the principal point, and the box's half extent along
    /// that direction, pixels.
    fn radial(&self, b: &BoxPx) -> (f64, f64) {
        let g = &self.geometry;
        let (cx, cy) = b.centre();
        let (dx, dy) = (cx as f64 - g.cx_px, cy as f64 - g.cy_px);
        let rho = (dx * dx + dy * dy).sqrt().max(1.0);
        let (ux, uy) = (dx / rho, dy / rho);
        let half = b.width() as f64 / 2.0 * ux.abs() + b.height() as f64 / 2.0 * uy.abs();
        (rho, half)
    }

    /// How far ahead of the camera a wall point ρ pixels from the centre lies, m.
    fn ahead_of(&self, rho_px: f64) -> f64 {
        let (lo, hi) = self.params.ahead_m;
        (self.geometry.fy_px * self.geometry.radius_m / rho_px.max(1.0)).clamp(lo, hi)
    }

    fn touches_border(&self, b: &BoxPx) -> bool {
        let g = &self.geometry;
        b.x0 <= 1.0 || b.y0 <= 1.0 || b.x1 >= g.width as f32 - 1.0 || b.y1 >= g.height as f32 - 1.0
    }

    fn clock(&self, b: &BoxPx) -> f64 {
        let (x, y) = b.centre();
        clock_of(x, y, self.geometry.width, self.geometry.height)
    }

    /// One detection frame: associate, extend, start and end tracks.
    pub fn update(
        &mut self,
        frame: u64,
        t_s: f64,
        camera_chainage_m: f64,
        detections: &[Detection],
    ) -> TrackUpdate {
        let mut out = TrackUpdate::default();
        let mut taken = vec![false; self.tracks.len()];
        for d in self.one_box_per_defect(detections) {
            let view = View {
                frame,
                t_s,
                camera_chainage_m,
                class_id: d.class_id,
                confidence: d.confidence,
                bbox: d.bbox,
            };
            let (rho, _) = self.radial(&d.bbox);
            let ahead = self.geometry.fy_px * self.geometry.radius_m / rho;
            if ahead > self.params.ahead_m.1 {
                continue;
            }
            let place = camera_chainage_m + self.ahead_of(rho);
            let clock = self.clock(&d.bbox);
            let found = self.best_match(&d.bbox, place, ahead, clock, &taken);
            let i = match found {
                Some(i) => i,
                None => {
                    self.tracks.push(Track {
                        id: self.next_id,
                        views: Vec::new(),
                        chainage_m: place,
                        placed_rho_px: 0.0,
                        placed_by: 0,
                        clock_h: clock,
                        last_seen_camera_m: camera_chainage_m,
                    });
                    self.next_id += 1;
                    taken.push(false);
                    self.tracks.len() - 1
                }
            };
            taken[i] = true;
            let border = self.touches_border(&d.bbox);
            let t = &mut self.tracks[i];
            let was_best = t.views.iter().map(|v| v.confidence).fold(0.0f32, f32::max);
            t.views.push(view);
            t.last_seen_camera_m = camera_chainage_m;
            t.clock_h = clock;
            // The nearest whole view places it best (an error in ρ matters less near by);
            // a box cut by the image edge has its centre pulled inward, so it only counts
            // until a whole one is seen.
            let score = if border { rho * 0.5 } else { rho };
            if score > t.placed_rho_px {
                t.placed_rho_px = score;
                t.placed_by = t.views.len() - 1;
                t.chainage_m = place;
            }
            if d.confidence > was_best {
                out.new_best.push((t.id, d.bbox));
            }
        }
        let end_after = self.params.end_after_m;
        let (done, open): (Vec<Track>, Vec<Track>) = std::mem::take(&mut self.tracks)
            .into_iter()
            .partition(|t| (camera_chainage_m - t.last_seen_camera_m).abs() > end_after);
        self.tracks = open;
        out.finished = done.into_iter().filter_map(|t| self.event_of(t)).collect();
        out
    }

    /// The frame's detections, most confident first, without a box that overlaps a more
    /// confident one of the same class by the association's IoU: the detector's per-class
    /// NMS (IoU 0.45) leaves two boxes on one long defect (a crack along the pipe, seen as
    /// two overlapping parts), and a track takes one box a frame, so the second would
    /// start a track of its own and the defect would be logged twice.
    fn one_box_per_defect<'a>(&self, detections: &'a [Detection]) -> Vec<&'a Detection> {
        let mut by_confidence: Vec<&Detection> = detections.iter().collect();
        by_confidence.sort_by(|a, b| b.confidence.total_cmp(&a.confidence));
        let mut kept: Vec<&Detection> = Vec::with_capacity(by_confidence.len());
        for d in by_confidence {
            let duplicate = kept
                .iter()
                .any(|k| k.class_id == d.class_id && k.bbox.iou(&d.bbox) >= self.params.match_iou);
            if !duplicate {
                kept.push(d);
            }
        }
        kept
    }

    /// The open track a detection belongs to, if any: overlap first, then place.
    fn best_match(
        &self,
        b: &BoxPx,
        place: f64,
        ahead_m: f64,
        clock: f64,
        taken: &[bool],
    ) -> Option<usize> {
        let p = &self.params;
        let mut best: Option<(usize, f32)> = None;
        for (i, t) in self.tracks.iter().enumerate() {
            if taken[i] {
                continue;
            }
            let Some(last) = t.views.last() else {
                continue;
            };
            let iou = last.bbox.iou(b);
            let dh = (clock - t.clock_h).abs();
            let dh = dh.min(12.0 - dh);
            let near =
                (place - t.chainage_m).abs() <= p.match_m + 0.25 * ahead_m && dh <= p.match_clock_h;
            let score = if iou >= p.match_iou {
                1.0 + iou
            } else if near {
                0.5
            } else {
                continue;
            };
            if best.is_none_or(|(_, s)| score > s) {
                best = Some((i, score));
            }
        }
        best.map(|(i, _)| i)
    }

    /// End every open track (the source is exhausted).
    pub fn finish(&mut self) -> Vec<DefectEvent> {
        let tracks = std::mem::take(&mut self.tracks);
        tracks
            .into_iter()
            .filter_map(|t| self.event_of(t))
            .collect()
    }

    fn event_of(&self, t: Track) -> Option<DefectEvent> {
        let p = &self.params;
        if t.views.len() < p.min_views || travel_m(&t.views) < p.min_travel_m {
            return None;
        }
        let mut votes = std::collections::BTreeMap::<usize, f32>::new();
        for v in &t.views {
            *votes.entry(v.class_id).or_default() += v.confidence;
        }
        let (class_id, evidence) = votes
            .iter()
            .max_by(|a, b| a.1.total_cmp(b.1))
            .map(|(c, e)| (*c, *e))?;
        if evidence < p.min_evidence {
            return None;
        }
        let best = *t
            .views
            .iter()
            .filter(|v| v.class_id == class_id)
            .max_by(|a, b| a.confidence.total_cmp(&b.confidence))?;
        // The extent along the pipe, from the view that placed it: its box's radial span.
        let placer = t.views.get(t.placed_by).unwrap_or(&best);
        let (rho, half) = self.radial(&placer.bbox);
        let near = placer.camera_chainage_m + self.ahead_of(rho + half);
        let far = placer.camera_chainage_m + self.ahead_of((rho - half).max(rho * 0.2));
        Some(DefectEvent {
            track: t.id,
            class_id,
            best,
            chainage_m: t.chainage_m,
            start_m: near.min(t.chainage_m),
            finish_m: far.max(t.chainage_m),
            clock_h: self.clock(&best.bbox),
            views: t.views,
        })
    }
}

/// How far the camera moved between a track's first view and its last, m.
fn travel_m(views: &[View]) -> f64 {
    match (views.first(), views.last()) {
        (Some(a), Some(b)) => (b.camera_chainage_m - a.camera_chainage_m).abs(),
        _ => 0.0,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn geometry() -> TrackGeometry {
        TrackGeometry {
            fy_px: 230.0,
            cx_px: 160.0,
            cy_px: 120.0,
            width: 320,
            height: 240,
            radius_m: 0.3,
        }
    }

    /// A defect at `at_m` on the wall at 3 o'clock, seen from a camera at `cam_m`: its box
    /// centre lies f·R/d right of the centre.
    fn seen(at_m: f64, cam_m: f64, class_id: usize) -> Detection {
        let d = at_m - cam_m;
        let x = 160.0 + (230.0 * 0.3 / d) as f32;
        let half = (6.0 / d) as f32;
        Detection {
            class_id,
            confidence: 0.8,
            bbox: BoxPx::from_centre(x, 120.0, 2.0 * half, 2.0 * half),
        }
    }

    #[test]
    fn a_defect_seen_over_many_frames_is_one_event_at_its_chainage() {
        let mut t = DefectTracker::new(geometry(), TrackParams::default());
        let mut events = Vec::new();
        for k in 0..40 {
            let cam = 5.0 + 0.05 * k as f64;
            // Seen from 2.5 m down to 0.4 m ahead.
            let dets: Vec<Detection> = if (7.5 - cam) <= 2.5 && (7.5 - cam) >= 0.4 {
                vec![seen(7.5, cam, 0)]
            } else {
                Vec::new()
            };
            events.extend(t.update(k, k as f64 * 0.1, cam, &dets).finished);
        }
        events.extend(t.finish());
        assert_eq!(events.len(), 1, "{events:?}");
        let e = &events[0];
        assert!((e.chainage_m - 7.5).abs() < 0.05, "{}", e.chainage_m);
        assert!((e.clock_h - 3.0).abs() < 0.1, "{}", e.clock_h);
        assert!(e.views.len() >= 30);
        assert!(e.start_m <= e.chainage_m && e.finish_m >= e.chainage_m);
    }

    #[test]
    fn two_defects_apart_along_the_pipe_are_two_events_and_a_blip_is_none() {
        let mut t = DefectTracker::new(geometry(), TrackParams::default());
        let mut events = Vec::new();
        for k in 0..120 {
            let cam = 1.0 + 0.05 * k as f64;
            let mut dets = Vec::new();
            for (at, class) in [(4.0, 1), (6.5, 3)] {
                let d: f64 = at - cam;
                if (0.4..=2.5).contains(&d) {
                    dets.push(seen(at, cam, class));
                }
            }
            if k == 10 {
                // One frame's false alarm at 9 o'clock.
                dets.push(Detection {
                    class_id: 2,
                    confidence: 0.9,
                    bbox: BoxPx::from_centre(40.0, 120.0, 10.0, 10.0),
                });
            }
            events.extend(t.update(k, 0.0, cam, &dets).finished);
        }
        events.extend(t.finish());
        let got: Vec<(usize, i64)> = events
            .iter()
            .map(|e| (e.class_id, (e.chainage_m * 10.0).round() as i64))
            .collect();
        assert_eq!(got, vec![(1, 40), (3, 65)]);
    }

    #[test]
    fn a_long_defect_seen_as_two_overlapping_boxes_is_one_event() {
        // A crack along the pipe: its near part boxed from the start, its far part boxed
        // beside it (IoU about 0.3, below the detector's NMS) from frame 20, and only that
        // one after frame 25.
        let mut t = DefectTracker::new(geometry(), TrackParams::default());
        let mut events = Vec::new();
        for k in 0..40u64 {
            let cam = 5.0 + 0.05 * k as f64;
            let near = seen(7.5, cam, 1);
            let half = near.bbox.width() / 2.0;
            let (x, y) = near.bbox.centre();
            let far = Detection {
                class_id: 1,
                confidence: 0.7,
                bbox: BoxPx::from_centre(x + half, y, 2.6 * half, 2.6 * half),
            };
            assert!((0.2..0.45).contains(&near.bbox.iou(&far.bbox)));
            let dets = match k {
                0..=19 => vec![near],
                20..=25 => vec![near, far],
                _ => vec![far],
            };
            events.extend(t.update(k, 0.0, cam, &dets).finished);
        }
        events.extend(t.finish());
        assert_eq!(events.len(), 1, "{events:?}");
        // Two defects of one class side by side (no overlap) stay two.
        let mut t = DefectTracker::new(geometry(), TrackParams::default());
        let mut events = Vec::new();
        for k in 0..40u64 {
            let cam = 5.0 + 0.05 * k as f64;
            let right = seen(7.5, cam, 1);
            let mut left = right;
            let (x, y) = right.bbox.centre();
            left.bbox = BoxPx::from_centre(320.0 - x, y, right.bbox.width(), right.bbox.height());
            events.extend(t.update(k, 0.0, cam, &[right, left]).finished);
        }
        events.extend(t.finish());
        assert_eq!(events.len(), 2, "{events:?}");
    }

    /// 40 detection frames 5 cm apart from 5 m on, with the detections `dets(k, camera)`
    /// gives: the events of the default tracker.
    fn drive(mut dets: impl FnMut(u64, f64) -> Vec<Detection>) -> Vec<DefectEvent> {
        let mut t = DefectTracker::new(geometry(), TrackParams::default());
        let mut events = Vec::new();
        for k in 0..40 {
            let cam = 5.0 + 0.05 * k as f64;
            events.extend(t.update(k, 0.0, cam, &dets(k, cam)).finished);
        }
        events.extend(t.finish());
        events
    }

    /// A detection of class 2 at `at_m` with `confidence`.
    fn seen_at(at_m: f64, cam_m: f64, confidence: f32) -> Vec<Detection> {
        let mut d = seen(at_m, cam_m, 2);
        d.confidence = confidence;
        vec![d]
    }

    #[test]
    fn a_confident_look_from_one_distance_is_no_defect() {
        // A joint misread as a deposit in a few consecutive detection frames, only while it
        // is about 2 m ahead: confident, but over 15 cm of travel.
        let events = drive(|k, cam| {
            if (10..14).contains(&k) {
                seen_at(cam + 2.0, cam, 0.9)
            } else {
                Vec::new()
            }
        });
        assert!(events.is_empty(), "{events:?}");
    }

    #[test]
    fn doubtful_views_over_a_long_travel_are_no_defect_either() {
        // Seen over a metre, but each view barely above the detector's threshold and only
        // now and then: less evidence than the default asks for.
        let mut sum = 0.0;
        let events = drive(|k, cam| {
            if k % 6 == 0 && k <= 18 {
                sum += 0.41;
                seen_at(7.5, cam, 0.41)
            } else {
                Vec::new()
            }
        });
        assert!(
            sum < TrackParams::default().min_evidence,
            "the case must sit below the evidence asked: {sum}"
        );
        assert!(events.is_empty(), "{events:?}");
    }

    #[test]
    fn a_class_that_flickers_is_voted() {
        let mut t = DefectTracker::new(geometry(), TrackParams::default());
        let mut events = Vec::new();
        for k in 0..30 {
            let cam = 5.0 + 0.05 * k as f64;
            let class = if k % 4 == 0 { 2 } else { 0 };
            events.extend(t.update(k, 0.0, cam, &[seen(7.0, cam, class)]).finished);
        }
        events.extend(t.finish());
        assert_eq!(events.len(), 1);
        assert_eq!(events[0].class_id, 0);
    }
}
