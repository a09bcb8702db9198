//! Reading a recording we did not write: shared/samples/foreign-rig-sample.h5,
//! written by an independent h5py program. Each test checks one statement
//! of shared/samples/README.md through the reader's API.

use plate_io::recording::{FLAG_FFC_IN_PROGRESS, is_rfc3339};
use plate_io::{RecordingReader, RecordingWriter};
use plate_model::FaultKind;
use std::path::PathBuf;

fn sample_path() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../../shared/samples/foreign-rig-sample.h5")
}

fn open() -> RecordingReader {
    let p = sample_path();
    assert!(p.exists(), "the foreign sample is missing at {}", p.display());
    RecordingReader::open(&p).unwrap()
}

#[test]
fn foreign_meta_is_read_with_mirrored_corners() {
    let rec = open();
    let m = rec.meta();
    assert_eq!(m.source, "holdout-truth");
    assert!(is_rfc3339(&m.created), "{}", m.created);
    assert_eq!(m.plate_size_m, [0.1, 0.1, 0.003]);
    assert_eq!(m.patch_size_m, [0.015, 0.015]);
    assert_eq!(m.patch_centres_m[0], [0.0125, 0.0125]);
    assert_eq!(m.patch_centres_m[15], [0.0875, 0.0875]);
    assert_eq!((m.camera.width, m.camera.height), (80, 60));
    // Mirrored in y: the plate's origin is at the bottom of the image.
    assert_eq!(m.camera.plate_corners_px, [[14.0, 58.0], [66.0, 6.0]]);
    assert_eq!(m.camera.noise_std_k, Some(0.05));
    // /params holds the producer's own names; read, never used as input.
    let names: Vec<&str> = rec.params().iter().map(|(n, _)| n.as_str()).collect();
    assert!(names.contains(&"actuator_model") && names.contains(&"sink_dynamic"), "{names:?}");
    assert!(rec.ambient().is_none());
    assert!(rec.field_dims().is_none());
}

#[test]
fn foreign_half_pixel_points_follow_the_floor_rule() {
    let rec = open();
    let cam = &rec.meta().camera;
    // Point 0 sits at (20.5, 51.5): floor() puts it in pixel (20, 51).
    assert_eq!(cam.points_px[0], [20.5, 51.5]);
    let px = cam.point_pixels();
    assert_eq!(px[0], (20, 51));
    assert_eq!(px[3].1, 51);
    assert_eq!(px[12], (20, 12));
    // Point 15 is stored as 59.49999999999999 (float noise around 59.5): still pixel 59.
    assert_eq!(px[15], (59, 12));
    // Patch order: columns grow with patch col, rows shrink with patch row (mirrored).
    for p in 0..16 {
        assert!(p % 4 == 0 || px[p].0 > px[p - 1].0);
        assert!(p < 4 || px[p].1 < px[p - 4].1);
    }
}

#[test]
fn foreign_frames_are_deflated_and_read_in_blocks() {
    let f = hdf5::File::open(sample_path()).unwrap();
    let ds = f.dataset("camera/frames").unwrap();
    assert!(
        ds.filters().iter().any(|x| matches!(x, hdf5::filters::Filter::Deflate(_))),
        "{:?}",
        ds.filters()
    );
    assert_eq!(ds.chunk(), Some(vec![1, 60, 80]));
    let rec = open();
    assert_eq!(rec.n_frames(), 954);
    let all = rec.read_frames(0..954).unwrap();
    let block = rec.read_frames(500..510).unwrap();
    assert_eq!(block, all.slice(ndarray::s![500..510, .., ..]));
    // Plausible room-temperature counts everywhere.
    let (lo, hi) = all.iter().fold((u16::MAX, 0), |(lo, hi), &v| (lo.min(v), hi.max(v)));
    assert!(lo > 29_000 && hi < 31_000, "{lo}..{hi}");
}

#[test]
fn foreign_frame_id_wraps_at_2_pow_32() {
    let rec = open();
    let ids = rec.frame_ids();
    assert_eq!(ids[0], 4_294_967_000);
    let wraps: Vec<usize> = (1..ids.len()).filter(|&i| ids[i] < ids[i - 1]).collect();
    assert_eq!(wraps.len(), 1);
    assert!(ids[wraps[0] - 1] >= u32::MAX - 1 && ids[wraps[0]] <= 1);
    // Consecutive modulo 2^32, except three dropped frames (not in the
    // README), where the time step doubles too.
    let t = rec.frame_times();
    let steps: Vec<(usize, u32)> =
        (1..ids.len()).map(|i| (i, ids[i].wrapping_sub(ids[i - 1]))).filter(|&(_, d)| d != 1).collect();
    assert_eq!(steps, vec![(41, 2), (490, 2), (731, 2)]);
    for (i, _) in steps {
        assert!(t[i] - t[i - 1] > 0.2, "gap at {i}: {}", t[i] - t[i - 1]);
    }
}

#[test]
fn foreign_commands_hold_each_module_at_4000_for_4_s_1_s_apart() {
    let rec = open();
    let s = rec.command_schedule();
    assert_eq!(s.at(-1.0), [0; 16], "before the first row all commands are 0");
    let mut on_intervals = Vec::new();
    for k in 0..16 {
        // Find when module k is on by walking the schedule's change points.
        let mut t = -1.0;
        let mut on: Option<(f64, f64)> = None;
        while let Some(next) = s.next_change_after(t) {
            let was = s.at(t)[k] != 0;
            let now = s.at(next)[k] != 0;
            if !was && now {
                on = Some((next, f64::NAN));
            } else if was && !now {
                on = on.map(|(a, _)| (a, next));
            }
            t = next;
        }
        let (a, b) = on.unwrap();
        let mut expect = [0i16; 16];
        expect[k] = 4000;
        assert_eq!(s.at(a), expect, "module {k} alone at +4000 from {a} s");
        assert_eq!(s.at(0.5 * (a + b)), expect);
        assert_eq!(s.at(b), [0; 16]);
        on_intervals.push((a, b));
    }
    for (k, &(a, b)) in on_intervals.iter().enumerate() {
        assert!((b - a - 4.0).abs() < 1e-9, "module {k} on for {} s", b - a);
        if k > 0 {
            assert!((a - on_intervals[k - 1].1 - 1.0).abs() < 1e-9, "gap before module {k}");
        }
    }
}

#[test]
fn foreign_heated_module_warms_its_own_point_most() {
    // Physics check of the pixel mapping: while module k heats, the largest
    // rise among the 16 measured points is at point k (mean of the last 1 s
    // of heating minus the mean of the 1 s before; the rises are 0.2-0.6 K
    // against 0.05 K noise, averaged over ~9 frames).
    let rec = open();
    let series = rec.read_pixel_series(&rec.meta().camera.point_pixels()).unwrap();
    let t = rec.frame_times();
    let mean_over = |a: f64, b: f64, j: usize| -> f64 {
        let idx: Vec<usize> = (0..t.len()).filter(|&i| t[i] >= a && t[i] < b).collect();
        idx.iter().map(|&i| series[[i, j]]).sum::<f64>() / idx.len() as f64
    };
    for k in 0..16 {
        let t_on = 5.0 + 5.0 * k as f64;
        let rise: Vec<f64> =
            (0..16).map(|j| mean_over(t_on + 3.0, t_on + 4.0, j) - mean_over(t_on - 1.0, t_on, j)).collect();
        let best = (0..16).max_by(|&a, &b| rise[a].total_cmp(&rise[b])).unwrap();
        assert_eq!(best, k, "module {k}: rises {rise:?}");
        assert!(rise[k] > 0.15, "module {k} rose {} K", rise[k]);
    }
}

#[test]
fn foreign_labels_one_ffc_and_one_degraded_module() {
    let rec = open();
    let labels = rec.labels().unwrap();
    assert_eq!(labels.len(), 2);
    let deg: Vec<_> = labels.iter().filter(|f| f.kind == FaultKind::PeltierDegraded).collect();
    assert_eq!(deg.len(), 1);
    assert_eq!((deg[0].channel, deg[0].t_start_s, deg[0].t_end_s, deg[0].magnitude), (3, 30.0, 70.0, 0.5));
    let ffc: Vec<_> = labels.iter().filter(|f| f.kind == FaultKind::CameraFfc).collect();
    assert_eq!(ffc.len(), 1);
    assert_eq!(ffc[0].channel, -1);
    // The FFC label spans the frozen frames: flag bit 1 exactly inside it,
    // and those frames repeat the last image before the shutter closed.
    let t = rec.frame_times();
    let frozen: Vec<usize> =
        (0..t.len()).filter(|&i| rec.frame_flags()[i] & FLAG_FFC_IN_PROGRESS != 0).collect();
    assert_eq!(frozen, (897..=901).collect::<Vec<_>>());
    for i in 0..t.len() {
        assert_eq!(ffc[0].active_at(t[i]), frozen.contains(&i), "frame {i} at {} s", t[i]);
    }
    let frames = rec.read_frames(896..903).unwrap();
    let last_before = frames.index_axis(ndarray::Axis(0), 0);
    for k in 1..=5 {
        assert_eq!(frames.index_axis(ndarray::Axis(0), k), last_before, "frame {}", 896 + k);
    }
    assert_ne!(frames.index_axis(ndarray::Axis(0), 6), last_before);
}

#[test]
fn foreign_producer_extras_are_ignored_and_not_copied() {
    let f = hdf5::File::open(sample_path()).unwrap();
    assert!(f.link_exists("producer_extras"));
    // Copying through our reader and writer keeps what the spec names and
    // drops the producer's own group.
    let rec = open();
    let dir = tempfile::tempdir().unwrap();
    let copy = dir.path().join("copy.h5");
    let mut w = RecordingWriter::create(&copy, rec.meta()).unwrap();
    let frames = rec.read_frames(0..rec.n_frames()).unwrap();
    for i in 0..rec.n_frames() {
        let px: Vec<u16> = frames.index_axis(ndarray::Axis(0), i).iter().copied().collect();
        w.push_frame(rec.frame_times()[i], rec.frame_ids()[i], rec.frame_flags()[i], &px).unwrap();
    }
    let (times, rows) = rec.commands();
    for (t, u) in times.iter().zip(rows) {
        w.push_command(*t, u).unwrap();
    }
    w.write_labels(rec.labels().unwrap()).unwrap();
    w.finish().unwrap();
    let back = RecordingReader::open(&copy).unwrap();
    assert_eq!(back.meta(), rec.meta());
    assert_eq!(back.read_frames(0..954).unwrap(), frames);
    assert_eq!(back.frame_ids(), rec.frame_ids());
    assert_eq!(back.labels(), rec.labels());
    assert!(!hdf5::File::open(&copy).unwrap().link_exists("producer_extras"));
}
