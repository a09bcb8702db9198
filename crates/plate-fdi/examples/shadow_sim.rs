//! Development aid: runs a scenario through the simulator and feeds every
//! frame and command straight into a detector built on the scenario's own
//! parameters (no files), then prints the alarms next to the labels.
//!
//!     cargo run --release -p plate-fdi --example shadow_sim -- scenarios/faults.toml [nx]

use plate_fdi::{Alarm, Detector, DetectorConfig, ShadowModel};
use plate_model::N_PATCHES;
use plate_sim::camera::Frame;
use plate_sim::{Recorder, RecorderError, Simulation};

struct Feed {
    det: Detector,
    pixels: [(usize, usize); N_PATCHES],
    width: usize,
    alarms: Vec<Alarm>,
    max_ns: u128,
    total_ns: u128,
    n: u64,
}

impl Recorder for Feed {
    fn frame(&mut self, f: &Frame) -> Result<(), RecorderError> {
        let pts: [f64; N_PATCHES] =
            std::array::from_fn(|p| f.pixel_c(self.width, self.pixels[p].0, self.pixels[p].1));
        let t0 = std::time::Instant::now();
        let a = self.det.frame(f.time_s, &pts, f.flags);
        let ns = t0.elapsed().as_nanos();
        self.max_ns = self.max_ns.max(ns);
        self.total_ns += ns;
        self.n += 1;
        for x in &a {
            println!("{}", x.to_json_line());
        }
        self.alarms.extend(a);
        if std::env::var("STATUS").is_ok() && (f.time_s / 10.0).fract() < 0.012 {
            let s = self.det.status();
            let r = self.det.residual_k();
            eprintln!(
                "t {:7.1} {:8} mean|w| {:5.2} cusum {:6.1} noise {:.3} r {:?}",
                f.time_s,
                s.phase,
                s.max_whitened,
                s.max_cusum,
                s.noise_k,
                r.iter().map(|v| (v * 100.0).round() / 100.0).collect::<Vec<_>>()
            );
        }
        Ok(())
    }
    fn command(&mut self, t_s: f64, counts: &[i16; N_PATCHES]) -> Result<(), RecorderError> {
        self.det.command(t_s, counts);
        Ok(())
    }
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let path = args.get(1).ok_or("usage: shadow_sim SCENARIO [nx]")?;
    let nx: usize = args.get(2).map(|s| s.parse()).transpose()?.unwrap_or(24);
    let sc = plate_io::load_scenario(std::path::Path::new(path), &[])?;
    let mut sim = Simulation::new(&sc, None)?;
    let rig = sc.rig();
    let mapping = sc.camera.mapping();
    let t = std::time::Instant::now();
    let shadow = ShadowModel::new(&rig, &mapping, nx, nx)?;
    eprintln!("shadow model: {} modes in {:.2} s", shadow.dim(), t.elapsed().as_secs_f64());
    let pixels = shadow.point_pixels();
    let mut feed = Feed {
        det: Detector::new(shadow, DetectorConfig::default()),
        pixels,
        width: mapping.width as usize,
        alarms: Vec::new(),
        max_ns: 0,
        total_ns: 0,
        n: 0,
    };
    sim.run(&mut feed)?;
    eprintln!(
        "frames {}; per frame mean {:.1} us, max {:.1} ms",
        feed.n,
        feed.total_ns as f64 / feed.n.max(1) as f64 / 1e3,
        feed.max_ns as f64 / 1e6
    );
    for l in sim.labels() {
        eprintln!(
            "label {:?} ch {} {:.1}..{:.1} mag {}",
            l.kind, l.channel, l.t_start_s, l.t_end_s, l.magnitude
        );
    }
    Ok(())
}
