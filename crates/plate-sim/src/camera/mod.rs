//! The simulated camera: frame times, noise, quantization, flat-field
//! corrections (FFC), bias and dropout faults. Every random draw comes from
//! the run's seed, so the same seed gives the same frames.

mod ffc;
mod noise;

use ffc::FfcSchedule;
use noise::{FrameNoise, PixelNoise};
use plate_model::frame_flags as flags;
use plate_model::{CameraParams, Fault, FaultKind, Grid, KELVIN_OFFSET, PixelFootprints, PlateGeometry};
use rand::{Rng, RngCore, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal, StandardNormal};

/// `x.round()` (half away from zero), bit for bit, in a few SSE2 float
/// operations: `f64::round` is a libm call on baseline x86-64 (no SSE4.1),
/// and two of them per pixel were a sixth of a reduced run's time.
#[inline]
fn round_half_away(x: f64) -> f64 {
    const TWO_52: f64 = 4_503_599_627_370_496.0;
    let a = x.abs();
    // From 2^52 on every f64 is an integer (NaN and inf fall back too).
    if a < TWO_52 {
        // Nearest integer, ties to even (the FPU's rounding of the sum).
        let even = (a + TWO_52) - TWO_52;
        // A tie rounded down to even goes up instead; r - a is exact.
        let r = even + f64::from(u8::from(even - a == -0.5));
        // The sign as round's: round(-0.3) is -0.0.
        r.copysign(x)
    } else {
        x.round()
    }
}

/// A pixel's counts from its noise-free value, the offset and the noise
/// (K), quantized by `q` K when `q` > 0.
#[inline]
fn pixel_counts(clean_c: f64, bias_k: f64, noise_k: f64, q: f64) -> u16 {
    let mut v = clean_c + bias_k + noise_k;
    if q > 0.0 {
        v = round_half_away(v / q) * q;
    }
    round_half_away((v + KELVIN_OFFSET) * 100.0).clamp(0.0, u16::MAX as f64) as u16
}

/// One flat-field correction.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FfcEvent {
    /// Shutter closes, s.
    pub t_start_s: f64,
    /// Shutter opens again, s.
    pub t_end_s: f64,
    /// Offset step applied to every pixel after it, K.
    pub offset_step_k: f64,
}

/// One synthesized frame.
#[derive(Debug, Clone)]
pub struct Frame {
    /// Capture time, s.
    pub time_s: f64,
    /// Camera frame counter.
    pub frame_id: u32,
    /// Flag bits ([`plate_model::frame_flags`]).
    pub flags: u16,
    /// Pixels, TLinear centikelvin, row-major H x W.
    pub pixels: Vec<u16>,
}

impl Frame {
    /// Temperature of pixel (col, row), deg C.
    pub fn pixel_c(&self, width: usize, col: usize, row: usize) -> f64 {
        self.pixels[row * width + col] as f64 / 100.0 - KELVIN_OFFSET
    }
}

/// The camera's state over a run.
#[derive(Debug)]
pub struct CameraSim {
    params: CameraParams,
    footprints: PixelFootprints,
    background_c: f64,
    background_follows_ambient: bool,
    period_s: f64,
    next_index: u64,
    next_time_s: f64,
    frame_id: u32,
    /// Every FFC, in the order drawn (the labels' order).
    ffc: Vec<FfcEvent>,
    /// The same, for the frames' questions.
    ffc_schedule: FfcSchedule,
    /// Draws the offset steps of FFCs (stream 1), also those added at run time.
    ffc_rng: ChaCha8Rng,
    ffc_step: Normal<f64>,
    faults: Vec<Fault>,
    /// Pixel noise by (frame, pixel), keyed from the run's ChaCha stream 2.
    noise: PixelNoise,
    jitter_rng: ChaCha8Rng,
    clean: Vec<f64>,
    last_image: Vec<u16>,
    was_frozen: bool,
    /// [`CameraSim::capture_points`]: the last rendered frame's noise and
    /// offset, K.
    lazy: Option<(FrameNoise, f64)>,
    point_counts: Vec<u16>,
}

impl CameraSim {
    /// The camera of a run: draws the FFC schedule (automatic ones every
    /// `ffc_interval_s`, the listed `ffc_times_s`, and `camera_ffc` faults)
    /// and their offset steps up front, so that labels can be written first.
    pub fn new(
        params: &CameraParams,
        plate: &PlateGeometry,
        grid: &Grid,
        ambient_c: f64,
        duration_s: f64,
        faults: &[Fault],
        seed: u64,
    ) -> Self {
        let mapping = params.mapping();
        let footprints = PixelFootprints::new(&mapping, plate, grid);
        let mut ffc_rng = ChaCha8Rng::seed_from_u64(seed);
        ffc_rng.set_stream(1);
        let mut noise_seed = ChaCha8Rng::seed_from_u64(seed);
        noise_seed.set_stream(2);
        let noise = PixelNoise::new(noise_seed.next_u64());
        let mut jitter_rng = ChaCha8Rng::seed_from_u64(seed);
        jitter_rng.set_stream(3);
        let step = Normal::new(0.0, params.ffc_offset_step_std_k.max(0.0))
            .unwrap_or(Normal::new(0.0, 0.0).expect("σ=0"));
        let mut starts: Vec<(f64, Option<f64>, f64)> = Vec::new();
        if params.ffc_interval_s > 0.0 {
            let mut t = params.ffc_first_s.unwrap_or(params.ffc_interval_s);
            while t < duration_s {
                starts.push((t, None, params.ffc_duration_s));
                t += params.ffc_interval_s;
            }
        }
        starts.extend(params.ffc_times_s.iter().map(|&t| (t, None, params.ffc_duration_s)));
        for f in faults.iter().filter(|f| f.kind == FaultKind::CameraFfc) {
            let dur = if f.t_end_s.is_finite() { f.t_end_s - f.t_start_s } else { params.ffc_duration_s };
            starts.push((f.t_start_s, f.magnitude.is_finite().then_some(f.magnitude), dur));
        }
        starts.sort_by(|a, b| a.0.total_cmp(&b.0));
        let ffc: Vec<FfcEvent> = starts
            .into_iter()
            .map(|(t, m, dur)| FfcEvent {
                t_start_s: t,
                t_end_s: t + dur,
                offset_step_k: m.unwrap_or_else(|| step.sample(&mut ffc_rng)),
            })
            .collect();
        let period_s = 1.0 / params.frame_rate_hz;
        let mut cam = Self {
            params: params.clone(),
            footprints,
            background_c: params.background_c.unwrap_or(ambient_c),
            background_follows_ambient: params.background_c.is_none(),
            period_s,
            next_index: 0,
            next_time_s: 0.0,
            frame_id: 0,
            ffc_schedule: FfcSchedule::new(&ffc),
            ffc,
            ffc_rng,
            ffc_step: step,
            faults: faults
                .iter()
                .filter(|f| matches!(f.kind, FaultKind::CameraBias | FaultKind::CameraDropout))
                .copied()
                .collect(),
            noise,
            jitter_rng,
            clean: vec![0.0; (params.width * params.height) as usize],
            last_image: vec![0; (params.width * params.height) as usize],
            was_frozen: false,
            lazy: None,
            point_counts: Vec::new(),
        };
        cam.next_time_s = cam.frame_time(0);
        cam
    }

    fn frame_time(&mut self, k: u64) -> f64 {
        let nominal = k as f64 * self.period_s;
        if self.params.frame_jitter_s > 0.0 && k > 0 {
            let j: f64 = self.jitter_rng.sample(StandardNormal);
            nominal + (j * self.params.frame_jitter_s).clamp(-0.25 * self.period_s, 0.25 * self.period_s)
        } else {
            nominal
        }
    }

    /// Adds a fault that arrives during the run (the camera's share of
    /// `Simulation::inject_fault`): `camera_bias` and `camera_dropout` act
    /// from their start; `camera_ffc` becomes one more FFC (its offset step
    /// is `magnitude`, or drawn from the FFC stream when NaN; an infinite
    /// end means the camera's usual shutter time). A runtime FFC gets no
    /// "imminent" warning before it, as a commanded FFC on the rig. Other
    /// kinds do not concern the camera; returns whether the fault was taken.
    pub fn add_fault(&mut self, fault: &Fault) -> bool {
        match fault.kind {
            FaultKind::CameraBias | FaultKind::CameraDropout => {
                self.faults.push(*fault);
                true
            }
            FaultKind::CameraFfc => {
                let dur = if fault.t_end_s.is_finite() {
                    fault.t_end_s - fault.t_start_s
                } else {
                    self.params.ffc_duration_s
                };
                let offset_step_k = if fault.magnitude.is_finite() {
                    fault.magnitude
                } else {
                    self.ffc_step.sample(&mut self.ffc_rng)
                };
                self.ffc.push(FfcEvent {
                    t_start_s: fault.t_start_s,
                    t_end_s: fault.t_start_s + dur,
                    offset_step_k,
                });
                self.ffc_schedule = FfcSchedule::new(&self.ffc);
                true
            }
            _ => false,
        }
    }

    /// Every FFC of the run.
    pub fn ffc_events(&self) -> &[FfcEvent] {
        &self.ffc
    }

    /// Time of the next frame, s.
    pub fn next_frame_time_s(&self) -> f64 {
        self.next_time_s
    }

    /// Image width and height.
    pub fn size(&self) -> (usize, usize) {
        (self.footprints.width, self.footprints.height)
    }

    /// Takes the frame due now from the plate field (deg C, cells first);
    /// None when a dropout fault hides it. Advances to the next frame time.
    pub fn capture(&mut self, grid: &Grid, field_c: &[f64]) -> Option<Frame> {
        let (t, frame_id, fl) = self.begin_frame()?;
        if fl & flags::FFC_IN_PROGRESS != 0 {
            return Some(Frame { time_s: t, frame_id, flags: fl, pixels: self.last_image.clone() });
        }
        self.footprints.render(grid, field_c, self.background_c, &mut self.clean);
        let bias = self.bias_k(t);
        let (sigma, q) = (self.params.noise_std_k, self.params.quantization_k);
        let noise = self.frame_noise();
        for (i, (px, &clean)) in self.last_image.iter_mut().zip(&self.clean).enumerate() {
            let z = if sigma > 0.0 { sigma * noise.normal(i) } else { 0.0 };
            *px = pixel_counts(clean, bias, z, q);
        }
        Some(Frame { time_s: t, frame_id, flags: fl, pixels: self.last_image.clone() })
    }

    /// The noise of the frame [`Self::begin_frame`] began last.
    fn frame_noise(&self) -> FrameNoise {
        self.noise.frame(self.next_index - 1)
    }

    /// The frame's time, id and flags, or None in a dropout; advances to
    /// the next frame. Sets the FFC state (`was_frozen`).
    fn begin_frame(&mut self) -> Option<(f64, u32, u16)> {
        let t = self.next_time_s;
        self.next_index += 1;
        self.next_time_s = self.frame_time(self.next_index);
        // The sensor counts every frame, sent or not.
        let frame_id = self.frame_id;
        self.frame_id = self.frame_id.wrapping_add(1);
        if self.faults.iter().any(|f| f.kind == FaultKind::CameraDropout && f.active_at(t)) {
            return None;
        }
        let mut fl = if self.params.telemetry { flags::TELEMETRY_VALID } else { 0 };
        let ffc = self.ffc_schedule.state(t, self.params.ffc_imminent_s);
        if ffc.imminent {
            fl |= flags::FFC_IMMINENT;
        }
        if ffc.frozen {
            fl |= flags::FFC_IN_PROGRESS;
            self.was_frozen = true;
        } else if self.was_frozen {
            fl |= flags::FFC_FINISHED;
            self.was_frozen = false;
        }
        Some((t, frame_id, fl))
    }

    /// The offset of every pixel at `t_s` (bias, FFC offsets, bias faults), K.
    fn bias_k(&mut self, t_s: f64) -> f64 {
        self.params.bias_k
            + self.ffc_schedule.offset_k(t_s)
            + self
                .faults
                .iter()
                .filter(|f| f.kind == FaultKind::CameraBias && f.active_at(t_s))
                .map(|f| f.magnitude)
                .sum::<f64>()
    }

    /// [`Self::capture`] without the image: only the counts at `pixels`
    /// (row-major indices) from their noise-free values `clean_c`, deg C:
    /// the counts a whole frame of the same noise-free values has there
    /// (pixel noise is drawn by position, `noise.rs`). The frame's `pixels` are
    /// empty; [`Self::point_counts`] has the points and
    /// [`Self::lazy_image`] builds the image of the last rendered frame. A
    /// frozen frame (FFC) repeats the last counts.
    pub fn capture_points(&mut self, pixels: &[usize], clean_c: &[f64]) -> Option<Frame> {
        let (t, frame_id, fl) = self.begin_frame()?;
        if fl & flags::FFC_IN_PROGRESS == 0 {
            let bias = self.bias_k(t);
            let noise = self.frame_noise();
            self.lazy = Some((noise, bias));
            let (sigma, q) = (self.params.noise_std_k, self.params.quantization_k);
            self.point_counts.clear();
            self.point_counts.extend(clean_c.iter().zip(pixels).map(|(&c, &i)| {
                let z = if sigma > 0.0 { sigma * noise.normal(i) } else { 0.0 };
                pixel_counts(c, bias, z, q)
            }));
        }
        Some(Frame { time_s: t, frame_id, flags: fl, pixels: Vec::new() })
    }

    /// Counts at the points of the last [`Self::capture_points`] frame.
    pub fn point_counts(&self) -> &[u16] {
        &self.point_counts
    }

    /// The whole image of the last frame [`Self::capture_points`] rendered
    /// (the one a frozen frame repeats), from the noise-free image `clean_c`
    /// of its time, with that frame's noise. The points' pixels get [`Self::point_counts`] (the same counts
    /// but for a last-bit difference between the two ways of summing a
    /// pixel). None before such a frame.
    pub fn lazy_image(&self, clean_c: &[f64], pixels: &[usize]) -> Option<Vec<u16>> {
        let (noise, bias) = self.lazy.as_ref()?;
        let (sigma, q) = (self.params.noise_std_k, self.params.quantization_k);
        let mut out: Vec<u16> = clean_c
            .iter()
            .enumerate()
            .map(|(i, &c)| {
                let z = if sigma > 0.0 { sigma * noise.normal(i) } else { 0.0 };
                pixel_counts(c, *bias, z, q)
            })
            .collect();
        for (&i, &c) in pixels.iter().zip(&self.point_counts) {
            out[i] = c;
        }
        Some(out)
    }

    /// The pixel footprints (for noise-free point values).
    pub fn footprints(&self) -> &PixelFootprints {
        &self.footprints
    }

    /// The air temperature now, deg C: the background of the pixels off
    /// the plate follows it unless the scenario fixes `camera.background_c`.
    pub fn set_ambient_c(&mut self, ambient_c: f64) {
        if self.background_follows_ambient {
            self.background_c = ambient_c;
        }
    }

    /// Background temperature, deg C.
    pub fn background_c(&self) -> f64 {
        self.background_c
    }
}

#[cfg(test)]
mod tests {
    use super::round_half_away;

    /// The inline rounding gives `f64::round`'s bits: on ties, both signs,
    /// zeros, values next to ties and integers, the 2^52 and 2^53 edges,
    /// huge values, infinities, NaN, and a million values spread over the
    /// range the camera rounds (counts up to 65535 and 1/q multiples).
    #[test]
    fn round_half_away_is_f64_round_bit_for_bit() {
        let p52 = 4_503_599_627_370_496.0f64;
        let mut xs = vec![
            0.0,
            -0.0,
            0.5,
            -0.5,
            1.5,
            -1.5,
            2.5,
            -2.5,
            0.49999999999999994,
            -0.49999999999999994,
            p52,
            -p52,
            p52 - 0.5,
            -(p52 - 0.5),
            2.0 * p52 + 2.0,
            1e300,
            -1e300,
            f64::MIN_POSITIVE,
            -f64::MIN_POSITIVE,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::NAN,
        ];
        for k in -2000i64..2000 {
            let h = k as f64 + 0.5;
            xs.extend([
                h,
                h.next_up(),
                h.next_down(),
                k as f64,
                (k as f64).next_up(),
                (k as f64).next_down(),
            ]);
        }
        // A cheap deterministic spread (an LCG) over -70000..70000.
        let mut s = 12345u64;
        for _ in 0..1_000_000 {
            s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            xs.push(((s >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 140_000.0);
        }
        for x in xs {
            let (want, got) = (x.round(), round_half_away(x));
            assert!(
                want.to_bits() == got.to_bits() || (want.is_nan() && got.is_nan()),
                "round({x:e}): f64::round {want:e}, inline {got:e}"
            );
        }
    }
}
