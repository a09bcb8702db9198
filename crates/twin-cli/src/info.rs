//! `twin info`: what a recording holds, in a few lines a person can read.

use plate_io::recording::RecordingReader;
use plate_model::N_PATCHES;
use std::fmt::Write as _;
use std::path::Path;

/// Describes a recording; fails with the reader's message on one that breaks the spec.
pub fn describe(path: &Path) -> anyhow::Result<String> {
    let r = RecordingReader::open(path)?;
    let m = r.meta();
    let mut s = String::new();
    let _ =
        writeln!(s, "{}: plate-twin recording from `{}`, created {}", path.display(), m.source, m.created);
    let [lx, ly, d] = m.plate_size_m;
    let _ = writeln!(
        s,
        "  plate {:.1} x {:.1} x {:.2} mm, patches {:.1} x {:.1} mm",
        lx * 1e3,
        ly * 1e3,
        d * 1e3,
        m.patch_size_m[0] * 1e3,
        m.patch_size_m[1] * 1e3
    );
    let c = &m.camera;
    let [[c0, r0], [c1, r1]] = c.plate_corners_px;
    let mirror = match (c1 < c0, r1 < r0) {
        (false, false) => "not mirrored",
        (true, false) => "mirrored in x",
        (false, true) => "mirrored in y",
        (true, true) => "mirrored in x and y",
    };
    let _ = writeln!(
        s,
        "  camera {} x {} px, plate corners ({c0}, {r0}) .. ({c1}, {r1}) ({mirror}), noise {}",
        c.width,
        c.height,
        c.noise_std_k.map_or("unknown".into(), |n| format!("{n} K"))
    );
    let times = r.frame_times();
    let n = times.len();
    if n > 0 {
        let span = times[n - 1] - times[0];
        let ids = r.frame_ids();
        let dropped: u64 = ids.windows(2).map(|w| u64::from(w[1].wrapping_sub(w[0]).saturating_sub(1))).sum();
        let flags = r.frame_flags();
        let ffc = flags.windows(2).filter(|w| w[1] & 2 != 0 && w[0] & 2 == 0).count()
            + usize::from(flags[0] & 2 != 0);
        let _ = writeln!(
            s,
            "  frames: {n} over {:.3} .. {:.3} s ({:.2} frames/s), {dropped} dropped by frame_id, {ffc} FFC",
            times[0],
            times[n - 1],
            if span > 0.0 { (n - 1) as f64 / span } else { 0.0 }
        );
        let pix = c.point_pixels();
        let first = r.read_pixel_series_range(&pix, 0..1)?;
        let last = r.read_pixel_series_range(&pix, n - 1..n)?;
        let fmt = |a: &ndarray::Array2<f64>| {
            (0..N_PATCHES).map(|p| format!("{:.2}", a[[0, p]])).collect::<Vec<_>>().join(" ")
        };
        let _ = writeln!(s, "  points at the first frame, deg C: {}", fmt(&first));
        let _ = writeln!(s, "  points at the last frame,  deg C: {}", fmt(&last));
    } else {
        let _ = writeln!(s, "  frames: none");
    }
    let (ct, rows) = r.commands();
    if let (Some(t0), Some(t1)) = (ct.first(), ct.last()) {
        let used = (0..N_PATCHES).filter(|&p| rows.iter().any(|r| r[p] != 0)).count();
        let lo = rows.iter().flatten().min().copied().unwrap_or(0);
        let hi = rows.iter().flatten().max().copied().unwrap_or(0);
        let _ = writeln!(
            s,
            "  commands: {} rows over {t0:.3} .. {t1:.3} s, {used} channels used, range {lo} .. {hi} counts",
            ct.len()
        );
    } else {
        let _ = writeln!(s, "  commands: none (all modules at 0)");
    }
    match r.labels() {
        Some(l) if !l.is_empty() => {
            let _ = writeln!(s, "  labels: {}", l.len());
            for f in l {
                let _ = writeln!(
                    s,
                    "    {:<20} channel {:>2}  {:>9.3} .. {:<9.3} s  magnitude {}",
                    f.kind.as_str(),
                    f.channel,
                    f.t_start_s,
                    f.t_end_s,
                    f.magnitude
                );
            }
        }
        _ => {
            let _ = writeln!(s, "  labels: none");
        }
    }
    if let Some((t, _)) = r.ambient() {
        let _ = writeln!(s, "  ambient: {} samples", t.len());
    }
    if let (Some((nx, ny, k)), Some(ft)) = (r.field_dims(), r.field_times()) {
        let _ = writeln!(
            s,
            "  field: {k} snapshots of {nx} x {ny} cells at {}",
            ft.iter().map(|t| format!("{t:.3}")).collect::<Vec<_>>().join(", ")
        );
    }
    let _ = writeln!(s, "  params: {} attributes (information only)", r.params().len());
    Ok(s)
}
