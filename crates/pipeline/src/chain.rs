//! The per-sample chain, shared by training, `predict` and the real-time engine.
//!
//! ```text
//! raw frame (all channels) -> pick channels -> Decimator -> Envelope -> FeatureStage
//!   (normalise -> sliding window features) -> Head (standardise -> PCA -> KNN | tree -> 1 Hz LP)
//! ```
//!
//! Everything is allocated when the chain is built; `push` allocates nothing. Training runs
//! the same [`FeatureStage`] over envelopes computed with the same [`Envelope`] filter, so
//! offline features and on-line features are the same numbers.

use crate::config::{ChainConfig, FeatureConfig};
use crate::error::PipelineError;
use crate::model::{Fitted, Model, ModelHead};
use wristemg_dsp::{Decimator, Envelope, SosFilter, butterworth_lowpass};
use wristemg_features::{FeatureExtractor, FeatureSpec};
use wristemg_learn::KnnScratch;

/// The feature specification the chain uses for `k` channels.
pub fn feature_spec(cfg: &FeatureConfig) -> FeatureSpec {
    FeatureSpec {
        window: cfg.window,
        ar_order: cfg.ar_order,
        ..FeatureSpec::paper()
    }
}

/// Normalisation and window features over envelope frames of the selected channels.
#[derive(Debug, Clone)]
pub struct FeatureStage {
    scales: Vec<f64>,
    normed: Vec<f64>,
    window: FeatureExtractor,
    feat: Vec<f64>,
}

impl FeatureStage {
    /// A stage for `scales.len()` channels (each envelope channel is divided by its scale).
    pub fn new(cfg: &FeatureConfig, scales: Vec<f64>) -> Result<Self, PipelineError> {
        let k = scales.len();
        let spec = feature_spec(cfg);
        let window = FeatureExtractor::new(spec.clone(), k)
            .map_err(|e| PipelineError::Features(e.to_string()))?;
        Ok(Self {
            feat: vec![0.0; spec.len(k)],
            normed: vec![0.0; k],
            scales,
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
        for ((n, &e), &s) in self.normed.iter_mut().zip(env).zip(&self.scales) {
            *n = e / s;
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
}

enum HeadState {
    Gr { scratch: KnnScratch },
    Fe { filter: Option<SosFilter> },
}

/// A fitted model, ready to process one raw sample at a time.
pub struct OnlineChain {
    model: Model,
    pick: Vec<f64>,
    env_out: Vec<f64>,
    decim: Decimator,
    env: Envelope,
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
    /// Builds the chain for recordings at `input_rate_hz` with `input_channels` channels.
    /// `causal_output`: run the force low-pass (causal) on-line; off gives the tree's raw
    /// output in `force` too.
    pub fn new(
        model: Model,
        input_rate_hz: f64,
        input_channels: usize,
    ) -> Result<Self, PipelineError> {
        let cfg: &ChainConfig = &model.config;
        let fitted: &Fitted = &model.fitted;
        if input_channels != model.input_channels {
            return Err(PipelineError::Mismatch {
                path: "input".into(),
                reason: format!(
                    "the model was trained on {} channels, the input has {input_channels}",
                    model.input_channels
                ),
            });
        }
        if let Some(&c) = fitted.channels.iter().find(|&&c| c >= input_channels) {
            return Err(PipelineError::Mismatch {
                path: "input".into(),
                reason: format!(
                    "the model uses channel {} (1-based), the input has {input_channels}",
                    c + 1
                ),
            });
        }
        let factor =
            crate::prepare::decimation_factor(input_rate_hz, cfg.preprocess.target_rate_hz);
        let rate = input_rate_hz / factor as f64;
        let k = fitted.channels.len();
        let env = Envelope::butterworth(
            cfg.preprocess.envelope_order,
            cfg.preprocess.envelope_cutoff_hz,
            rate,
            k,
        )
        .map_err(|e| PipelineError::dsp("envelope", e))?;
        let decim = Decimator::new(factor).map_err(|e| PipelineError::dsp("decimator", e))?;
        if let Some((i, s)) = fitted
            .scales
            .iter()
            .enumerate()
            .find(|(_, s)| !(s.is_finite() && **s > 0.0))
        {
            return Err(PipelineError::Mismatch {
                path: "model".into(),
                reason: format!(
                    "normalisation constant {} is {s}, expected a finite value > 0",
                    i + 1
                ),
            });
        }
        let stage = FeatureStage::new(&cfg.features, fitted.scales.clone())?;
        // Every step must take what the one before it gives (a model file can say otherwise).
        let head_dims = match &fitted.head {
            ModelHead::Gr { knn, .. } => knn.dims(),
            ModelHead::Fe { tree } => tree.dims(),
        };
        let shapes = [
            (
                "features",
                stage.len(),
                "standardiser",
                fitted.standardiser.dims(),
            ),
            (
                "standardiser",
                fitted.standardiser.dims(),
                "PCA input",
                fitted.pca.dims(),
            ),
            ("PCA", fitted.pca.n_components(), "model head", head_dims),
        ];
        for (from, n, to, m) in shapes {
            if n != m {
                return Err(PipelineError::Mismatch {
                    path: "model".into(),
                    reason: format!("the {from} step gives {n} values, the {to} takes {m}"),
                });
            }
        }
        let head = match &fitted.head {
            ModelHead::Gr { knn, .. } => HeadState::Gr {
                scratch: knn.scratch(),
            },
            ModelHead::Fe { .. } => {
                let filter = if cfg.model.force_cutoff_hz > 0.0 {
                    let sos =
                        butterworth_lowpass(cfg.model.force_order, cfg.model.force_cutoff_hz, rate)
                            .map_err(|e| PipelineError::dsp("force output filter", e))?;
                    Some(
                        SosFilter::new(sos, 1)
                            .map_err(|e| PipelineError::dsp("force output filter", e))?,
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
        self.env.reset();
        self.stage.reset();
        if let HeadState::Fe { filter: Some(f) } = &mut self.head {
            f.reset();
        }
    }

    /// The features of the last full window (after normalisation, before standardising).
    pub fn features(&self) -> &[f64] {
        self.stage.features()
    }

    /// The PCA scores of the last full window: the head's input (KNN query or tree input).
    pub fn scores(&self) -> &[f64] {
        &self.p
    }

    /// Processes one raw frame (all input channels, raw units). Allocates nothing.
    pub fn push(&mut self, raw: &[f64]) -> Estimate {
        let mut est = Estimate::default();
        if !self.decim.keep() {
            return est;
        }
        est.kept = true;
        for (p, &c) in self.pick.iter_mut().zip(&self.model.fitted.channels) {
            *p = raw[c];
        }
        self.env.process_frame(&self.pick, &mut self.env_out);
        if !self.stage.push(&self.env_out) {
            return est;
        }
        est.ready = true;
        let fitted = &self.model.fitted;
        self.z.copy_from_slice(self.stage.features());
        fitted.standardiser.transform_row(&mut self.z);
        fitted.pca.transform_row_into(&self.z, &mut self.p);
        match (&fitted.head, &mut self.head) {
            (ModelHead::Gr { knn, .. }, HeadState::Gr { scratch }) => {
                let pred = knn.predict_into(&self.p, scratch);
                est.class = Some(pred.class);
                est.share = pred.share;
            }
            (ModelHead::Fe { tree }, HeadState::Fe { filter }) => {
                let y = tree.predict_one(&self.p);
                est.force_raw = Some(y);
                est.force = Some(match filter {
                    Some(f) => f.process(y),
                    None => y,
                });
            }
            _ => unreachable!("head state is built from the model's head"),
        }
        est
    }
}
