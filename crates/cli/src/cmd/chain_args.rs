//! Chain settings and data selection shared by `study` and `train`.

use anyhow::{Result, bail};
use wristemg_pipeline::{ChainConfig, FilterMode, NormSource, Selection, Task};

/// Settings of the processing chain (defaults = the reference implementation's).
#[derive(clap::Args, Debug, Clone)]
pub struct ChainArgs {
    /// Named settings. `reference`: the independent reference implementation's settings
    /// (also the defaults).
    #[arg(long, default_value = "reference", value_parser = ["reference"])]
    pub preset: String,
    /// Envelope low-pass: `causal` (what the real-time controller can reach) or `zero-phase`
    /// (offline only).
    #[arg(long, default_value = "causal", value_parser = ["causal", "zero-phase"])]
    pub envelope: String,
    /// Envelope low-pass cut-off, Hz: positive, below half the chain's 100 Hz rate.
    #[arg(long, default_value_t = 5.0, value_name = "HZ")]
    pub cutoff_hz: f64,
    /// Where the per-channel normalisation constants (95th percentile) come from:
    /// auto (MVC recordings when the subject has them, else the training part), mvc, train, none.
    #[arg(long, default_value = "auto", value_parser = ["auto", "mvc", "train", "none"])]
    pub norm: String,
    /// Feature window, samples at 100 Hz: 2 to 10000 (and above the AR order, 4).
    #[arg(long, default_value_t = 20, value_name = "SAMPLES")]
    pub window: usize,
    /// KNN neighbours: 1 to 100000 (and at most the training instances).
    #[arg(long, default_value_t = 10)]
    pub knn_k: usize,
    /// Regression tree minimum leaf size, samples: 1 to 100000.
    #[arg(long, default_value_t = 10)]
    pub min_leaf: usize,
    /// Explained variance kept by the PCA, as a fraction in (0, 1].
    #[arg(long, default_value_t = 0.95)]
    pub pca_variance: f64,
    /// MdAPE leaves out samples whose true force is below this fraction of the range above
    /// the minimum: a fraction in [0, 1).
    #[arg(long, default_value_t = 0.05)]
    pub mdape_threshold: f64,
    /// mRMR criterion: miq (relevance / mean redundancy) or mid (relevance - mean redundancy).
    #[arg(long, default_value = "miq", value_parser = ["miq", "mid"])]
    pub mrmr: String,
    /// mRMR equal-frequency bins per channel (and for the force target): 2 to 1024.
    #[arg(long, default_value_t = 32)]
    pub mrmr_bins: usize,
}

impl ChainArgs {
    /// The chain settings.
    pub fn config(&self) -> Result<ChainConfig> {
        let mut c = ChainConfig::reference();
        c.preprocess.filter = match self.envelope.as_str() {
            "zero-phase" => FilterMode::ZeroPhase,
            _ => FilterMode::Causal,
        };
        c.preprocess.envelope_cutoff_hz = self.cutoff_hz;
        c.preprocess.norm_source = match self.norm.as_str() {
            "mvc" => NormSource::Mvc,
            "train" => NormSource::Train,
            "none" => NormSource::None,
            _ => NormSource::Auto,
        };
        if self.window <= c.features.ar_order {
            bail!(
                "--window {}: expected 2 to {} samples, and more than the AR order ({})",
                self.window,
                wristemg_pipeline::config::MAX_WINDOW,
                c.features.ar_order
            );
        }
        c.features.window = self.window;
        c.model.knn_k = self.knn_k;
        c.model.tree_min_leaf = self.min_leaf;
        c.model.pca_variance = self.pca_variance;
        c.model.mdape_threshold =
            wristemg_learn::MdapeThreshold::RangeFraction(self.mdape_threshold);
        c.model.mrmr_criterion = match self.mrmr.as_str() {
            "mid" => wristemg_learn::MrmrCriterion::Mid,
            _ => wristemg_learn::MrmrCriterion::Miq,
        };
        if !(self.mdape_threshold >= 0.0 && self.mdape_threshold < 1.0) {
            bail!(
                "--mdape-threshold {}: expected a fraction in [0, 1)",
                self.mdape_threshold
            );
        }
        c.model.mrmr_bins = self.mrmr_bins;
        if let Err(wristemg_pipeline::ChainError::Setting {
            name,
            value,
            expected,
        }) = c.validate()
        {
            let flag = match name {
                "preprocess.envelope_cutoff_hz" => "--cutoff-hz",
                "features.window" => "--window",
                "model.pca_variance" => "--pca-variance",
                "model.knn_k" => "--knn-k",
                "model.tree_min_leaf" => "--min-leaf",
                "model.mrmr_bins" => "--mrmr-bins",
                other => other,
            };
            bail!("{flag} {value}: expected {expected} ({name})");
        }
        if self.cutoff_hz >= 0.5 * c.preprocess.target_rate_hz {
            bail!(
                "--cutoff-hz {}: expected a frequency below {} Hz (half the chain's rate)",
                self.cutoff_hz,
                0.5 * c.preprocess.target_rate_hz
            );
        }
        Ok(c)
    }
}

/// Which recordings and instances to use.
#[derive(clap::Args, Debug, Clone)]
pub struct SelectArgs {
    /// gr (gesture recognition, KNN) or fe (force estimation, regression tree).
    #[arg(long, value_name = "gr|fe")]
    pub task: String,
    /// Keep every gesture class (e.g. the Myo data set's hand open); by default the paper's
    /// five gestures plus rest.
    #[arg(long)]
    pub all_gestures: bool,
    /// Keep every S-th instance (features are still computed on the full stream). Default:
    /// 2 for the Myo data set (as the reference), 1 otherwise.
    #[arg(long, value_name = "S")]
    pub instance_stride: Option<usize>,
    /// Only these subjects (comma separated, e.g. P1,P2).
    #[arg(long, value_delimiter = ',', value_name = "IDS")]
    pub subjects: Option<Vec<String>>,
    /// Training tasks of the `tasks` scheme and of `train` (e.g. neutral,flexion,extension).
    #[arg(long, value_delimiter = ',', value_name = "TASKS")]
    pub train_tasks: Vec<String>,
    /// Test tasks of the `tasks` scheme (e.g. dynamic).
    #[arg(long, value_delimiter = ',', value_name = "TASKS")]
    pub test_tasks: Vec<String>,
}

impl SelectArgs {
    /// The task.
    pub fn task(&self) -> Result<Task> {
        Ok(self.task.parse()?)
    }

    /// The selection; `tasks` restricts to train and test tasks when any are given.
    pub fn selection(&self) -> Result<Selection> {
        let mut tasks: Vec<String> = self.train_tasks.clone();
        tasks.extend(self.test_tasks.iter().cloned());
        Ok(Selection {
            task: Some(self.task()?),
            all_gestures: self.all_gestures,
            instance_stride: self.instance_stride,
            subjects: self.subjects.clone(),
            tasks: if tasks.is_empty() { None } else { Some(tasks) },
        })
    }
}

/// Parses a 1-based channel list like `2,5,8` into 0-based indices.
pub fn parse_channels(list: &[usize]) -> Result<Vec<usize>> {
    let mut out = Vec::new();
    for &c in list {
        if c == 0 {
            bail!("--channels: channels are numbered from 1");
        }
        if c > MAX_CHANNEL_COUNT {
            bail!("--channels: channel {c} is above the limit of {MAX_CHANNEL_COUNT}");
        }
        if out.contains(&(c - 1)) {
            bail!("--channels: channel {c} is listed twice");
        }
        out.push(c - 1);
    }
    Ok(out)
}

/// Largest channel count `--channels` accepts (a model's input channel limit).
pub const MAX_CHANNEL_COUNT: usize = wristemg_pipeline::model::MAX_INPUT_CHANNELS;

/// Parses a channel-count range like `1..8`, `3` or `1,2,3`; counts are 1 to
/// [`MAX_CHANNEL_COUNT`].
pub fn parse_counts(s: &str) -> Result<Vec<usize>> {
    let count = |x: &str| -> Result<usize> {
        let k: usize = x.trim().parse().map_err(|e| {
            anyhow::anyhow!(
                "--channels {s}: '{}' is not a channel count ({e})",
                x.trim()
            )
        })?;
        if !(1..=MAX_CHANNEL_COUNT).contains(&k) {
            bail!("--channels {s}: counts are 1 to {MAX_CHANNEL_COUNT}, got {k}");
        }
        Ok(k)
    };
    if let Some((a, b)) = s.split_once("..") {
        let a = count(a)?;
        let b = count(b.trim().trim_start_matches('='))?;
        if b < a {
            bail!("--channels {s}: expected a range like 1..8");
        }
        return Ok((a..=b).collect());
    }
    s.split(',').map(count).collect()
}
