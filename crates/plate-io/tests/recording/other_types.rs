//! A file written by hand with the raw HDF5 API in types other than the
//! writer's (the spec: "readers accept any integer or float type whose values
//! fit, chunked or contiguous, ... Strings are UTF-8, variable or fixed
//! length"). Also used by the error tests to plant bad values.

use hdf5::types::{FixedAscii, FixedUnicode, VarLenAscii};
use ndarray::{Array2, Array3};
use plate_io::recording::counts_to_celsius;
use plate_io::{ParamValue, RecordingReader};
use plate_model::FaultKind;
use std::path::Path;

pub const N: usize = 12;
pub const M: usize = 3;

/// Counts of frame k at (r, c), with a fractional part on odd frames.
pub fn counts(k: usize, r: usize, c: usize) -> f32 {
    29_000.0 + (k * 100 + r * 2 + c) as f32 + if k % 2 == 1 { 0.25 } else { 0.0 }
}

/// What to plant in the hand-written file.
#[derive(Default, Clone)]
pub struct Plant {
    /// Overrides `/actuators/command` (i32).
    pub command: Option<Array2<i32>>,
}

/// Writes a complete recording in non-default types: frames f32 contiguous,
/// time f32, frame_id i64, flags u8, commands i32, width u16, height i8,
/// fixed-length ASCII and UTF-8 and variable-length ASCII strings.
pub fn write_hand_made(path: &Path, plant: &Plant) {
    let f = hdf5::File::create(path).unwrap();
    f.new_attr::<FixedAscii<24>>()
        .create("format")
        .unwrap()
        .write_scalar(&FixedAscii::<24>::from_ascii("plate-twin-recording").unwrap())
        .unwrap();
    f.new_attr::<u8>().create("format_version").unwrap().write_scalar(&1u8).unwrap();
    f.new_attr::<VarLenAscii>()
        .create("source")
        .unwrap()
        .write_scalar(&VarLenAscii::from_ascii("matlab-rig").unwrap())
        .unwrap();
    let created: FixedUnicode<40> = "2026-01-02T03:04:05.5+01:00".parse().unwrap();
    f.new_attr::<FixedUnicode<40>>().create("created").unwrap().write_scalar(&created).unwrap();
    f.new_attr_builder().with_data(&[0.1f32, 0.1, 0.003]).create("plate_size_m").unwrap();
    let centres = Array2::from_shape_fn((16, 2), |(p, i)| {
        if i == 0 { 0.0125 + 0.025 * (p % 4) as f32 } else { 0.0125 + 0.025 * (p / 4) as f32 }
    });
    f.new_attr_builder().with_data(&centres).create("patch_centres_m").unwrap();
    f.new_attr_builder().with_data(&[0.015f64, 0.015]).create("patch_size_m").unwrap();

    let cam = f.create_group("camera").unwrap();
    cam.new_attr::<u16>().create("width").unwrap().write_scalar(&80u16).unwrap();
    cam.new_attr::<i8>().create("height").unwrap().write_scalar(&60i8).unwrap();
    cam.new_attr_builder()
        .with_data(&ndarray::arr2(&[[66i32, 6], [14, 58]]))
        .create("plate_corners_px")
        .unwrap();
    let points = Array2::from_shape_fn((16, 2), |(p, i)| {
        if i == 0 { 59.5 - 13.0 * (p % 4) as f32 } else { 12.5 + 13.0 * (p / 4) as f32 }
    });
    cam.new_attr_builder().with_data(&points).create("points_px").unwrap();
    let frames = Array3::from_shape_fn((N, 60, 80), |(k, r, c)| counts(k, r, c));
    cam.new_dataset_builder().with_data(&frames).create("frames").unwrap();
    let time: Vec<f32> = (0..N).map(|k| k as f32 * 0.125).collect();
    cam.new_dataset_builder().with_data(&time).create("time").unwrap();
    let ids: Vec<i64> = (0..N as i64).map(|k| 4_294_967_290 + k).map(|k| k % (1 << 32)).collect();
    cam.new_dataset_builder().with_data(&ids).create("frame_id").unwrap();
    let flags: Vec<u8> = (0..N).map(|k| if k == 3 { 2 } else { 0 }).collect();
    cam.new_dataset_builder().with_data(&flags).create("flags").unwrap();
    // Not in the spec: ignored.
    cam.new_dataset_builder().with_data(&[1.0f64, 2.0]).create("fpa_temperature_k").unwrap();

    let act = f.create_group("actuators").unwrap();
    let command = plant.command.clone().unwrap_or_else(|| {
        Array2::from_shape_fn((M, 16), |(i, ch)| {
            if ch == i {
                4000
            } else if ch == 15 {
                -4000
            } else {
                0
            }
        })
    });
    act.new_dataset_builder().with_data(&command).create("command").unwrap();
    let ctime: Vec<f32> = (0..command.nrows()).map(|i| if i == 2 { 0.5 } else { i as f32 * 0.5 }).collect();
    act.new_dataset_builder().with_data(&ctime).create("time").unwrap();

    let lab = f.create_group("labels").unwrap();
    let kinds = [
        FixedAscii::<20>::from_ascii("camera_ffc").unwrap(),
        FixedAscii::<20>::from_ascii("peltier_stuck").unwrap(),
    ];
    lab.new_dataset_builder().with_data(&kinds).create("kind").unwrap();
    lab.new_dataset_builder().with_data(&[-1i64, 7]).create("channel").unwrap();
    lab.new_dataset_builder().with_data(&[0.375f32, 0.5]).create("t_start").unwrap();
    lab.new_dataset_builder().with_data(&[0.5f64, f64::INFINITY]).create("t_end").unwrap();
    lab.new_dataset_builder().with_data(&[f32::NAN, 1200.0]).create("magnitude").unwrap();

    let amb = f.create_group("ambient").unwrap();
    amb.new_dataset_builder().with_data(&[0u16, 1]).create("time").unwrap();
    amb.new_dataset_builder().with_data(&[21.5f32, 21.75]).create("temperature_c").unwrap();

    let field = f.create_group("field").unwrap();
    field.new_attr::<u8>().create("nx").unwrap().write_scalar(&3u8).unwrap();
    field.new_attr::<u8>().create("ny").unwrap().write_scalar(&2u8).unwrap();
    let fd = Array3::from_shape_fn((2, 2, 3), |(k, j, i)| (k * 100 + j * 10 + i) as f64);
    field.new_dataset_builder().with_data(&fd).create("temperature_c").unwrap();
    field.new_dataset_builder().with_data(&[0.0f64, 1.0]).create("time").unwrap();

    let params = f.create_group("params").unwrap();
    params.new_attr::<u8>().create("n_layers").unwrap().write_scalar(&3u8).unwrap();
    params.new_attr_builder().with_data(&ndarray::arr2(&[[1i16, 2], [3, 4]])).create("grid").unwrap();
    params
        .new_attr::<FixedAscii<8>>()
        .create("solver")
        .unwrap()
        .write_scalar(&FixedAscii::<8>::from_ascii("cn").unwrap())
        .unwrap();
    params.new_attr::<bool>().create("debug").unwrap().write_scalar(&true).unwrap();

    f.create_group("someone_elses").unwrap().new_dataset_builder().with_data(&[1u8]).create("x").unwrap();
}

#[test]
fn hand_made_file_in_other_types_loads() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("hand.h5");
    write_hand_made(&path, &Plant::default());
    let rec = RecordingReader::open(&path).unwrap();
    let m = rec.meta();
    assert_eq!(m.source, "matlab-rig");
    assert_eq!(m.created, "2026-01-02T03:04:05.5+01:00");
    assert_eq!(m.plate_size_m[2], f64::from(0.003f32));
    assert_eq!((m.camera.width, m.camera.height), (80, 60));
    // Mirrored in x and y this time.
    assert_eq!(m.camera.plate_corners_px, [[66.0, 6.0], [14.0, 58.0]]);
    assert_eq!(m.camera.point_pixels()[0], (59, 12));
    assert_eq!(m.camera.noise_std_k, None);

    assert_eq!(rec.n_frames(), N);
    assert_eq!(rec.frame_times()[3], 0.375);
    assert_eq!(rec.frame_ids()[5], u32::MAX);
    assert_eq!(rec.frame_ids()[6], 0);
    assert_eq!(rec.frame_flags()[3], 2);

    // Integral float counts come back exactly; fractional ones round in
    // read_frames and keep their fraction in read_pixel_series.
    let frames = rec.read_frames(0..N).unwrap();
    assert_eq!(frames[[2, 10, 20]], 29_000 + 200 + 20 + 20);
    assert_eq!(frames[[1, 0, 0]], 29_100);
    let s = rec.read_pixel_series(&[(20, 10), (0, 0)]).unwrap();
    assert_eq!(s[[2, 0]], counts_to_celsius(f64::from(counts(2, 10, 20))));
    assert_eq!(s[[1, 1]], counts_to_celsius(29_100.25));

    let (t, rows) = rec.commands();
    assert_eq!(t, &[0.0, 0.5, 0.5]);
    assert_eq!(rows[0][0], 4000);
    assert_eq!(rows[0][15], -4000);
    // Rows 1 and 2 share t = 0.5 s: the later one holds.
    assert_eq!(rec.command_at(0.7)[2], 4000);
    assert_eq!(rec.command_at(0.7)[1], 0);

    let labels = rec.labels().unwrap();
    assert_eq!(labels[0].kind, FaultKind::CameraFfc);
    assert!(labels[0].magnitude.is_nan());
    assert_eq!(
        (labels[1].kind, labels[1].channel, labels[1].t_end_s),
        (FaultKind::PeltierStuck, 7, f64::INFINITY)
    );

    let (at, av) = rec.ambient().unwrap();
    assert_eq!((at, av), (&[0.0, 1.0][..], &[21.5, 21.75][..]));
    let (_, fv) = rec.field().unwrap().unwrap();
    assert_eq!(fv.shape(), &[2, 2, 3]);
    assert_eq!(fv[[1, 1, 2]], 112.0);

    // Params: u8 scalar -> I64, i16 [2,2] -> flattened F64s, fixed string
    // -> Str; the bool (an HDF5 enum) is skipped.
    let p = rec.params();
    let names: Vec<&str> = p.iter().map(|(n, _)| n.as_str()).collect();
    assert_eq!(names, ["grid", "n_layers", "solver"]);
    assert_eq!(p[0].1, ParamValue::F64s(vec![1.0, 2.0, 3.0, 4.0]));
    assert_eq!(p[1].1, ParamValue::I64(3));
    assert_eq!(p[2].1, ParamValue::Str("cn".into()));
}

#[test]
fn hand_made_float_frames_out_of_range_fail_on_read_naming_the_pixel() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("hand.h5");
    write_hand_made(&path, &Plant::default());
    {
        let f = hdf5::File::open_rw(&path).unwrap();
        let ds = f.dataset("camera/frames").unwrap();
        ds.write_slice(&ndarray::arr3(&[[[f32::NAN]]]), ndarray::s![4..5, 7..8, 9..10]).unwrap();
    }
    let rec = RecordingReader::open(&path).unwrap();
    rec.read_frames(0..4).unwrap();
    let e = rec.read_frames(0..N).unwrap_err().to_string();
    assert!(e.contains("/camera/frames frame 4, pixel (col 9, row 7): found NaN"), "{e}");
    assert!(e.contains("0..=65535"), "{e}");
}
