//! [`ChainModel`]: a trained pipeline model ([`wristemg_pipeline::Model`]) run by the engine.
//!
//! The adapter wraps the pipeline's [`OnlineChain`] (pick channels -> down-sample -> envelope
//! -> window features -> standardise -> PCA -> KNN or regression tree -> causal 1 Hz
//! low-pass for force) behind [`SampleModel`]. It adds three conventions, all chosen so that the
//! controller sees one well-defined input per raw sample:
//!
//! - **Down-sampling: hold.** The chain runs at the model's rate (100 Hz); with a 200 Hz
//!   source it keeps every second sample and returns `kept = false` for the others. On such a
//!   sample the adapter writes the *last* estimate again, and the engine still steps the
//!   controller. The controller therefore runs at the source rate, which keeps its per-sample
//!   health checks (NaN, clipping, channel count), its watchdog and its slew limit
//!   (`slew_rate_nm_per_s / sample_rate_hz` per step) on the raw sample clock; the price is
//!   that each 100 Hz prediction fills two of the M vote slots (a vote window of M samples
//!   spans M / 200 s of input either way).
//! - **Not ready = no command.** Until the feature window is full (and after
//!   [`ChainModel::reset`]) the estimate has `ready = false`; the engine then gives the
//!   controller no gesture and no force, which it treats as a rejection (no movement, zero
//!   torque).
//! - **Force units.** An FE model's output is in units of the training force's 95th
//!   percentile above its minimum (the pipeline's convention). The controller wants a
//!   fraction of MVC. The adapter reports `max(0, output * force_scale)`: with the default
//!   `force_scale = 1` the training recordings' 95th-percentile force is taken as MVC, which
//!   is what it approximates when the training task spans the subject's range up to a maximal
//!   effort (the grip-force protocol's "highest force" squeeze, the simulator's step-force task
//!   up to the subject's maximum). Set the scale to `p95 / MVC` when the two are known to
//!   differ. The negative part is clipped because a force below the relaxed level cannot drive
//!   the exoskeleton backwards; the causal low-pass can undershoot zero after a release.
//!
//! Nothing here allocates after [`ChainModel::new`]; the pipeline's `OnlineChain::push` is
//! allocation-free (tested with real models in `tests/chain.rs`).

use crate::{Estimate, MAX_CHANNELS, SampleModel, StreamError};
use std::io::BufReader;
use std::path::Path;
use wristemg_core::Gesture;
use wristemg_pipeline::model::{MODEL_FORMAT, MODEL_VERSION};
use wristemg_pipeline::{Model, OnlineChain, Task};

/// Reads a model file with the checks of [`Model::load`] (format tag, version, channels),
/// parsing the file as a stream straight into the typed model.
///
/// Why not `Model::load`: it holds the file's text and a generic JSON tree of it at once, and
/// the model head is an internally tagged enum, which serde buffers element by element (about
/// 32 bytes per number) before it knows the variant. For an 8-channel KNN model of one
/// simulated subject (28 256 points x 35 dimensions, a 20 MB file) that peaks at 87 MB of
/// resident memory; streamed, with the head's variant read from its `kind` field by hand,
/// the same model peaks near its own size. The mirror types below refuse unknown fields, so
/// a change of the model format fails loudly here (and in `tests/chain.rs`, which compares
/// this loader with `Model::load`) instead of being skipped.
pub fn load_model(path: &Path) -> Result<Model, StreamError> {
    let err = |reason: String| StreamError::Model {
        path: path.display().to_string(),
        reason,
    };
    let open = || {
        std::fs::File::open(path)
            .map(BufReader::new)
            .map_err(|e| err(e.to_string()))
    };
    #[derive(serde::Deserialize)]
    struct Header {
        #[serde(default)]
        format: String,
        #[serde(default)]
        version: u64,
    }
    let h: Header =
        serde_json::from_reader(open()?).map_err(|e| err(format!("not a model file: {e}")))?;
    if h.format != MODEL_FORMAT {
        return Err(err(format!(
            "format is '{}', expected '{MODEL_FORMAT}'",
            h.format
        )));
    }
    if h.version != u64::from(MODEL_VERSION) {
        return Err(err(format!(
            "version {}, this wristemg reads version {MODEL_VERSION}",
            h.version
        )));
    }
    // The standardiser and PCA types are inferred from `Fitted` (they are not re-exported by
    // the pipeline, and this crate does not depend on wristemg-learn).
    let lm: lean::LeanModel<_, _> =
        serde_json::from_reader(open()?).map_err(|e| err(e.to_string()))?;
    let f = lm.fitted;
    let m = Model {
        format: lm.format,
        version: lm.version,
        task: lm.task,
        config: lm.config,
        input_channels: lm.input_channels,
        input_rate_hz: lm.input_rate_hz,
        fitted: wristemg_pipeline::Fitted {
            channels: f.channels,
            scales: f.scales,
            standardiser: f.standardiser,
            pca: f.pca,
            head: f.head.0,
        },
        training: lm.training,
        cv: lm.cv,
    };
    if m.fitted.channels.len() != m.fitted.scales.len() || m.fitted.channels.is_empty() {
        return Err(err(
            "channels and normalisation constants do not match".into()
        ));
    }
    if let Some(&c) = m.fitted.channels.iter().find(|&&c| c >= m.input_channels) {
        return Err(err(format!(
            "uses channel {} but declares {} input channels",
            c + 1,
            m.input_channels
        )));
    }
    Ok(m)
}

/// Mirrors of the model file's types that deserialize without buffering (see [`load_model`]).
mod lean {
    use serde::de::{self, Deserializer, MapAccess, Visitor};
    use wristemg_pipeline::{ChainConfig, ModelHead, Task, TrainingSummary};

    #[derive(serde::Deserialize)]
    #[serde(deny_unknown_fields)]
    pub(super) struct LeanModel<S, P> {
        pub format: String,
        pub version: u32,
        pub task: Task,
        pub config: ChainConfig,
        pub input_channels: usize,
        pub input_rate_hz: f64,
        pub fitted: LeanFitted<S, P>,
        pub training: TrainingSummary,
        pub cv: Option<serde_json::Value>,
    }

    #[derive(serde::Deserialize)]
    #[serde(deny_unknown_fields)]
    pub(super) struct LeanFitted<S, P> {
        pub channels: Vec<usize>,
        pub scales: Vec<f64>,
        pub standardiser: S,
        pub pca: P,
        pub head: LeanHead,
    }

    pub(super) struct LeanHead(pub ModelHead);

    impl<'de> serde::Deserialize<'de> for LeanHead {
        fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
            struct V;
            impl<'de> Visitor<'de> for V {
                type Value = LeanHead;
                fn expecting(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                    f.write_str("a model head: {kind: gr, knn, classes} or {kind: fe, tree}")
                }
                fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<LeanHead, A::Error> {
                    let mut kind: Option<String> = None;
                    let mut knn = None;
                    let mut classes = None;
                    let mut tree = None;
                    while let Some(key) = map.next_key::<String>()? {
                        match key.as_str() {
                            "kind" => kind = Some(map.next_value()?),
                            "knn" => knn = Some(map.next_value()?),
                            "classes" => classes = Some(map.next_value()?),
                            "tree" => tree = Some(map.next_value()?),
                            other => {
                                return Err(de::Error::unknown_field(
                                    other,
                                    &["kind", "knn", "classes", "tree"],
                                ));
                            }
                        }
                    }
                    let head = match kind.as_deref() {
                        Some("gr") => ModelHead::Gr {
                            knn: knn.ok_or_else(|| de::Error::missing_field("knn"))?,
                            classes: classes.ok_or_else(|| de::Error::missing_field("classes"))?,
                        },
                        Some("fe") => ModelHead::Fe {
                            tree: tree.ok_or_else(|| de::Error::missing_field("tree"))?,
                        },
                        Some(k) => return Err(de::Error::unknown_variant(k, &["gr", "fe"])),
                        None => return Err(de::Error::missing_field("kind")),
                    };
                    Ok(LeanHead(head))
                }
            }
            d.deserialize_map(V)
        }
    }
}

/// A trained GR or FE model as a [`SampleModel`]. See the module docs for its conventions.
pub struct ChainModel {
    chain: OnlineChain,
    task: Task,
    channels: usize,
    force_scale: f64,
    current: Estimate,
    last: wristemg_pipeline::Estimate,
}

impl std::fmt::Debug for ChainModel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ChainModel")
            .field("task", &self.task)
            .field("channels", &self.channels)
            .field("force_scale", &self.force_scale)
            .finish_non_exhaustive()
    }
}

impl ChainModel {
    /// Builds the chain for a source at `input_rate_hz` (Hz) delivering the model's own
    /// channel count ([`Model::input_channels`]). A source with another count is caught per
    /// sample by the engine (a `channel_mismatch` fault), not here.
    pub fn new(model: Model, input_rate_hz: f64) -> Result<Self, StreamError> {
        if !(input_rate_hz.is_finite() && input_rate_hz > 0.0) {
            return Err(StreamError::Setup(format!(
                "input rate {input_rate_hz} Hz: expected a positive rate"
            )));
        }
        let channels = model.input_channels;
        if channels == 0 || channels > MAX_CHANNELS {
            return Err(StreamError::Channels {
                what: format!("{} model", model.task.name()),
                channels,
            });
        }
        let task = model.task;
        let chain = OnlineChain::new(model, input_rate_hz, channels)
            .map_err(|e| StreamError::Setup(format!("{} model: {e}", task.name())))?;
        Ok(Self {
            chain,
            task,
            channels,
            force_scale: 1.0,
            current: Estimate::default(),
            last: wristemg_pipeline::Estimate::default(),
        })
    }

    /// Sets the factor from the model's force unit (training 95th percentile) to a fraction
    /// of MVC (default 1; see the module docs). Must be finite and > 0.
    pub fn with_force_scale(mut self, force_scale: f64) -> Result<Self, StreamError> {
        if !(force_scale.is_finite() && force_scale > 0.0) {
            return Err(StreamError::Setup(format!(
                "force scale {force_scale}: expected a finite factor > 0"
            )));
        }
        self.force_scale = force_scale;
        Ok(self)
    }

    /// GR or FE.
    pub fn task(&self) -> Task {
        self.task
    }

    /// The factor from model force units to a fraction of MVC.
    pub fn force_scale(&self) -> f64 {
        self.force_scale
    }

    /// The wrapped chain (its model, its last features).
    pub fn chain(&self) -> &OnlineChain {
        &self.chain
    }

    /// The features of the last full window (the chain's, before standardising).
    pub fn features(&self) -> &[f64] {
        self.chain.features()
    }

    /// The chain's raw output for the last sample it kept (pipeline units).
    pub fn last_chain_estimate(&self) -> &wristemg_pipeline::Estimate {
        &self.last
    }

    /// Forgets all history: the next estimates are not ready until the window refills.
    pub fn reset(&mut self) {
        self.chain.reset();
        self.current = Estimate::default();
        self.last = wristemg_pipeline::Estimate::default();
    }

    /// Maps the chain's output to the engine's [`Estimate`].
    fn map(&self, e: &wristemg_pipeline::Estimate) -> Estimate {
        if !e.ready {
            return Estimate::default();
        }
        let gesture = e.class.and_then(Gesture::from_code);
        Estimate {
            gesture,
            vote_share: if gesture.is_some() { e.share } else { 0.0 },
            // `max` would turn a NaN into 0; keep it so that the controller faults on it.
            force: e.force.map(|f| {
                let v = f * self.force_scale;
                if v < 0.0 { 0.0 } else { v }
            }),
            ready: true,
        }
    }
}

impl SampleModel for ChainModel {
    fn channels(&self) -> usize {
        self.channels
    }

    fn process(&mut self, emg: &[f64], out: &mut Estimate) {
        debug_assert_eq!(emg.len(), self.channels);
        let e = self.chain.push(emg);
        if e.kept {
            self.last = e;
            self.current = self.map(&e);
        }
        // A dropped sample repeats the last estimate (hold; see the module docs).
        *out = self.current;
    }
}
