//! Chain settings and data selection shared by `study` and `train`.

use anyhow::{Result, bail};
use wristemg_learn::{MdapeThreshold, MrmrCriterion};
use wristemg_pipeline::config::{FeatureSet, Pipeline};
use wristemg_pipeline::{ChainConfig, FilterMode, NormSource, Selection, Task};

/// The reference settings, whose values are the flags' defaults.
fn reference() -> ChainConfig {
    ChainConfig::reference()
}

/// `--preset`: named settings.
#[derive(clap::ValueEnum, Debug, Clone, Copy, PartialEq, Eq)]
pub enum PresetArg {
    /// The independent reference implementation's settings ([`ChainConfig::reference`]).
    Reference,
}

/// `--envelope`: the envelope low-pass.
#[derive(clap::ValueEnum, Debug, Clone, Copy, PartialEq, Eq)]
pub enum EnvelopeArg {
    /// Causal, from a zero state: what the real-time controller can reach.
    Causal,
    /// Forward-backward: offline only.
    ZeroPhase,
}

impl From<EnvelopeArg> for FilterMode {
    fn from(a: EnvelopeArg) -> Self {
        match a {
            EnvelopeArg::Causal => FilterMode::Causal,
            EnvelopeArg::ZeroPhase => FilterMode::ZeroPhase,
        }
    }
}

impl From<FilterMode> for EnvelopeArg {
    fn from(m: FilterMode) -> Self {
        match m {
            FilterMode::Causal => EnvelopeArg::Causal,
            FilterMode::ZeroPhase => EnvelopeArg::ZeroPhase,
        }
    }
}

/// `--norm`: where the normalisation constants come from.
#[derive(clap::ValueEnum, Debug, Clone, Copy, PartialEq, Eq)]
pub enum NormArg {
    /// MVC recordings when the subject has them, else the training part.
    Auto,
    /// MVC recordings only.
    Mvc,
    /// The training part only.
    Train,
    /// No normalisation.
    None,
}

impl From<NormArg> for NormSource {
    fn from(a: NormArg) -> Self {
        match a {
            NormArg::Auto => NormSource::Auto,
            NormArg::Mvc => NormSource::Mvc,
            NormArg::Train => NormSource::Train,
            NormArg::None => NormSource::None,
        }
    }
}

/// `--pipeline NAME`: a named pipeline, or `best`, which names the best one for the task.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PipelineArg {
    /// `best`: [`Pipeline::best_for`] the task.
    Best,
    /// A pipeline by name.
    Named(Pipeline),
}

impl PipelineArg {
    /// The pipeline for `task`.
    pub fn resolve(self, task: Task) -> Pipeline {
        match self {
            PipelineArg::Best => Pipeline::best_for(task),
            PipelineArg::Named(p) => p,
        }
    }
}

/// Parses `--pipeline NAME` (`paper`, `best`, `td-lda`, ...).
fn parse_pipeline(s: &str) -> Result<PipelineArg, String> {
    if s.eq_ignore_ascii_case("best") {
        return Ok(PipelineArg::Best);
    }
    Pipeline::parse(s).map(PipelineArg::Named).ok_or_else(|| {
        let names: Vec<String> = Pipeline::ALL
            .iter()
            .map(|p| p.name().replace('_', "-"))
            .collect();
        format!("expected best or one of {}", names.join(", "))
    })
}

/// `--feature-set`: the per-channel features.
#[derive(clap::ValueEnum, Debug, Clone, Copy, PartialEq, Eq)]
pub enum FeatureSetArg {
    /// The paper's Table I with the spatial features.
    Paper,
    /// Hudgins: MAV, ZC, SSC, WL.
    Td,
    /// Hudgins and AR.
    TdAr,
    /// LS4: L-scale, MFL, MSR, WAMP.
    Ls4,
    /// LS4, Hudgins and AR.
    Ls4TdAr,
    /// The window mean only (the force pipelines).
    Level,
}

impl From<FeatureSetArg> for FeatureSet {
    fn from(a: FeatureSetArg) -> Self {
        match a {
            FeatureSetArg::Paper => FeatureSet::Paper,
            FeatureSetArg::Td => FeatureSet::Td,
            FeatureSetArg::TdAr => FeatureSet::TdAr,
            FeatureSetArg::Ls4 => FeatureSet::Ls4,
            FeatureSetArg::Ls4TdAr => FeatureSet::Ls4TdAr,
            FeatureSetArg::Level => FeatureSet::Level,
        }
    }
}

/// `--mrmr`: the mRMR criterion.
#[derive(clap::ValueEnum, Debug, Clone, Copy, PartialEq, Eq)]
pub enum MrmrArg {
    /// Relevance / mean redundancy.
    Miq,
    /// Relevance - mean redundancy.
    Mid,
}

impl From<MrmrArg> for MrmrCriterion {
    fn from(a: MrmrArg) -> Self {
        match a {
            MrmrArg::Miq => MrmrCriterion::Miq,
            MrmrArg::Mid => MrmrCriterion::Mid,
        }
    }
}

impl From<MrmrCriterion> for MrmrArg {
    fn from(c: MrmrCriterion) -> Self {
        match c {
            MrmrCriterion::Miq => MrmrArg::Miq,
            MrmrCriterion::Mid => MrmrArg::Mid,
        }
    }
}

/// The reference's MdAPE threshold as a fraction of the range (its only form on the
/// command line).
fn reference_mdape_fraction() -> f64 {
    match reference().model.mdape_threshold {
        MdapeThreshold::RangeFraction(f) => f,
        MdapeThreshold::Absolute(_) => 0.05,
    }
}

/// Settings of the processing chain (defaults = the reference implementation's,
/// [`ChainConfig::reference`]).
#[derive(clap::Args, Debug, Clone)]
pub struct ChainArgs {
    /// Named settings. `reference`: the independent reference implementation's settings
    /// (also the defaults).
    #[arg(long, value_enum, default_value_t = PresetArg::Reference)]
    pub preset: PresetArg,
    /// The processing pipeline: `paper` (envelope, window features, PCA, KNN or tree; the
    /// default), `td-lda`, `td-ar-lda`, `ls4-lda`, `ls4-td-ar-lda` (raw-signal features at
    /// the armband's 200 Hz, LDA; GR only), `rest-mvc-ridge`, `rest-mvc-linear` (envelope
    /// calibrated between rest and the 95th percentile, ridge regression; FE only), or
    /// `best` (the best for the task: ls4-td-ar-lda for GR, rest-mvc-ridge for FE; see
    /// docs/PIPELINES.md). The flags below change single settings of it.
    #[arg(long, value_parser = parse_pipeline, default_value = "paper", value_name = "NAME")]
    pub pipeline: PipelineArg,
    /// Envelope low-pass: `causal` (what the real-time controller can reach) or `zero-phase`
    /// (offline only).
    #[arg(long, value_enum, default_value_t = EnvelopeArg::from(reference().preprocess.filter))]
    pub envelope: EnvelopeArg,
    /// Envelope low-pass cut-off, Hz: positive, below half the chain's 100 Hz rate.
    #[arg(long, default_value_t = reference().preprocess.envelope_cutoff_hz, value_name = "HZ")]
    pub cutoff_hz: f64,
    /// Where the per-channel normalisation constants (95th percentile) come from:
    /// auto (MVC recordings when the subject has them, else the training part), mvc, train,
    /// none. Default: the pipeline's (auto for paper, none for the raw-signal pipelines).
    #[arg(long, value_enum)]
    pub norm: Option<NormArg>,
    /// Feature window, samples at the chain's rate: 2 to 10000 (and above the AR order, 4).
    /// Default: the pipeline's (20 at 100 Hz for paper, 80 at 200 Hz for the raw-signal
    /// pipelines; with --target-rate-hz, the same duration at that rate).
    #[arg(long, value_name = "SAMPLES")]
    pub window: Option<usize>,
    /// The chain's rate, Hz: recordings at 1.5 times this rate or more are decimated to it
    /// by an integer factor (keeping every n-th sample). Default: the pipeline's (100 Hz for
    /// the envelope pipelines, 200 Hz for the raw-signal ones). Without --window the
    /// pipeline's window keeps its duration (80 samples at 200 Hz become 40 at 100 Hz).
    #[arg(long, value_name = "HZ")]
    pub target_rate_hz: Option<f64>,
    /// The per-channel feature set (default: the pipeline's).
    #[arg(long, value_enum)]
    pub feature_set: Option<FeatureSetArg>,
    /// Dead zone of ZC, SSC and WAMP, in the signal's units (counts for the raw-signal
    /// pipelines). Default: the pipeline's (1).
    #[arg(long, value_name = "COUNTS")]
    pub threshold: Option<f64>,
    /// Ridge penalty (FE ridge pipelines), 0 or more. Default: the pipeline's (1).
    #[arg(long)]
    pub ridge_alpha: Option<f64>,
    /// LDA covariance shrinkage, a fraction in [0, 1].
    #[arg(long, default_value_t = reference().model.lda_shrinkage)]
    pub lda_shrinkage: f64,
    /// KNN neighbours: 1 to 100000 (and at most the training instances).
    #[arg(long, default_value_t = reference().model.knn_k)]
    pub knn_k: usize,
    /// Regression tree minimum leaf size, samples: 1 to 100000.
    #[arg(long, default_value_t = reference().model.tree_min_leaf)]
    pub min_leaf: usize,
    /// Explained variance kept by the PCA, as a fraction in (0, 1]. Default: the
    /// pipeline's (0.95 for paper, 1 for the raw-signal pipelines).
    #[arg(long)]
    pub pca_variance: Option<f64>,
    /// MdAPE leaves out samples whose true force is below this fraction of the range above
    /// the minimum: a fraction in [0, 1).
    #[arg(long, default_value_t = reference_mdape_fraction())]
    pub mdape_threshold: f64,
    /// mRMR criterion: miq (relevance / mean redundancy) or mid (relevance - mean redundancy).
    #[arg(long, value_enum, default_value_t = MrmrArg::from(reference().model.mrmr_criterion))]
    pub mrmr: MrmrArg,
    /// mRMR equal-frequency bins per channel (and for the force target): 2 to 1024.
    #[arg(long, default_value_t = reference().model.mrmr_bins)]
    pub mrmr_bins: usize,
}

impl ChainArgs {
    /// The chain settings for `task` (`--pipeline best` depends on it).
    pub fn config(&self, task: Task) -> Result<ChainConfig> {
        // The preset is the reference's settings; the pipeline starts from it.
        let mut c = match self.preset {
            PresetArg::Reference => self.pipeline.resolve(task).config(),
        };
        if let Some(a) = self.ridge_alpha {
            c.model.ridge_alpha = a;
        }
        c.preprocess.filter = self.envelope.into();
        c.preprocess.envelope_cutoff_hz = self.cutoff_hz;
        if let Some(n) = self.norm {
            c.preprocess.norm_source = n.into();
        }
        if let Some(r) = self.target_rate_hz {
            if !(1.0..=100_000.0).contains(&r) {
                bail!("--target-rate-hz {r}: expected a rate of 1 to 100000 Hz");
            }
            let old = c.preprocess.target_rate_hz;
            if self.window.is_none() && r != old {
                let w = (c.features.window as f64 * r / old).round() as usize;
                if w <= c.features.ar_order {
                    bail!(
                        "--target-rate-hz {r}: the pipeline's {}-sample window at {old} Hz \
                         would be {w} samples, not more than the AR order ({}); give --window",
                        c.features.window,
                        c.features.ar_order
                    );
                }
                c.features.window = w;
            }
            c.preprocess.target_rate_hz = r;
        }
        if let Some(w) = self.window {
            if w <= c.features.ar_order {
                bail!(
                    "--window {w}: expected 2 to {} samples, and more than the AR order ({})",
                    wristemg_pipeline::config::MAX_WINDOW,
                    c.features.ar_order
                );
            }
            c.features.window = w;
        }
        if let Some(f) = self.feature_set {
            c.features.set = f.into();
        }
        if let Some(t) = self.threshold {
            c.features.threshold = t;
        }
        c.model.lda_shrinkage = self.lda_shrinkage;
        c.model.knn_k = self.knn_k;
        c.model.tree_min_leaf = self.min_leaf;
        if let Some(v) = self.pca_variance {
            c.model.pca_variance = v;
        }
        c.model.mdape_threshold = MdapeThreshold::RangeFraction(self.mdape_threshold);
        c.model.mrmr_criterion = self.mrmr.into();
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
                "preprocess.target_rate_hz" => "--target-rate-hz",
                "features.threshold" => "--threshold",
                "model.lda_shrinkage" => "--lda-shrinkage",
                "model.ridge_alpha" => "--ridge-alpha",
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

/// The `--task` choice.
#[derive(clap::ValueEnum, Debug, Clone, Copy, PartialEq, Eq)]
pub enum TaskArg {
    /// Gesture recognition (KNN).
    Gr,
    /// Force estimation (regression tree).
    Fe,
}

impl From<TaskArg> for Task {
    fn from(t: TaskArg) -> Self {
        match t {
            TaskArg::Gr => Task::Gr,
            TaskArg::Fe => Task::Fe,
        }
    }
}

/// Which recordings and instances to use.
#[derive(clap::Args, Debug, Clone)]
pub struct SelectArgs {
    /// gr (gesture recognition, KNN) or fe (force estimation, regression tree).
    #[arg(long, value_enum)]
    pub task: TaskArg,
    /// Keep every gesture class (e.g. the Myo data set's hand open); by default the paper's
    /// five gestures plus rest.
    #[arg(long)]
    pub all_gestures: bool,
    /// Keep every S-th instance (features are still computed on the full stream). Default:
    /// 2 for the Myo data set (as the reference), 1 otherwise.
    #[arg(long, value_name = "S")]
    pub instance_stride: Option<usize>,
    #[command(flatten)]
    pub filter: super::read_args::FilterArgs,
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
        Ok(self.task.into())
    }

    /// The selection; `tasks` restricts to train and test tasks when any are given.
    pub fn selection(&self) -> Result<Selection> {
        if self.instance_stride == Some(0) {
            bail!("--instance-stride 0: expected a stride of 1 or more");
        }
        let mut tasks: Vec<String> = self.train_tasks.clone();
        tasks.extend(self.test_tasks.iter().cloned());
        let mut sel = Selection {
            task: Some(self.task()?),
            all_gestures: self.all_gestures,
            instance_stride: self.instance_stride,
            tasks: if tasks.is_empty() { None } else { Some(tasks) },
            ..Selection::default()
        };
        self.filter.fill(&mut sel);
        Ok(sel)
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

/// Parses a 1-based channel list of numbers and ranges, `2,5,8`, `1..8` or `1..3,7`, into
/// 0-based indices (checked by [`parse_channels`]).
pub fn parse_channel_list(s: &str) -> Result<Vec<usize>> {
    let number = |x: &str| -> Result<usize> {
        x.trim().parse().map_err(|_| {
            anyhow::anyhow!(
                "--channels {s}: '{}' is not a channel number (expected a list like 2,5,8 or a \
                 range like 1..8)",
                x.trim()
            )
        })
    };
    let mut list = Vec::new();
    for item in s.split(',') {
        if let Some((a, b)) = item.split_once("..") {
            let (a, b) = (number(a)?, number(b.trim().trim_start_matches('='))?);
            if b < a || b > MAX_CHANNEL_COUNT {
                bail!(
                    "--channels {s}: '{}' is not a range of channels (expected a..b with \
                     a <= b <= {MAX_CHANNEL_COUNT})",
                    item.trim()
                );
            }
            list.extend(a..=b);
        } else {
            list.push(number(item)?);
        }
    }
    parse_channels(&list)
}

/// Largest channel count `--channels` accepts (a model's input channel limit).
pub const MAX_CHANNEL_COUNT: usize = wristemg_pipeline::model::MAX_INPUT_CHANNELS;

/// Parses a channel-count range like `1..8`, `3` or `1,2,3`; counts are 1 to
/// [`MAX_CHANNEL_COUNT`]. A count listed again is dropped (the study's result for it is the
/// same), so the list holds at most [`MAX_CHANNEL_COUNT`] counts however long the argument.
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
    let mut seen = [false; MAX_CHANNEL_COUNT + 1];
    let mut out = Vec::new();
    for x in s.split(',') {
        let k = count(x)?;
        if !std::mem::replace(&mut seen[k], true) {
            out.push(k);
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Parser)]
    struct Cli {
        #[command(flatten)]
        chain: ChainArgs,
    }

    #[test]
    fn channel_counts_keep_their_order_and_drop_repeats() {
        assert_eq!(parse_counts("3,1,3,1,2").unwrap(), vec![3, 1, 2]);
        assert_eq!(parse_counts("2..4").unwrap(), vec![2, 3, 4]);
        let long = vec!["1"; 100_000].join(",");
        assert_eq!(parse_counts(&long).unwrap(), vec![1]);
        assert!(parse_counts("1,0").is_err());
    }

    #[test]
    fn defaults_are_the_reference_settings() {
        let cli = Cli::try_parse_from(["x"]).unwrap();
        assert_eq!(
            cli.chain.config(Task::Gr).unwrap(),
            ChainConfig::reference()
        );
    }

    #[test]
    fn pipelines_are_chosen_by_name_and_flags_change_single_settings() {
        let cli = Cli::try_parse_from(["x", "--pipeline", "best"]).unwrap();
        assert_eq!(cli.chain.config(Task::Gr).unwrap(), Pipeline::BEST.config());
        // `best` is per task: the FE best is the rest/MVC ridge, GR's stays the LDA.
        let fe = cli.chain.config(Task::Fe).unwrap();
        assert_eq!(fe, Pipeline::BEST_FE.config());
        assert_eq!(fe.pipeline, Pipeline::RestMvcRidge);
        assert_ne!(Pipeline::BEST, Pipeline::BEST_FE);
        let cli = Cli::try_parse_from(["x", "--pipeline", "rest-mvc-linear", "--ridge-alpha", "3"])
            .unwrap();
        let c = cli.chain.config(Task::Fe).unwrap();
        assert_eq!((c.model.ridge_degree, c.model.ridge_alpha), (1, 3.0));
        let cli =
            Cli::try_parse_from(["x", "--pipeline", "rest-mvc-ridge", "--ridge-alpha=-1"]).unwrap();
        let e = cli.chain.config(Task::Fe).unwrap_err().to_string();
        assert!(e.contains("--ridge-alpha"), "{e}");
        let cli = Cli::try_parse_from(["x", "--pipeline", "td-lda", "--window", "60"]).unwrap();
        let c = cli.chain.config(Task::Gr).unwrap();
        assert_eq!(c.pipeline, Pipeline::TdLda);
        assert_eq!(c.features.window, 60);
        assert_eq!(c.preprocess.norm_source, NormSource::None);
        let e = Cli::try_parse_from(["x", "--pipeline", "cnn"])
            .err()
            .unwrap();
        assert!(e.to_string().contains("td-ar-lda"), "{e}");
    }

    #[test]
    fn choices_are_value_enums_and_unknown_values_are_refused() {
        let cli = Cli::try_parse_from([
            "x",
            "--envelope",
            "zero-phase",
            "--norm",
            "none",
            "--mrmr",
            "mid",
        ])
        .unwrap();
        let c = cli.chain.config(Task::Gr).unwrap();
        assert_eq!(c.preprocess.filter, FilterMode::ZeroPhase);
        assert_eq!(c.preprocess.norm_source, NormSource::None);
        assert_eq!(c.model.mrmr_criterion, MrmrCriterion::Mid);
        // An unlisted value is a usage error (the enums' matches are exhaustive: no `_ =>`).
        for (flag, bad) in [
            ("--envelope", "acausal"),
            ("--norm", "mvcs"),
            ("--mrmr", "mi"),
        ] {
            let e = Cli::try_parse_from(["x", flag, bad]).err().unwrap();
            assert_eq!(
                e.kind(),
                clap::error::ErrorKind::InvalidValue,
                "{flag} {bad}"
            );
        }
    }
}

/// A short per-user calibration (`study --cv loso` and `train`; docs/PIPELINES.md, "New
/// users").
#[derive(Debug, Clone, clap::Args)]
pub struct UserCalibrationArgs {
    /// With a short per-user calibration: the first SECONDS of each recording of the user's
    /// first cycle (one per gesture) calibrate the model. In `study --cv loso` the held-out
    /// subject is calibrated so and tested on its other recordings; in `study --cv
    /// transfer` each test subject without cycles (the pilot's) is calibrated by the first
    /// SECONDS of each static hold and tested on the rest; in `train` the model is made for
    /// `wristemg calibrate` to adapt (GR with an LDA pipeline only).
    #[arg(long, value_name = "SECONDS")]
    pub calibration_s: Option<f64>,
    /// What the calibration does, comma separated: `rotate` (armband rotation correction),
    /// `align` (also align the training subjects' channels), `norm` (per-subject
    /// re-normalisation of the features), `adapt` (LDA class means moved towards the user's,
    /// weight chosen on the training subjects) or `adapt=W`; `none` keeps only the split.
    #[arg(
        long,
        value_name = "STEPS",
        default_value = "rotate,norm,adapt",
        requires = "calibration_s"
    )]
    pub calibration_steps: String,
}
