//! Test doubles shared by this crate's tests, benches and doc examples: a mock model, a
//! collecting sink, a deterministic synthetic signal, and an engine around trained models
//! ([`chain_engine`]). Compiled only with the opt-in cargo feature `testing` (this crate's
//! own tests, benches and doc examples turn it on); not for production use. Models trained
//! on a simulated subject are `wristemg_pipeline::sim_models`.

use crate::sink::RecordSink;
use crate::{
    ChainModel, Engine, EngineConfig, MAX_CHANNELS, ModelOutput, OutputRecord, Sample, SampleModel,
    StreamError,
};
use std::sync::{Arc, Mutex};
use wristemg_chain::Model;
use wristemg_core::Gesture;

/// The gesture the mock model reports when channel `c` dominates: `GESTURE_OF_CHANNEL[c % 6]`.
pub const GESTURE_OF_CHANNEL: [Gesture; 6] = [
    Gesture::WristFlexion,
    Gesture::WristExtension,
    Gesture::RadialDeviation,
    Gesture::UlnarDeviation,
    Gesture::HandClose,
    Gesture::HandOpen,
];

/// A stand-in for a fitted model: mean absolute value per channel over a sliding window
/// (running sums, O(channels) per sample, buffers allocated in `new`). Gesture: neutral when
/// the mean MAV is below `rest_level`, else the gesture of the loudest channel
/// ([`GESTURE_OF_CHANNEL`]); vote share: the loudest channel's share of the summed MAV;
/// force: mean MAV / `full_scale`.
#[derive(Debug, Clone)]
pub struct MockModel {
    channels: usize,
    window: usize,
    ring: Vec<f64>,
    sums: [f64; MAX_CHANNELS],
    pos: usize,
    filled: usize,
    /// Mean MAV below which the model says neutral (raw units).
    pub rest_level: f64,
    /// MAV that counts as MVC for the force estimate (raw units).
    pub full_scale: f64,
}

impl MockModel {
    /// A model over `channels` (1..=8) with a `window`-sample (>= 1) MAV.
    ///
    /// # Panics
    /// If `channels` or `window` is out of range (a test set-up error).
    pub fn new(channels: usize, window: usize) -> Self {
        assert!((1..=MAX_CHANNELS).contains(&channels) && window >= 1);
        Self {
            channels,
            window,
            ring: vec![0.0; channels * window],
            sums: [0.0; MAX_CHANNELS],
            pos: 0,
            filled: 0,
            rest_level: 5.0,
            full_scale: 60.0,
        }
    }
}

impl SampleModel for MockModel {
    fn channels(&self) -> usize {
        self.channels
    }

    fn process(&mut self, emg: &[f64], out: &mut ModelOutput) {
        debug_assert_eq!(emg.len(), self.channels);
        let base = self.pos * self.channels;
        for (c, &x) in emg.iter().enumerate() {
            let a = x.abs();
            self.sums[c] += a - self.ring[base + c];
            self.ring[base + c] = a;
        }
        self.pos = (self.pos + 1) % self.window;
        self.filled = (self.filled + 1).min(self.window);
        out.ready = self.filled == self.window;
        let w = self.window as f64;
        let mut total = 0.0;
        let mut best = (0, f64::MIN);
        for c in 0..self.channels {
            // Clamp tiny negative drift of the running sums.
            let m = (self.sums[c] / w).max(0.0);
            total += m;
            if m > best.1 {
                best = (c, m);
            }
        }
        let mean = total / self.channels as f64;
        out.force = Some(mean / self.full_scale);
        if mean < self.rest_level {
            out.gesture = Some(Gesture::Neutral);
            out.vote_share = 1.0;
        } else {
            out.gesture = Some(GESTURE_OF_CHANNEL[best.0 % GESTURE_OF_CHANNEL.len()]);
            out.vote_share = if total > 0.0 { best.1 / total } else { 0.0 };
        }
    }
}

/// A sink that keeps every record in memory (shared with the test through the `Arc`).
#[derive(Debug, Clone, Default)]
pub struct CollectSink {
    /// The records written so far.
    pub records: Arc<Mutex<Vec<OutputRecord>>>,
    /// Sleep per record, to simulate a slow sink.
    pub delay: Option<std::time::Duration>,
}

impl RecordSink for CollectSink {
    fn write(&mut self, r: &OutputRecord) -> Result<(), StreamError> {
        if let Some(d) = self.delay {
            std::thread::sleep(d);
        }
        self.records
            .lock()
            .map_err(|_| StreamError::Panicked("collect sink"))?
            .push(*r);
        Ok(())
    }
}

/// A deterministic synthetic stream at `rate_hz`: blocks of `block` samples alternate between
/// rest (small noise) and one dominant channel (cycling through the channels), values kept
/// inside the Myo's -127..126 range. Pseudo-random from a fixed-seed LCG.
pub fn synthetic(n: usize, channels: usize, rate_hz: f64, block: usize) -> Vec<Sample> {
    let mut state = 0x2545_f491_4f6c_dd1du64;
    let mut rnd = move || {
        state = state
            .wrapping_mul(6_364_136_223_846_793_005)
            .wrapping_add(1_442_695_040_888_963_407);
        ((state >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
    };
    (0..n)
        .map(|i| {
            let b = i / block.max(1);
            let active = (b % 2 == 1).then_some((b / 2) % channels);
            let mut emg = [0.0; MAX_CHANNELS];
            for (c, v) in emg.iter_mut().enumerate().take(channels) {
                let amp = if Some(c) == active { 80.0 } else { 3.0 };
                *v = (amp * rnd()).round().clamp(-127.0, 126.0);
            }
            Sample {
                t_s: i as f64 / rate_hz,
                seq: i as u64,
                emg,
                channels: channels as u8,
                force: Some(if active.is_some() { 0.6 } else { 0.0 }),
            }
        })
        .collect()
}

/// An engine running trained models (either may be absent) as [`ChainModel`]s at
/// `rate_hz`, with the default controller at that rate. Disabled, as every engine starts.
///
/// # Panics
/// When a model does not fit the rate or the configuration is invalid (test set-up).
pub fn chain_engine(
    gr: Option<&Model>,
    fe: Option<&Model>,
    rate_hz: f64,
    ecfg: EngineConfig,
) -> Engine {
    let wrap = |m: Option<&Model>| -> Option<Box<dyn SampleModel>> {
        m.map(|m| {
            Box::new(ChainModel::new(m.clone(), rate_hz).expect("model fits the rate"))
                as Box<dyn SampleModel>
        })
    };
    let ctl = wristemg_control::Controller::new(wristemg_control::ControllerConfig {
        sample_rate_hz: rate_hz,
        ..wristemg_control::ControllerConfig::default()
    })
    .expect("default controller");
    Engine::new(relaxed(ecfg), ctl, wrap(gr), wrap(fe)).expect("engine set-up")
}

/// An engine with a [`MockModel`] of `channels` channels and a `window`-sample window as both
/// models, under the controller settings `ctl`. Disabled, as every engine starts.
///
/// # Panics
/// When the controller settings are invalid (test set-up).
pub fn mock_engine(
    ctl: wristemg_control::ControllerConfig,
    ecfg: EngineConfig,
    channels: usize,
    window: usize,
) -> Engine {
    let ctl = wristemg_control::Controller::new(ctl).expect("controller settings");
    let mock = || Some(Box::new(MockModel::new(channels, window)) as Box<dyn SampleModel>);
    Engine::new(ecfg, ctl, mock(), mock()).expect("two mock models of one shape")
}

/// `cfg` with the compute deadline and the hang grace at 2 s: for tests of everything but
/// the deadline, which must not fail because a loaded test machine preempted the engine
/// thread for longer than the real-time default (20 ms).
pub fn relaxed(cfg: EngineConfig) -> EngineConfig {
    EngineConfig {
        safety: crate::safety::SafetyConfig {
            deadline: std::time::Duration::from_secs(2),
            hang_grace: std::time::Duration::from_secs(2),
            ..cfg.safety
        },
        ..cfg
    }
}
