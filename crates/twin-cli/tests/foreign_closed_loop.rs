//! The twin's closed loop against one recorded by independent code: the
//! first 500 s of ../shared/samples/foreign-rig3-faults.h5 (rig 3, a 120 x
//! 120 TR-BDF2 plate, the paper's PI gains read in PWM counts, the labelled
//! camera bias and FFC steps) rerun by `twin run` on rig 3's true parameters
//! (validation/control/foreign-rig3/rig3-pi-recorded.toml, here on a 40 x
//! 40 Crank-Nicolson grid: the study's 120 x 120 BDF2 run gives the same
//! figures to 2 mK, validation/control/foreign-rig3/README.md). The truth
//! of the control study on rig 3 stands on this.

use std::path::Path;

use assert_cmd::Command;
use plate_io::RecordingReader;
use plate_model::N_PATCHES;
use plate_test_kit::root;

const SCENARIO: &str = "validation/control/foreign-rig3/rig3-pi-recorded.toml";
const BIN_S: f64 = 2.0;
const UNTIL_S: f64 = 500.0;

fn run_twin(out: &Path, extra: &[&str]) {
    let mut c = Command::cargo_bin("twin").expect("binary");
    c.current_dir(root())
        .args(["run", SCENARIO, "--grid", "40x40", "--set", "solver.method=crank_nicolson"])
        .args(["--set", "solver.dt_s=0.2"])
        .args(extra)
        .arg("-o")
        .arg(out)
        .assert()
        .success();
}

/// 2 s means of the points (deg C) and of the commands held between rows
/// (counts, sampled every 0.05 s), per bin over 0..UNTIL_S.
fn binned(path: &Path) -> (Vec<[f64; N_PATCHES]>, Vec<[f64; N_PATCHES]>) {
    let r = RecordingReader::open(path).expect("opens");
    let pts = r.read_pixel_series(&r.meta().camera.point_pixels()).expect("points");
    let n_bins = (UNTIL_S / BIN_S) as usize;
    let mut sums = vec![([0.0; N_PATCHES], 0usize); n_bins];
    for (k, &t) in r.frame_times().iter().enumerate() {
        let b = (t / BIN_S) as usize;
        if b < n_bins {
            (0..N_PATCHES).for_each(|p| sums[b].0[p] += pts[[k, p]]);
            sums[b].1 += 1;
        }
    }
    let points = sums.iter().map(|(s, n)| s.map(|v| v / (*n).max(1) as f64)).collect();
    let (times, rows) = r.commands();
    let held =
        |t: f64| times.partition_point(|&ti| ti <= t).checked_sub(1).map_or([0; N_PATCHES], |i| rows[i]);
    let commands = (0..n_bins)
        .map(|b| {
            let samples: Vec<[i16; N_PATCHES]> =
                (0..40).map(|i| held(b as f64 * BIN_S + i as f64 * 0.05)).collect();
            std::array::from_fn(|p| {
                samples.iter().map(|s| f64::from(s[p])).sum::<f64>() / samples.len() as f64
            })
        })
        .collect();
    (points, commands)
}

/// RMS over the bins from 60 s (the step) to the end and the 16 channels.
fn rms_after_step(a: &[[f64; N_PATCHES]], b: &[[f64; N_PATCHES]]) -> f64 {
    let first = (60.0 / BIN_S) as usize;
    let d: Vec<f64> = a[first..]
        .iter()
        .zip(&b[first..])
        .flat_map(|(x, y)| (0..N_PATCHES).map(move |p| x[p] - y[p]))
        .collect();
    (d.iter().map(|v| v * v).sum::<f64>() / d.len() as f64).sqrt()
}

#[test]
fn the_twin_reruns_rig_3s_recorded_closed_loop_within_the_camera_noise() {
    let dir = tempfile::tempdir().expect("tempdir");
    let recorded = binned(&root().join("../shared/samples/foreign-rig3-faults.h5"));

    let twin = dir.path().join("twin.h5");
    run_twin(&twin, &[]);
    let (points, commands) = binned(&twin);
    let points_rms = rms_after_step(&recorded.0, &points);
    let commands_rms = rms_after_step(&recorded.1, &commands);
    // Two independent 0.05 K noises averaged over ~17 frames differ by
    // ~0.018 K rms; measured 0.019 K and 6.0 counts (the noise times Kp ~84
    // counts per K, averaged); the % duty reading below, 3.1 K.
    eprintln!("points {points_rms:.4} K, commands {commands_rms:.2} counts rms");
    assert!(points_rms < 0.035, "points differ by {points_rms:.4} K rms after the step (2 s means)");
    assert!(commands_rms < 20.0, "commands differ by {commands_rms:.1} counts rms after the step");

    // The same loop with the gains read in % duty (validation/paper/
    // paper-pi.toml, 40 times stiffer) is another loop: the comparison sees it.
    let stiff = dir.path().join("stiff.h5");
    run_twin(
        &stiff,
        &["--set", "controller.kp_percent_per_k=83.33", "--set", "controller.ki_percent_per_k_s=1.5"],
    );
    let (points, _) = binned(&stiff);
    let stiff_rms = rms_after_step(&recorded.0, &points);
    eprintln!("stiff {stiff_rms:.3} K");
    assert!(stiff_rms > 1.0, "the % duty reading is {stiff_rms:.3} K rms from the recording");
}
