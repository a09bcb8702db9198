//! What the pipeline hands an observer: every frame, whole when the
//! observer asks for it (`Observer::wants_snapshot`) and in brief (a row:
//! points, prediction, image) otherwise, and nothing once it is taken off.

#![allow(clippy::unwrap_used)]

mod common;

use common::*;
use plate_live::{Event, FrameInput, Observed, Observer, Pipeline};
use std::sync::{Arc, Mutex};

/// Wants every `every`-th frame whole; keeps what it is told.
struct Every {
    every: usize,
    asked: usize,
    seen: Arc<Mutex<Vec<Observed>>>,
}

impl Observer for Every {
    fn wants_pixels(&self) -> bool {
        true
    }
    fn observe(&mut self, ev: Observed) {
        self.seen.lock().unwrap().push(ev);
    }
    fn wants_snapshot(&mut self) -> bool {
        self.asked += 1;
        (self.asked - 1).is_multiple_of(self.every)
    }
}

fn frame(k: u32, n_px: usize) -> Event {
    Event::Frame(FrameInput {
        t_s: f64::from(k) * 0.115,
        frame_id: k,
        flags: 0,
        points_c: [25.0 + f64::from(k) * 0.01; 16],
        pixels: Some(vec![29_815 + k as u16; n_px]),
        receive_s: None,
    })
}

#[test]
fn frames_go_whole_when_asked_for_and_as_rows_otherwise() {
    let dir = tempfile::tempdir().unwrap();
    let (s, _) = scenario(dir.path(), 60.0, "");
    let (rig, mapping) = (s.rig(), s.camera.mapping());
    let n_px = (mapping.width * mapping.height) as usize;
    let det = plate_live::build_detector(&rig, &mapping, 16, 16).unwrap();
    let mut pipe = Pipeline::new(det, Box::new(std::io::sink()), None);
    let seen = Arc::new(Mutex::new(Vec::new()));
    pipe.set_observer(Box::new(Every { every: 3, asked: 0, seen: Arc::clone(&seen) }));
    pipe.handle(Event::Command { t_s: 0.0, counts: [0; 16] }).unwrap();
    for k in 0..9 {
        pipe.handle(frame(k, n_px)).unwrap();
    }
    // Taken off: the frames after reach nobody.
    let off = pipe.take_observer();
    assert!(off.is_some());
    pipe.handle(frame(9, n_px)).unwrap();
    let seen = seen.lock().unwrap();
    let frames: Vec<&Observed> =
        seen.iter().filter(|e| matches!(e, Observed::Frame(_) | Observed::Row(_))).collect();
    assert_eq!(frames.len(), 9, "one event per frame while observed");
    for (k, ev) in frames.iter().enumerate() {
        let want_px = 29_815 + k as u16;
        match ev {
            Observed::Frame(f) => {
                assert_eq!(k % 3, 0, "frame {k} came whole");
                assert_eq!(f.frame_id, k as u32);
                assert_eq!(f.pixels.as_deref().map(|p| p[0]), Some(want_px));
            }
            Observed::Row(r) => {
                assert_ne!(k % 3, 0, "frame {k} came as a row");
                assert_eq!((r.t_s, r.frames), (k as f64 * 0.115, k as u64 + 1));
                assert_eq!(r.points_c, [(25.0 + k as f64 * 0.01) as f32; 16]);
                // The prediction is the detector's, as in a whole snapshot.
                assert!(r.predicted_c.iter().all(|p| p.is_finite()), "{:?}", r.predicted_c);
                assert_eq!(r.pixels.as_ref().map(|p| (p.len(), p[0])), Some((n_px, want_px)));
            }
            _ => unreachable!(),
        }
    }
    assert_eq!(pipe.frame_times().count(), 10);
    assert_eq!(pipe.take_frame_times().count(), 10);
    assert_eq!(pipe.frame_times().count(), 0, "taken: none left");
}
