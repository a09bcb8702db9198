//! Bad files end in one clear sentence naming the file, the object, what was
//! found and what is allowed. One test per kind of damage.

use crate::common::write_simple;
use crate::other_types::{M, Plant, write_hand_made};
use hdf5::types::VarLenUnicode;
use plate_io::{RecordingError, RecordingReader};
use std::path::{Path, PathBuf};

fn simple(dir: &Path, n: usize) -> PathBuf {
    let p = dir.join("rec.h5");
    write_simple(&p, n);
    p
}

fn open_err(path: &Path) -> (RecordingError, String) {
    let e = RecordingReader::open(path).unwrap_err();
    let msg = e.to_string();
    assert!(msg.contains(&path.display().to_string()), "the message names the file: {msg}");
    (e, msg)
}

fn set_root_str(path: &Path, name: &str, value: &str) {
    let f = hdf5::File::open_rw(path).unwrap();
    f.delete_attr(name).unwrap();
    let v: VarLenUnicode = value.parse().unwrap();
    f.new_attr::<VarLenUnicode>().create(name).unwrap().write_scalar(&v).unwrap();
}

#[test]
fn error_not_an_hdf5_file() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("notes.h5");
    std::fs::write(&p, "time,frame\n0.0,1\n".repeat(100)).unwrap();
    let (e, msg) = open_err(&p);
    assert!(matches!(e, RecordingError::NotHdf5 { .. }), "{e:?}");
    assert!(msg.contains("is not an HDF5 file"), "{msg}");
    let (e, msg) = open_err(&dir.path().join("absent.h5"));
    assert!(matches!(e, RecordingError::Io { .. }), "{e:?}");
    assert!(msg.contains("cannot read"), "{msg}");
}

#[test]
fn error_wrong_format_string() {
    let dir = tempfile::tempdir().unwrap();
    let p = simple(dir.path(), 3);
    set_root_str(&p, "format", "plate-twin-recordings");
    let (e, msg) = open_err(&p);
    assert!(matches!(e, RecordingError::WrongFormat { .. }), "{e:?}");
    assert!(
        msg.contains(
            "root attribute `format` is \"plate-twin-recordings\"; allowed: \"plate-twin-recording\""
        ),
        "{msg}"
    );
}

#[test]
fn error_format_version_2_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let p = simple(dir.path(), 3);
    {
        let f = hdf5::File::open_rw(&p).unwrap();
        f.delete_attr("format_version").unwrap();
        f.new_attr::<i32>().create("format_version").unwrap().write_scalar(&2).unwrap();
    }
    let (e, msg) = open_err(&p);
    assert!(matches!(e, RecordingError::UnsupportedVersion { found: 2, .. }), "{e:?}");
    assert!(msg.contains("`format_version` is 2; this reader supports version 1 only"), "{msg}");
}

#[test]
fn error_missing_camera_frames() {
    let dir = tempfile::tempdir().unwrap();
    let p = simple(dir.path(), 3);
    hdf5::File::open_rw(&p).unwrap().unlink("camera/frames").unwrap();
    let (e, msg) = open_err(&p);
    assert!(matches!(e, RecordingError::Missing { .. }), "{e:?}");
    assert!(msg.contains("missing dataset /camera/frames"), "{msg}");
}

#[test]
fn error_missing_required_attribute() {
    let dir = tempfile::tempdir().unwrap();
    let p = simple(dir.path(), 3);
    hdf5::File::open_rw(&p).unwrap().group("camera").unwrap().delete_attr("points_px").unwrap();
    let (_, msg) = open_err(&p);
    assert!(msg.contains("missing attribute `points_px` of group /camera"), "{msg}");
}

#[test]
fn error_command_out_of_range() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("cmd.h5");
    let mut command = ndarray::Array2::<i32>::zeros((M, 16));
    command[[1, 2]] = 5000;
    write_hand_made(&p, &Plant { command: Some(command) });
    let (_, msg) = open_err(&p);
    assert!(
        msg.contains(
            "dataset /actuators/command row 1 (t = 0.5 s), channel 2: found 5000; allowed: an integer PWM command -4000..=4000"
        ),
        "{msg}"
    );
}

#[test]
fn error_truncated_file() {
    let dir = tempfile::tempdir().unwrap();
    let p = simple(dir.path(), 100);
    let bytes = std::fs::read(&p).unwrap();
    let cut = dir.path().join("cut.h5");
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
    let (e, msg) = open_err(&cut);
    assert!(matches!(e, RecordingError::Corrupt { .. }), "{e:?}");
    assert!(msg.contains("is a truncated or corrupt HDF5 file"), "{msg}");
    assert!(msg.contains(&format!("size {} bytes", bytes.len() / 2)), "{msg}");
}

#[test]
fn error_frames_shape_disagrees_with_camera_size() {
    let dir = tempfile::tempdir().unwrap();
    let p = simple(dir.path(), 3);
    {
        let f = hdf5::File::open_rw(&p).unwrap();
        let cam = f.group("camera").unwrap();
        cam.delete_attr("width").unwrap();
        cam.new_attr::<i64>().create("width").unwrap().write_scalar(&81i64).unwrap();
    }
    let (_, msg) = open_err(&p);
    assert!(msg.contains("dataset /camera/frames: found shape [3, 60, 80]"), "{msg}");
    assert!(msg.contains("[N, 60, 81]"), "{msg}");
}

#[test]
fn error_time_length_differs_from_frame_count() {
    let dir = tempfile::tempdir().unwrap();
    let p = simple(dir.path(), 5);
    hdf5::File::open_rw(&p).unwrap().dataset("camera/time").unwrap().resize([4usize].as_slice()).unwrap();
    let (_, msg) = open_err(&p);
    assert!(
        msg.contains("dataset /camera/time: found length 4; allowed: length 5, the length of /camera/frames"),
        "{msg}"
    );
}

#[test]
fn error_frame_time_not_finite() {
    let dir = tempfile::tempdir().unwrap();
    let p = simple(dir.path(), 5);
    let f = hdf5::File::open_rw(&p).unwrap();
    f.dataset("camera/time").unwrap().write_slice(&[f64::NAN], 2..3).unwrap();
    drop(f);
    let (_, msg) = open_err(&p);
    assert!(msg.contains("dataset /camera/time[2]: found NaN; allowed: a finite time (s)"), "{msg}");
}

#[test]
fn error_unknown_label_kind_names_index_and_string() {
    let dir = tempfile::tempdir().unwrap();
    let p = simple(dir.path(), 3);
    {
        let f = hdf5::File::open_rw(&p).unwrap();
        let g = f.create_group("labels").unwrap();
        let kinds: Vec<VarLenUnicode> =
            ["camera_ffc", "peltier_melted"].iter().map(|s| s.parse().unwrap()).collect();
        g.new_dataset_builder().with_data(&kinds).create("kind").unwrap();
        g.new_dataset_builder().with_data(&[-1i32, 2]).create("channel").unwrap();
        for name in ["t_start", "t_end", "magnitude"] {
            g.new_dataset_builder().with_data(&[0.0f64, 1.0]).create(name).unwrap();
        }
    }
    let (e, msg) = open_err(&p);
    assert!(matches!(e, RecordingError::UnknownLabelKind { index: 1, .. }), "{e:?}");
    assert!(
        msg.contains("/labels/kind[1]: unknown event kind `peltier_melted`; allowed: peltier_degraded"),
        "{msg}"
    );
}

#[test]
fn error_command_times_going_backwards() {
    let dir = tempfile::tempdir().unwrap();
    let p = simple(dir.path(), 30);
    hdf5::File::open_rw(&p).unwrap().dataset("actuators/time").unwrap().write_slice(&[5.0f64], 1..2).unwrap();
    let (_, msg) = open_err(&p);
    assert!(msg.contains("dataset /actuators/time[2]") && msg.contains("rows in time order"), "{msg}");
}
