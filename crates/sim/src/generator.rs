//! The per-sample generator shared by [`crate::simulate_cohort`] and [`crate::LiveSim`].
//!
//! One [`Generator`] plays one recording at a time: [`Generator::start`] draws the protocol's
//! timing (the "plan") and resets the state, [`Generator::next_sample`] produces one sample.
//! Everything a sample needs is allocated in [`Generator::new`]; `start` reuses the buffers.

use crate::config::{SimConfig, Task};
use crate::params::{
    SessionParams, SubjectParams, TAG_PLAN, TAG_SAMPLES, derive_seed, gauss_pair, hand_id, lerp,
    rng_for, rng_from_seed, source_sigmas, uniform,
};
use crate::{CHANNELS, SimError};
use rand_chacha::ChaCha8Rng;
use std::f64::consts::PI;
use wristemg_core::{Gesture, Hand, Phase};

/// One protocol phase of a recording's plan.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Segment {
    /// First sample.
    pub start: usize,
    /// Length in samples.
    pub len: usize,
    /// Phase label.
    pub phase: Phase,
    /// Gesture label.
    pub gesture: Gesture,
    /// Neural drive the subject aims at, 0..1 of MVC.
    pub level: f64,
    /// Drive at the start of the segment (the previous segment's level).
    pub from: f64,
    /// Length of the raised-cosine transition from `from` to `level`, samples.
    pub ramp: usize,
}

/// One generated sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Sample {
    pub emg: [f64; CHANNELS],
    pub force_n: f64,
    pub gesture: Gesture,
    pub phase: Phase,
}

/// A motion artefact in progress (a half-sine bump spread over neighbouring electrodes).
#[derive(Debug, Clone, Copy, Default)]
struct Artefact {
    k: usize,
    len: usize,
    amp: f64,
    weight: [f64; CHANNELS],
}

/// Second-order section coefficients (transposed direct form II), `a0` normalised to 1.
#[derive(Debug, Clone, Copy)]
struct Biquad {
    b: [f64; 3],
    a: [f64; 2],
}

impl Biquad {
    /// Butterworth-style high-pass (Q = 1/sqrt 2), bilinear transform with prewarping
    /// (R. Bristow-Johnson, "Cookbook formulae for audio EQ biquad filter coefficients").
    fn highpass(corner_hz: f64, rate_hz: f64) -> Self {
        let w0 = 2.0 * PI * corner_hz / rate_hz;
        let (sin, cos) = w0.sin_cos();
        let alpha = sin / (2.0 * std::f64::consts::FRAC_1_SQRT_2);
        let a0 = 1.0 + alpha;
        Self {
            b: [
                (1.0 + cos) / 2.0 / a0,
                -(1.0 + cos) / a0,
                (1.0 + cos) / 2.0 / a0,
            ],
            a: [-2.0 * cos / a0, (1.0 - alpha) / a0],
        }
    }

    #[inline]
    fn run(&self, z: &mut [f64; 2], x: f64) -> f64 {
        let y = self.b[0] * x + z[0];
        z[0] = self.b[1] * x - self.a[0] * y + z[1];
        z[1] = self.b[2] * x - self.a[1] * y;
        y
    }

    /// Sum of the squared impulse response: the output variance for unit white input.
    fn noise_gain(&self) -> f64 {
        let mut z = [0.0; 2];
        let mut e = 0.0;
        for n in 0..1 << 14 {
            let y = self.run(&mut z, if n == 0 { 1.0 } else { 0.0 });
            e += y * y;
        }
        e
    }
}

/// The per-sample simulator.
#[derive(Debug, Clone)]
pub(crate) struct Generator {
    cfg: SimConfig,
    // Constants derived from the configuration.
    hp: Biquad,
    hp_weight: f64,
    white_fraction: f64,
    mix_self: f64,
    mix_nb: f64,
    floor_var: f64,
    fl_alpha: f64,
    fl_norm: f64,
    artefact_p: f64,
    force_alpha: f64,
    warmup: usize,
    // The recording being played.
    pub task: Task,
    pub hand: Hand,
    pub sample_seed: u64,
    pub f_max: f64,
    rng: ChaCha8Rng,
    rest_sigma: [f64; CHANNELS],
    active_sigma: [f64; CHANNELS],
    pub segments: Vec<Segment>,
    seg: usize,
    i: usize,
    total: usize,
    // State.
    hp_state: [[f64; 2]; CHANNELS],
    fl_drive: f64,
    fl_ch: [f64; CHANNELS],
    force_lp: f64,
    pub delay: Vec<f64>,
    delay_len: usize,
    delay_pos: usize,
    artefact: Artefact,
}

impl Generator {
    /// Builds a generator for a validated configuration. Allocates the plan and delay buffers
    /// for the largest recording and delay the configuration allows.
    pub fn new(cfg: &SimConfig) -> Self {
        let rate = cfg.rate_hz;
        let hp = Biquad::highpass(cfg.highpass_hz, rate);
        let hp_weight = (1.0 - cfg.white_fraction).sqrt() / hp.noise_gain().sqrt();
        let k = cfg.crosstalk;
        let fl_alpha = 1.0 - (-2.0 * PI * cfg.fluctuation_hz / rate).exp();
        // Stationary variance of y += a (x - y) with unit white x is a / (2 - a).
        let fl_norm = ((2.0 - fl_alpha) / fl_alpha).sqrt();
        let force_alpha = if cfg.force_time_constant_s > 0.0 {
            1.0 - (-1.0 / (cfg.force_time_constant_s * rate)).exp()
        } else {
            1.0
        };
        let floor_sigma = cfg.noise_floor_counts * (PI / 2.0).sqrt();
        let max_segments = cfg.step_levels().count().max(3);
        let max_delay = (cfg.emd_s[1] * rate).ceil() as usize + 2;
        Self {
            cfg: cfg.clone(),
            hp,
            hp_weight,
            white_fraction: cfg.white_fraction,
            mix_self: (1.0 - 2.0 * k * k).sqrt(),
            mix_nb: k,
            floor_var: floor_sigma * floor_sigma,
            fl_alpha,
            fl_norm,
            artefact_p: cfg.artefact_rate_hz / rate,
            force_alpha,
            warmup: (4.0 * rate / cfg.highpass_hz).ceil() as usize + 16,
            task: Task::StepForce,
            hand: Hand::Right,
            sample_seed: 0,
            f_max: 1.0,
            rng: rng_from_seed(0),
            rest_sigma: [0.0; CHANNELS],
            active_sigma: [0.0; CHANNELS],
            segments: Vec::with_capacity(max_segments),
            seg: 0,
            i: 0,
            total: 0,
            hp_state: [[0.0; 2]; CHANNELS],
            fl_drive: 0.0,
            fl_ch: [0.0; CHANNELS],
            force_lp: 0.0,
            delay: Vec::with_capacity(max_delay),
            delay_len: 0,
            delay_pos: 0,
            artefact: Artefact::default(),
        }
    }

    /// Starts recording `task` of `subject`'s `hand` session. `pass` 0 is the cohort's
    /// recording; later passes (used by an endless live session) draw fresh randomness.
    /// Does not allocate once the buffers exist (their capacity covers every plan).
    pub fn start(
        &mut self,
        subject: &SubjectParams,
        hand: Hand,
        task: Task,
        pass: u64,
    ) -> Result<(), SimError> {
        let gi = task.gesture_index()?;
        let session: &SessionParams = subject.session(hand)?;
        let path = [subject.index as u64, hand_id(hand), task.seed_id(), pass];
        let mut plan_rng = rng_for(
            self.cfg.seed,
            &[TAG_PLAN, path[0], path[1], path[2], path[3]],
        );
        self.sample_seed = derive_seed(
            self.cfg.seed,
            &[TAG_SAMPLES, path[0], path[1], path[2], path[3]],
        );
        self.rng = rng_from_seed(self.sample_seed);
        self.task = task;
        self.hand = hand;
        self.f_max = session.max_force_n[gi];
        let (rest, active) = source_sigmas(&self.cfg, subject, session, task.gesture());
        self.rest_sigma = rest;
        self.active_sigma = active;

        // The plan: phase lengths and transition times.
        let rate = self.cfg.rate_hz;
        let samples = |r: [f64; 2], rng: &mut ChaCha8Rng| -> usize {
            ((lerp(r, uniform(rng)) * rate).round() as usize).max(1)
        };
        self.segments.clear();
        let mut start = 0;
        let mut from = 0.0;
        let mut push = |segs: &mut Vec<Segment>,
                        len: usize,
                        ramp: usize,
                        phase: Phase,
                        gesture: Gesture,
                        level: f64| {
            segs.push(Segment {
                start,
                len,
                phase,
                gesture,
                level,
                from,
                ramp: ramp.min(len),
            });
            start += len;
            from = level;
        };
        match task {
            Task::Mvc(g) => {
                let rest = samples(self.cfg.rest_s, &mut plan_rng);
                let hold = samples(self.cfg.hold_s, &mut plan_rng);
                let relax = samples(self.cfg.relax_s, &mut plan_rng);
                let up = samples(self.cfg.ramp_s, &mut plan_rng);
                let down = samples(self.cfg.ramp_s, &mut plan_rng);
                push(
                    &mut self.segments,
                    rest,
                    0,
                    Phase::Rest,
                    Gesture::Neutral,
                    0.0,
                );
                push(&mut self.segments, hold, up, Phase::Hold, g, 1.0);
                push(
                    &mut self.segments,
                    relax,
                    down,
                    Phase::Relax,
                    Gesture::Neutral,
                    0.0,
                );
            }
            Task::StepForce => {
                let inc = self.cfg.step_increment_n.max(1);
                for k in 0..=self.cfg.step_max_n / inc {
                    let level_n = k * inc;
                    let len = samples(self.cfg.step_s, &mut plan_rng);
                    let ramp = if k == 0 {
                        0
                    } else {
                        samples(self.cfg.ramp_s, &mut plan_rng)
                    };
                    // Invert force = f_max * drive^exponent for the drive that yields the target;
                    // a target above the subject's maximum saturates at full drive.
                    let drive = (f64::from(level_n) / self.f_max)
                        .clamp(0.0, 1.0)
                        .powf(1.0 / self.cfg.force_exponent);
                    let gesture = if level_n > 0 {
                        Gesture::HandClose
                    } else {
                        Gesture::Neutral
                    };
                    push(
                        &mut self.segments,
                        len,
                        ramp,
                        Phase::Step(level_n),
                        gesture,
                        drive,
                    );
                }
            }
        }
        self.total = start;
        self.seg = 0;
        self.i = 0;

        // State: fluctuations start from their stationary distribution, the shaping filters
        // are run in so the first samples already have the target spectrum and power.
        let sd0 = (self.fl_alpha / (2.0 - self.fl_alpha)).sqrt();
        self.fl_drive = gauss_pair(&mut self.rng).0 * sd0;
        for c in (0..CHANNELS).step_by(2) {
            let (a, b) = gauss_pair(&mut self.rng);
            self.fl_ch[c] = a * sd0;
            self.fl_ch[c + 1] = b * sd0;
        }
        self.hp_state = [[0.0; 2]; CHANNELS];
        for _ in 0..self.warmup {
            for c in (0..CHANNELS).step_by(2) {
                let (a, b) = gauss_pair(&mut self.rng);
                self.hp.run(&mut self.hp_state[c], a);
                self.hp.run(&mut self.hp_state[c + 1], b);
            }
        }
        self.force_lp = 0.0;
        self.delay_len = (subject.emd_s * rate).round() as usize;
        self.delay.clear();
        self.delay.resize(self.delay_len + 1, 0.0);
        self.delay_pos = 0;
        self.artefact = Artefact::default();
        Ok(())
    }

    /// Samples in the current recording.
    pub fn len(&self) -> usize {
        self.total
    }

    /// Index of the next sample.
    pub fn position(&self) -> usize {
        self.i
    }

    /// The next sample, or `None` at the end of the recording. Never allocates.
    pub fn next_sample(&mut self) -> Option<Sample> {
        if self.i >= self.total {
            return None;
        }
        while self.i >= self.segments[self.seg].start + self.segments[self.seg].len {
            self.seg += 1;
        }
        let s = self.segments[self.seg];
        let k = self.i - s.start;
        let target = if k >= s.ramp {
            s.level
        } else {
            let x = (k as f64 + 0.5) / s.ramp as f64;
            s.from + (s.level - s.from) * 0.5 * (1.0 - (PI * x).cos())
        };

        // Neural drive with a slow shared fluctuation; it never exceeds the MVC.
        // The fluctuations are white noise through a 1.5 Hz one-pole low-pass: that sums
        // many innovations, so cheap uniform ones (unit variance) give a Gaussian output too.
        let g_force = gauss_pair(&mut self.rng).0;
        let u_drive = unit_uniform(&mut self.rng);
        self.fl_drive += self.fl_alpha * (u_drive - self.fl_drive);
        let drive = (target * (1.0 + self.cfg.drive_fluctuation * self.fl_drive * self.fl_norm))
            .clamp(0.0, 1.0);

        // Each electrode's source: band-limited noise scaled by its amplitude.
        let mut sigma = [0.0; CHANNELS];
        let mut src = [0.0; CHANNELS];
        for c in (0..CHANNELS).step_by(2) {
            let fa = unit_uniform(&mut self.rng);
            let fb = unit_uniform(&mut self.rng);
            let (na, nb) = gauss_pair(&mut self.rng);
            for (cc, f, n) in [(c, fa, na), (c + 1, fb, nb)] {
                self.fl_ch[cc] += self.fl_alpha * (f - self.fl_ch[cc]);
                let dc = (drive
                    * (1.0 + self.cfg.channel_fluctuation * self.fl_ch[cc] * self.fl_norm))
                    .max(0.0);
                let act = dc * self.active_sigma[cc];
                let r = self.rest_sigma[cc];
                sigma[cc] = (r * r + act * act).sqrt();
                src[cc] = sigma[cc] * self.hp_weight * self.hp.run(&mut self.hp_state[cc], n);
            }
        }

        // Artefacts: occasional slow bumps from the armband moving on the skin.
        if self.artefact.k >= self.artefact.len && uniform(&mut self.rng) < self.artefact_p {
            self.start_artefact();
        }
        let art = if self.artefact.k < self.artefact.len {
            let x = (self.artefact.k as f64 + 0.5) / self.artefact.len as f64;
            self.artefact.k += 1;
            self.artefact.amp * (PI * x).sin()
        } else {
            0.0
        };

        // Crosstalk between neighbouring electrodes (a ring), the white part of the sources
        // plus the electrode noise floor, then the Myo's int8 quantisation.
        let mut emg = [0.0; CHANNELS];
        for c in (0..CHANNELS).step_by(2) {
            let (wa, wb) = gauss_pair(&mut self.rng);
            for (cc, w) in [(c, wa), (c + 1, wb)] {
                let l = (cc + CHANNELS - 1) % CHANNELS;
                let r = (cc + 1) % CHANNELS;
                let mixed = self.mix_self * src[cc] + self.mix_nb * (src[l] + src[r]);
                let var = self.mix_self * self.mix_self * sigma[cc] * sigma[cc]
                    + self.mix_nb * self.mix_nb * (sigma[l] * sigma[l] + sigma[r] * sigma[r]);
                let white = (self.white_fraction * var + self.floor_var).sqrt() * w;
                let x = mixed + white + art * self.artefact.weight[cc];
                emg[cc] = x.round().clamp(-128.0, 127.0);
            }
        }

        // Force: the drive after the electromechanical delay, smoothed by the muscle's
        // twitch dynamics, through the non-linear activation-force curve.
        self.delay[self.delay_pos] = drive;
        self.delay_pos = (self.delay_pos + 1) % self.delay.len();
        let delayed = self.delay[self.delay_pos];
        self.force_lp += self.force_alpha * (delayed - self.force_lp);
        let x = self.force_lp.clamp(0.0, 1.0);
        // x^1.5 (the default) without the cost of powf.
        let curve = if self.cfg.force_exponent == 1.5 {
            x * x.sqrt()
        } else {
            x.powf(self.cfg.force_exponent)
        };
        let mut force = self.f_max * curve + self.cfg.force_noise_n * g_force;
        if self.cfg.force_resolution_n > 0.0 {
            force = (force / self.cfg.force_resolution_n).round() * self.cfg.force_resolution_n;
        }
        let force_n = force.clamp(0.0, self.f_max);

        self.i += 1;
        Some(Sample {
            emg,
            force_n,
            gesture: s.gesture,
            phase: s.phase,
        })
    }

    fn start_artefact(&mut self) {
        let rate = self.cfg.rate_hz;
        let len = ((lerp(self.cfg.artefact_duration_s, uniform(&mut self.rng)) * rate).round()
            as usize)
            .max(1);
        let sign = if uniform(&mut self.rng) < 0.5 {
            -1.0
        } else {
            1.0
        };
        let amp = sign * lerp(self.cfg.artefact_amplitude, uniform(&mut self.rng));
        let centre = uniform(&mut self.rng) * CHANNELS as f64;
        let mut weight = [0.0; CHANNELS];
        for (c, w) in weight.iter_mut().enumerate() {
            let d = (c as f64 - centre).abs();
            let ring = d.min(CHANNELS as f64 - d);
            *w = (-ring).exp();
        }
        self.artefact = Artefact {
            k: 0,
            len,
            amp,
            weight,
        };
    }
}

/// Uniform with zero mean and unit variance (on `[-sqrt 3, sqrt 3)`).
#[inline]
fn unit_uniform(rng: &mut ChaCha8Rng) -> f64 {
    (2.0 * uniform(rng) - 1.0) * 3f64.sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn highpass_passes_high_and_blocks_low_frequencies() {
        let bq = Biquad::highpass(40.0, 200.0);
        let gain = |f: f64| {
            // Steady-state amplitude of a sine after the transient.
            let mut z = [0.0; 2];
            let mut peak: f64 = 0.0;
            for n in 0..4000 {
                let y = bq.run(&mut z, (2.0 * PI * f * n as f64 / 200.0).sin());
                if n > 2000 {
                    peak = peak.max(y.abs());
                }
            }
            peak
        };
        assert!((gain(40.0) - std::f64::consts::FRAC_1_SQRT_2).abs() < 0.02);
        assert!(gain(5.0) < 0.02);
        assert!(gain(90.0) > 0.95);
    }
}
