//! The per-sample chain ([`OnlineChain`]), shared by training, `predict` and the real-time
//! engine.
//!
//! ```text
//! raw frame (all channels) -> pick channels -> Decimator -> Envelope (or, for the
//!   raw-signal pipelines, the samples as they are) -> FeatureStage (normalise -> sliding
//!   window features) -> Head (standardise -> PCA -> KNN | LDA | tree -> 1 Hz LP)
//! ```
//!
//! Everything is allocated when the chain is built; `push` allocates nothing and never
//! panics. Every stage's output is checked: a raw frame shorter than the model needs or with
//! a non-finite value, non-finite features, non-finite or out-of-range standardised features
//! or PCA scores ([`SCORE_LIMIT`]), or a model output that is not a valid answer is reported
//! in [`Estimate::fault`] (with no class and no force), never passed on. After a fault the
//! filters may hold non-finite state: [`OnlineChain::reset`] clears it. Training runs
//! the same [`FeatureStage`] over envelopes computed with the same [`Envelope`] filter, so
//! offline features and on-line features are the same numbers.

use crate::config::{ChainConfig, FeatureConfig, Signal};
use crate::error::ChainError;
use crate::model::{Fitted, Model, ModelHead};
use wristemg_dsp::{Decimator, Envelope, Normaliser, SosFilter, butterworth_lowpass};
use wristemg_features::{FeatureExtractor, FeatureSpec};
use wristemg_learn::KnnScratch;

/// The feature specification the chain uses (the configured feature set, window, AR order
/// and dead zone); its [`FeatureSpec::len`] gives the feature count for a channel count.
pub fn feature_spec(cfg: &FeatureConfig) -> FeatureSpec {
    let (per_channel, spatial) = cfg.set.features();
    FeatureSpec {
        window: cfg.window,
        ar_order: cfg.ar_order,
        per_channel,
        spatial,
        threshold: cfg.threshold,
        ..FeatureSpec::paper()
    }
}

/// Normalisation and window features over envelope frames of the selected channels.
#[derive(Debug, Clone)]
pub struct FeatureStage {
    /// Rest levels subtracted before the division (empty: none).
    offsets: Vec<f64>,
    shifted: Vec<f64>,
    norm: Normaliser,
    normed: Vec<f64>,
    window: FeatureExtractor,
    feat: Vec<f64>,
}

impl FeatureStage {
    /// A stage for `scales.len()` channels: each envelope channel is divided by its scale
    /// ([`Normaliser`], the same step the study uses), then windowed. Errors: no channel, or
    /// a scale that is zero, negative or not finite.
    pub fn new(cfg: &FeatureConfig, scales: Vec<f64>) -> Result<Self, ChainError> {
        Self::with_offsets(cfg, scales, Vec::new())
    }

    /// [`FeatureStage::new`] that first subtracts a rest level from each channel
    /// (`offsets`, one per channel, or empty for none): `(env - offset) / scale`. Errors
    /// also for an offset count other than the channels' or a non-finite offset.
    pub fn with_offsets(
        cfg: &FeatureConfig,
        scales: Vec<f64>,
        offsets: Vec<f64>,
    ) -> Result<Self, ChainError> {
        let k = scales.len();
        if !(offsets.is_empty() || offsets.len() == k) || offsets.iter().any(|o| !o.is_finite()) {
            return Err(ChainError::Setting {
                name: "rest levels",
                value: format!("{offsets:?}"),
                expected: format!("none, or {k} finite values (one per channel)"),
            });
        }
        let spec = feature_spec(cfg);
        let window = FeatureExtractor::new(spec.clone(), k).map_err(ChainError::Features)?;
        let norm = Normaliser::from_scales(scales)
            .map_err(|e| ChainError::dsp("normalisation constants", e))?;
        Ok(Self {
            feat: vec![0.0; spec.len(k)],
            shifted: vec![0.0; if offsets.is_empty() { 0 } else { k }],
            offsets,
            normed: vec![0.0; k],
            norm,
            window,
        })
    }

    /// Number of features per instance.
    pub fn len(&self) -> usize {
        self.feat.len()
    }

    /// True when there are no features (never, for a valid stage).
    pub fn is_empty(&self) -> bool {
        self.feat.is_empty()
    }

    /// Forgets the window's history.
    pub fn reset(&mut self) {
        self.window.reset();
    }

    /// Pushes one envelope frame (selected channels); true once the window is full, when
    /// [`features`](Self::features) holds the features of the window ending here.
    pub fn push(&mut self, env: &[f64]) -> bool {
        if self.offsets.is_empty() {
            self.norm.process_frame(env, &mut self.normed);
        } else {
            for ((s, &e), &o) in self.shifted.iter_mut().zip(env).zip(&self.offsets) {
                *s = e - o;
            }
            self.norm.process_frame(&self.shifted, &mut self.normed);
        }
        let full = self.window.push(&self.normed);
        if full {
            self.window.features(&mut self.feat);
        }
        full
    }

    /// The features of the last full window.
    pub fn features(&self) -> &[f64] {
        &self.feat
    }
}

/// Largest magnitude accepted for a standardised feature or a PCA score: a million training
/// standard deviations. Real windows stay many orders of magnitude below; beyond it the
/// input is not a signal the model has seen (and squared distances approach overflow).
pub const SCORE_LIMIT: f64 = 1e6;

/// The stage of [`OnlineChain::push`] whose output failed its check.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ChainFault {
    /// The raw frame: shorter than the channels the model uses, or a used value that is
    /// NaN or infinite. The chain's state is left as it was.
    Input,
    /// The window features: a NaN or infinite value (e.g. a huge input overflowing the
    /// envelope or a feature sum).
    Features,
    /// The standardised features or the PCA scores: NaN, infinite or beyond
    /// [`SCORE_LIMIT`].
    Scores,
    /// The model's output: the KNN found no neighbour or a class outside the model's list,
    /// or the tree (or the force low-pass) gave a non-finite value.
    Output,
}

impl ChainFault {
    /// Short name (`input`, `features`, `scores`, `output`).
    pub fn name(self) -> &'static str {
        match self {
            ChainFault::Input => "input",
            ChainFault::Features => "features",
            ChainFault::Scores => "scores",
            ChainFault::Output => "output",
        }
    }
}

impl std::fmt::Display for ChainFault {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// What one raw sample gave.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Estimate {
    /// False when the sample was dropped by the down-sampling (no new output).
    pub kept: bool,
    /// True once the window is full and the model has produced an output.
    pub ready: bool,
    /// GR: the class code.
    pub class: Option<u8>,
    /// GR: the vote share of the class, in (0, 1].
    pub share: f64,
    /// FE: the force estimate, in units of the 95th-percentile force of the training data,
    /// after the causal output low-pass.
    pub force: Option<f64>,
    /// FE: the tree's output before the low-pass.
    pub force_raw: Option<f64>,
    /// The stage whose output failed its check, if one did; then `class`, `force` and
    /// `force_raw` are `None` and `share` is 0.
    pub fault: Option<ChainFault>,
}

impl Estimate {
    /// The force head's raw output `y` through the output low-pass (when the model has one);
    /// a non-finite value in or out is an output fault.
    fn with_force(mut self, y: f64, filter: &mut Option<SosFilter>) -> Self {
        if !y.is_finite() {
            return self.faulted(ChainFault::Output);
        }
        let out = match filter {
            Some(f) => f.process(y),
            None => y,
        };
        if !out.is_finite() {
            return self.faulted(ChainFault::Output);
        }
        self.force_raw = Some(y);
        self.force = Some(out);
        self
    }

    fn faulted(mut self, fault: ChainFault) -> Self {
        self.fault = Some(fault);
        self.class = None;
        self.share = 0.0;
        self.force = None;
        self.force_raw = None;
        self
    }
}

fn all_finite(v: &[f64]) -> bool {
    v.iter().all(|x| x.is_finite())
}

fn within_limit(v: &[f64]) -> bool {
    v.iter().all(|x| x.abs() <= SCORE_LIMIT)
}

enum HeadState {
    Gr {
        scratch: KnnScratch,
    },
    Lda,
    /// The tree or the ridge: the force low-pass.
    Fe {
        filter: Option<SosFilter>,
    },
}

/// A fitted model, ready to process one raw sample at a time.
pub struct OnlineChain {
    model: Model,
    pick: Vec<f64>,
    env_out: Vec<f64>,
    decim: Decimator,
    /// `None` for the raw-signal pipelines: the features see the raw samples.
    env: Option<Envelope>,
    stage: FeatureStage,
    z: Vec<f64>,
    p: Vec<f64>,
    head: HeadState,
}

impl std::fmt::Debug for OnlineChain {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("OnlineChain")
            .field("channels", &self.model.fitted.channels)
            .finish_non_exhaustive()
    }
}

impl OnlineChain {
    /// Builds the chain for recordings at `input_rate_hz` with `input_channels` channels,
    /// allocating every buffer [`push`](Self::push) will use. Refuses a model that fails
    /// [`Model::check`] ([`ChainError::Model`]), an input of another channel count than the
    /// model's or a rate outside (0, 1e6] Hz ([`ChainError::Mismatch`]), and filter settings
    /// the input's rate cannot hold ([`ChainError::Dsp`]). With `model.force_cutoff_hz` 0
    /// the FE head's `force` is the tree's raw output.
    pub fn new(
        model: Model,
        input_rate_hz: f64,
        input_channels: usize,
    ) -> Result<Self, ChainError> {
        if let Err((field, reason)) = model.check() {
            return Err(ChainError::Model {
                model: model.name(),
                field,
                reason,
            });
        }
        if !(input_rate_hz > 0.0 && input_rate_hz <= crate::config::MAX_RATE_HZ) {
            return Err(ChainError::Mismatch {
                path: "input".into(),
                reason: format!("its rate is {input_rate_hz} Hz, expected a rate in (0, 1e6]"),
            });
        }
        let cfg: &ChainConfig = &model.config;
        let fitted: &Fitted = &model.fitted;
        if input_channels != model.input_channels {
            return Err(ChainError::Mismatch {
                path: "input".into(),
                reason: format!(
                    "the model was trained on {} channels, the input has {input_channels}",
                    model.input_channels
                ),
            });
        }
        if let Some(&c) = fitted.channels.iter().find(|&&c| c >= input_channels) {
            return Err(ChainError::Mismatch {
                path: "input".into(),
                reason: format!(
                    "the model uses channel {} (1-based), the input has {input_channels}",
                    c + 1
                ),
            });
        }
        let factor = crate::config::decimation_factor(input_rate_hz, cfg.preprocess.target_rate_hz);
        let rate = input_rate_hz / factor as f64;
        let k = fitted.channels.len();
        let ctx = |step: &str| {
            format!(
                "{}, input at {input_rate_hz} Hz ({rate} Hz after down-sampling): {step}",
                model.name()
            )
        };
        let env = match cfg.preprocess.signal {
            Signal::Envelope => Some(
                Envelope::butterworth(
                    cfg.preprocess.envelope_order,
                    cfg.preprocess.envelope_cutoff_hz,
                    rate,
                    k,
                )
                .map_err(|e| ChainError::dsp(ctx("envelope"), e))?,
            ),
            Signal::Raw => None,
        };
        let decim = Decimator::new(factor).map_err(|e| ChainError::dsp(ctx("decimator"), e))?;
        let stage = FeatureStage::with_offsets(
            &cfg.features,
            fitted.scales.clone(),
            fitted.offsets.clone(),
        )?;
        let head = match &fitted.head {
            ModelHead::Gr { knn, .. } => HeadState::Gr {
                scratch: knn.scratch(),
            },
            ModelHead::Lda { .. } => HeadState::Lda,
            ModelHead::Fe { .. } | ModelHead::Ridge { .. } => {
                let filter = if cfg.model.force_cutoff_hz > 0.0 {
                    let sos =
                        butterworth_lowpass(cfg.model.force_order, cfg.model.force_cutoff_hz, rate)
                            .map_err(|e| ChainError::dsp(ctx("force output filter"), e))?;
                    Some(
                        SosFilter::new(sos, 1)
                            .map_err(|e| ChainError::dsp(ctx("force output filter"), e))?,
                    )
                } else {
                    None
                };
                HeadState::Fe { filter }
            }
        };
        let dims = fitted.standardiser.dims();
        let pdims = fitted.pca.n_components();
        Ok(Self {
            pick: vec![0.0; k],
            env_out: vec![0.0; k],
            decim,
            env,
            stage,
            z: vec![0.0; dims],
            p: vec![0.0; pdims],
            head,
            model,
        })
    }

    /// The model this chain runs.
    pub fn model(&self) -> &Model {
        &self.model
    }

    /// Forgets all history (filters, window, output filter).
    pub fn reset(&mut self) {
        self.decim.reset();
        if let Some(env) = &mut self.env {
            env.reset();
        }
        self.stage.reset();
        if let HeadState::Fe { filter: Some(f) } = &mut self.head {
            f.reset();
        }
    }

    /// The features of the last full window (after normalisation, before standardising).
    pub fn features(&self) -> &[f64] {
        self.stage.features()
    }

    /// The EMG envelope of the last sample kept by the down-sampling, one value per channel
    /// the model uses (in the order of its `fitted.channels`), raw EMG units: for a live
    /// view. Zero before the first sample and after [`reset`](Self::reset)'s next push.
    pub fn envelope(&self) -> &[f64] {
        &self.env_out
    }

    /// The PCA scores of the last full window: the head's input (KNN query or tree input).
    pub fn scores(&self) -> &[f64] {
        &self.p
    }

    /// Processes one raw frame (all input channels, raw units). Allocates nothing, never
    /// panics; a failed stage check is reported in [`Estimate::fault`] (module docs).
    pub fn push(&mut self, raw: &[f64]) -> Estimate {
        let mut est = Estimate::default();
        // The input is checked before any state moves: a bad frame changes nothing.
        for (p, &c) in self.pick.iter_mut().zip(&self.model.fitted.channels) {
            match raw.get(c) {
                Some(v) if v.is_finite() => *p = *v,
                _ => return est.faulted(ChainFault::Input),
            }
        }
        if !self.decim.keep() {
            return est;
        }
        est.kept = true;
        match &mut self.env {
            Some(env) => env.process_frame(&self.pick, &mut self.env_out),
            None => self.env_out.copy_from_slice(&self.pick),
        }
        if !self.stage.push(&self.env_out) {
            return est;
        }
        est.ready = true;
        let features = self.stage.features();
        if features.len() != self.z.len() || !all_finite(features) {
            return est.faulted(ChainFault::Features);
        }
        let fitted = &self.model.fitted;
        self.z.copy_from_slice(features);
        fitted.standardiser.transform_row(&mut self.z);
        if !within_limit(&self.z) {
            return est.faulted(ChainFault::Scores);
        }
        fitted.pca.transform_row_into(&self.z, &mut self.p);
        // `abs() <= limit` is false for NaN.
        if !within_limit(&self.p) {
            return est.faulted(ChainFault::Scores);
        }
        match (&fitted.head, &mut self.head) {
            (ModelHead::Gr { knn, classes }, HeadState::Gr { scratch }) => {
                let pred = knn.predict_into(&self.p, scratch);
                if !pred.is_answer()
                    || pred.share > 1.0
                    || classes.binary_search(&pred.class).is_err()
                {
                    return est.faulted(ChainFault::Output);
                }
                est.class = Some(pred.class);
                est.share = pred.share;
            }
            (ModelHead::Lda { lda }, HeadState::Lda) => match lda.predict_one(&self.p) {
                Some(pred) if pred.share > 0.0 && pred.share <= 1.0 => {
                    est.class = Some(pred.class);
                    est.share = pred.share;
                }
                _ => return est.faulted(ChainFault::Output),
            },
            (ModelHead::Fe { tree }, HeadState::Fe { filter }) => {
                return est.with_force(tree.predict_one(&self.p), filter);
            }
            (ModelHead::Ridge { ridge }, HeadState::Fe { filter }) => {
                return est.with_force(ridge.predict_one(&self.p), filter);
            }
            // The head state is built from the model's head, so this cannot happen; if it
            // did, it is a fault, not a panic.
            _ => return est.faulted(ChainFault::Output),
        }
        est
    }
}
