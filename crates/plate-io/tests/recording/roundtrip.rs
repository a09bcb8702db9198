//! Everything the writer writes comes back through the reader, and lands on
//! disk in the types and layouts the spec lists.

use crate::common::{H, W, frame, pixel, sample_meta};
use hdf5::types::{IntSize, TypeDescriptor};
use plate_io::recording::{FLAG_FFC_IN_PROGRESS, FLAG_TELEMETRY_VALID, counts_to_celsius};
use plate_io::{ParamValue, RecordingReader, RecordingWriter};
use plate_model::{Fault, FaultKind};

const N: usize = 30;

fn labels() -> Vec<Fault> {
    vec![
        Fault { kind: FaultKind::PeltierDegraded, channel: 3, t_start_s: 1.0, t_end_s: 2.5, magnitude: 0.5 },
        Fault {
            kind: FaultKind::PeltierOpen,
            channel: 15,
            t_start_s: 2.0,
            t_end_s: f64::INFINITY,
            magnitude: f64::NAN,
        },
        Fault { kind: FaultKind::CameraFfc, channel: -1, t_start_s: 0.5, t_end_s: 0.9, magnitude: -0.1 },
    ]
}

fn command(t: usize) -> [i16; 16] {
    std::array::from_fn(|ch| ((ch as i16 - 8) * 500 + t as i16).clamp(-4000, 4000))
}

/// Writes one of everything into `path`.
fn write_everything(path: &std::path::Path) {
    let meta = sample_meta();
    let mut w = RecordingWriter::create(path, &meta).unwrap();
    w.enable_field(5, 4).unwrap();
    for k in 0..N {
        let t = k as f64 / 9.0;
        let flags = if k == 7 { FLAG_FFC_IN_PROGRESS | FLAG_TELEMETRY_VALID } else { FLAG_TELEMETRY_VALID };
        // Ids wrap at 2^32 halfway through.
        w.push_frame(t, (u32::MAX - 14).wrapping_add(k as u32), flags, &frame(k)).unwrap();
        if k % 10 == 0 {
            let field: Vec<f32> = (0..20).map(|i| 20.0 + i as f32 * 0.5 + k as f32).collect();
            w.push_field(t, &field).unwrap();
            w.push_ambient(t, 22.5 + k as f64 * 0.01).unwrap();
        }
    }
    w.push_command(0.0, &command(0)).unwrap();
    w.push_command(1.0, &command(1)).unwrap();
    // Two rows with the same time: the later holds.
    w.push_command(2.0, &command(2)).unwrap();
    w.push_command(2.0, &command(3)).unwrap();
    w.write_extra_f64("/twin/residual", "point_c", &[1.0, 2.0, 3.0, 4.0, 5.0, 6.0], &[3, 2]).unwrap();
    w.write_labels(&labels()).unwrap();
    w.finish().unwrap();
}

#[test]
fn roundtrip_every_written_item_reads_back() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("all.h5");
    write_everything(&path);
    let rec = RecordingReader::open(&path).unwrap();

    let mut meta = sample_meta();
    let got = rec.meta();
    assert_eq!(got.source, meta.source);
    assert_eq!(got.created, meta.created);
    assert_eq!(got.plate_size_m, meta.plate_size_m);
    assert_eq!(got.patch_centres_m, meta.patch_centres_m);
    assert_eq!(got.patch_size_m, meta.patch_size_m);
    assert_eq!(got.camera, meta.camera);
    // Params come back sorted by name.
    meta.params.sort_by(|a, b| a.0.cmp(&b.0));
    assert_eq!(got.params, meta.params);
    let sink = rec.params().iter().find(|(n, _)| n == "sink_model").map(|(_, v)| v.clone());
    assert_eq!(sink, Some(ParamValue::Str("lumped µ-sink".into())), "UTF-8 survives");

    assert_eq!(rec.n_frames(), N);
    let frames = rec.read_frames(0..N).unwrap();
    assert_eq!(frames.shape(), &[N, H, W]);
    for k in [0, 7, 8, 29] {
        for (r, c) in [(0, 0), (59, 79), (12, 40)] {
            assert_eq!(frames[[k, r, c]], pixel(k, r, c), "frame {k} ({r}, {c})");
        }
    }
    assert_eq!(rec.read_frames(8..9).unwrap(), frames.slice(ndarray::s![8..9, .., ..]));
    let times: Vec<f64> = (0..N).map(|k| k as f64 / 9.0).collect();
    assert_eq!(rec.frame_times(), times.as_slice());
    assert_eq!(rec.frame_ids()[14], u32::MAX);
    assert_eq!(rec.frame_ids()[15], 0);
    assert_eq!(rec.frame_flags()[7], FLAG_FFC_IN_PROGRESS | FLAG_TELEMETRY_VALID);
    assert_eq!(rec.frame_flags()[6], FLAG_TELEMETRY_VALID);

    let pts = [(0usize, 0usize), (79, 59), (20, 51)];
    let series = rec.read_pixel_series(&pts).unwrap();
    assert_eq!(series.shape(), &[N, 3]);
    for k in 0..N {
        for (j, &(c, r)) in pts.iter().enumerate() {
            assert_eq!(series[[k, j]], counts_to_celsius(f64::from(pixel(k, r, c))));
        }
    }

    let (ct, rows) = rec.commands();
    assert_eq!(ct, &[0.0, 1.0, 2.0, 2.0]);
    assert_eq!(rows, &[command(0), command(1), command(2), command(3)]);
    assert_eq!(rec.command_at(-0.1), [0; 16]);
    assert_eq!(rec.command_at(1.5), command(1));
    assert_eq!(rec.command_at(2.0), command(3));

    let got_labels = rec.labels().unwrap();
    assert_eq!(got_labels.len(), 3);
    for (a, b) in got_labels.iter().zip(labels()) {
        assert_eq!((a.kind, a.channel, a.t_start_s, a.t_end_s), (b.kind, b.channel, b.t_start_s, b.t_end_s));
        assert!(a.magnitude == b.magnitude || (a.magnitude.is_nan() && b.magnitude.is_nan()));
    }

    let (at, av) = rec.ambient().unwrap();
    assert_eq!(at, &[0.0, 10.0 / 9.0, 20.0 / 9.0]);
    assert_eq!(av, &[22.5, 22.6, 22.7]);

    assert_eq!(rec.field_dims(), Some((5, 4, 3)));
    let (ft, fv) = rec.field().unwrap().unwrap();
    assert_eq!(ft, vec![0.0, 10.0 / 9.0, 20.0 / 9.0]);
    assert_eq!(fv.shape(), &[3, 4, 5]);
    // Row j, column i is element j * nx + i of the pushed snapshot.
    assert_eq!(fv[[1, 2, 3]], 20.0 + 13.0 * 0.5 + 10.0);
}

#[test]
fn roundtrip_on_disk_types_are_those_of_the_spec() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("types.h5");
    write_everything(&path);
    let f = hdf5::File::open(&path).unwrap();
    let desc = |c: &hdf5::Container| c.dtype().unwrap().to_descriptor().unwrap();
    for name in ["format", "source", "created"] {
        assert_eq!(desc(&f.attr(name).unwrap()), TypeDescriptor::VarLenUnicode, "{name}");
    }
    assert_eq!(desc(&f.attr("format_version").unwrap()), TypeDescriptor::Integer(IntSize::U8));
    assert_eq!(f.attr("patch_centres_m").unwrap().shape(), vec![16, 2]);
    let frames = f.dataset("camera/frames").unwrap();
    assert_eq!(desc(&frames), TypeDescriptor::Unsigned(IntSize::U2));
    assert_eq!(frames.chunk(), Some(vec![1, H, W]), "one frame per chunk");
    assert!(frames.is_resizable());
    assert_eq!(desc(&f.dataset("camera/time").unwrap()), TypeDescriptor::Float(hdf5::types::FloatSize::U8));
    assert_eq!(desc(&f.dataset("camera/frame_id").unwrap()), TypeDescriptor::Unsigned(IntSize::U4));
    assert_eq!(desc(&f.dataset("camera/flags").unwrap()), TypeDescriptor::Unsigned(IntSize::U2));
    assert_eq!(desc(&f.dataset("actuators/command").unwrap()), TypeDescriptor::Integer(IntSize::U2));
    assert_eq!(desc(&f.dataset("labels/kind").unwrap()), TypeDescriptor::VarLenUnicode);
    assert_eq!(desc(&f.dataset("labels/channel").unwrap()), TypeDescriptor::Integer(IntSize::U4));
    assert_eq!(
        desc(&f.dataset("field/temperature_c").unwrap()),
        TypeDescriptor::Float(hdf5::types::FloatSize::U4)
    );
    let extra = f.dataset("twin/residual/point_c").unwrap();
    assert_eq!(extra.shape(), vec![3, 2]);
    assert_eq!(extra.read_raw::<f64>().unwrap(), vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0]);
}

#[test]
fn roundtrip_writer_refuses_bad_input_with_clear_messages() {
    let dir = tempfile::tempdir().unwrap();
    let mut w = RecordingWriter::create(dir.path().join("bad.h5"), &sample_meta()).unwrap();
    let e = w.push_frame(0.0, 0, 0, &[0u16; 10]).unwrap_err().to_string();
    assert!(e.contains("frame has 10 pixels") && e.contains("80 x 60 = 4800"), "{e}");
    let mut u = [0i16; 16];
    u[4] = 4001;
    let e = w.push_command(0.0, &u).unwrap_err().to_string();
    assert!(e.contains("command 4001 on channel 4") && e.contains("-4000..=4000"), "{e}");
    w.push_command(2.0, &[0; 16]).unwrap();
    let e = w.push_command(1.0, &[0; 16]).unwrap_err().to_string();
    assert!(e.contains("before the previous command's 2 s"), "{e}");
    let e = w.push_field(0.0, &[0.0]).unwrap_err().to_string();
    assert!(e.contains("before enable_field"), "{e}");
    let bad =
        Fault { kind: FaultKind::PeltierStuck, channel: -1, t_start_s: 0.0, t_end_s: 1.0, magnitude: 100.0 };
    let e = w.write_labels(&[bad]).unwrap_err().to_string();
    assert!(e.contains("/labels/channel[0]") && e.contains("0..15"), "{e}");
    let e = w.write_extra_f64("/camera", "x", &[1.0], &[1]).unwrap_err().to_string();
    assert!(e.contains("belongs to the recording format"), "{e}");
    w.finish().unwrap();

    let mut meta = sample_meta();
    meta.camera.points_px[5] = [80.0, 10.0];
    let e = RecordingWriter::create(dir.path().join("bad2.h5"), &meta).unwrap_err().to_string();
    assert!(e.contains("points_px") && e.contains("point 5") && e.contains("0 <= col < 80"), "{e}");
    let mut meta = sample_meta();
    meta.created = "yesterday".into();
    let e = RecordingWriter::create(dir.path().join("bad3.h5"), &meta).unwrap_err().to_string();
    assert!(e.contains("RFC 3339"), "{e}");
}

#[test]
fn roundtrip_dropping_the_writer_keeps_pending_rows() {
    // Drop without finish: the best-effort close writes the pending batch.
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("dropped.h5");
    {
        let mut w = RecordingWriter::create(&path, &sample_meta()).unwrap();
        for k in 0..3 {
            w.push_frame(k as f64, k as u32, 0, &frame(k)).unwrap();
        }
    }
    let rec = RecordingReader::open(&path).unwrap();
    assert_eq!(rec.n_frames(), 3);
    assert_eq!(rec.read_frames(2..3).unwrap()[[0, 5, 5]], pixel(2, 5, 5));
}

#[test]
fn roundtrip_empty_recording_and_empty_labels() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("empty.h5");
    let mut w = RecordingWriter::create(&path, &sample_meta()).unwrap();
    w.write_labels(&[]).unwrap();
    w.finish().unwrap();
    let rec = RecordingReader::open(&path).unwrap();
    assert_eq!(rec.n_frames(), 0);
    assert_eq!(rec.read_frames(0..0).unwrap().shape(), &[0, H, W]);
    assert_eq!(rec.read_pixel_series(&[(1, 1)]).unwrap().shape(), &[0, 1]);
    assert!(rec.command_schedule().is_empty());
    assert_eq!(rec.labels(), Some(&[][..]));
    let e = rec.read_frames(0..1).unwrap_err().to_string();
    assert!(e.contains("frame range 0..1 is outside 0..0"), "{e}");
}

/// A streamed extra table (the live runner's `/twin`) grows with every row,
/// survives flushes, comes back through `read_extra_f64` with its shape,
/// and refuses rows of the wrong widths and the spec's groups.
#[test]
fn extra_tables_stream_and_read_back() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("twin.h5");
    let mut w = RecordingWriter::create(&path, &sample_meta()).unwrap();
    let h = w.create_extra_table("/twin", &[("predicted_c", 16), ("residual_k", 2)]).unwrap();
    for k in 0..700 {
        let pred = [k as f64; 16];
        let res = [k as f64 * 0.5, -1.0];
        w.push_extra_row(h, k as f64 * 0.1, &[&pred, &res]).unwrap();
        if k % 100 == 0 {
            w.flush().unwrap();
        }
    }
    let e = w.push_extra_row(h, 70.0, &[&[0.0; 16]]).unwrap_err().to_string();
    assert!(e.contains("widths [16]") && e.contains("[16, 2]"), "{e}");
    let e = w.create_extra_table("/labels", &[("x", 1)]).unwrap_err().to_string();
    assert!(e.contains("belongs to the recording format"), "{e}");
    w.finish().unwrap();
    let r = RecordingReader::open(&path).unwrap();
    let (t, shape) = r.read_extra_f64("/twin", "time").unwrap().unwrap();
    assert_eq!(shape, vec![700]);
    assert!((t[699] - 69.9).abs() < 1e-12);
    let (res, shape) = r.read_extra_f64("/twin", "residual_k").unwrap().unwrap();
    assert_eq!(shape, vec![700, 2]);
    assert_eq!((res[2 * 699], res[2 * 699 + 1]), (349.5, -1.0));
}

/// Frames written in several full batches, a flush in the middle of a
/// batch and a partial batch at the end all come back in order, one frame
/// per chunk, whatever the batch size.
#[test]
fn frames_across_batch_and_flush_boundaries_read_back() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("batches.h5");
    let n = 2 * 64 + 37;
    let mut w = RecordingWriter::create(&path, &sample_meta()).unwrap();
    for k in 0..n {
        w.push_frame(k as f64 / 8.7, k as u32, 0, &frame(k)).unwrap();
        if k == 90 {
            w.flush().unwrap();
        }
    }
    w.finish().unwrap();
    let rec = RecordingReader::open(&path).unwrap();
    assert_eq!(rec.n_frames(), n);
    let frames = rec.read_frames(0..n).unwrap();
    for k in 0..n {
        assert_eq!(rec.frame_ids()[k], k as u32);
        assert_eq!(rec.frame_times()[k], k as f64 / 8.7);
        for (r, c) in [(0, 0), (H / 2, W / 3), (H - 1, W - 1)] {
            assert_eq!(frames[[k, r, c]], pixel(k, r, c), "frame {k} ({r}, {c})");
        }
    }
    let file = hdf5::File::open(&path).unwrap();
    assert_eq!(file.dataset("camera/frames").unwrap().chunk(), Some(vec![1, H, W]));
}
