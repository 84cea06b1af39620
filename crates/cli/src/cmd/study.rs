//! `wristemg study`: the paper's channel study (metric against the number of channels).

use super::chain_args::{ChainArgs, SelectArgs, parse_counts};
use super::read_args::ReadArgs;
use anyhow::{Context, Result, bail};
use std::io::Write;
use std::path::PathBuf;
use wristemg_pipeline::config::{Classifier, Pipeline, Signal};
use wristemg_pipeline::{
    ChainConfig, ChannelList, ChannelSet, FeatureCache, Metric, SchemeName, SchemeSpec, StudyData,
    StudyOptions, StudyResult, Task, TransferSpec, UserCalibration, merge_for_transfer,
    run_study_with_cache,
};

/// The chain rate and instance stride of one side of a transfer (its first recording's).
fn side_rate(data: &StudyData, t: &TransferSpec, test: bool) -> String {
    data.preps
        .iter()
        .enumerate()
        .find(|(_, p)| t.test_subjects.iter().any(|s| **s == *p.subject) == test)
        .map_or("-".into(), |(i, p)| {
            format!("{} Hz, instance stride {}", p.rate_hz, data.strides[i])
        })
}

/// Arguments of `wristemg study`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// A data-set folder or file.
    pub data: PathBuf,
    #[command(flatten)]
    pub select: SelectArgs,
    /// Cross-validation schemes, comma separated: shuffled5 (the paper's: samples shuffled
    /// into 5 folds, optimistic), blocked5 (5 contiguous blocks per recording, purge gap of
    /// window + 50 samples), loco (leave one cycle / recording out), sessions, loso (leave one
    /// subject out), tasks (--train-tasks / --test-tasks), transfer (train on every subject
    /// of DATA, test each subject of --test-data). Default: shuffled5 and blocked5 side by
    /// side.
    #[arg(long, value_delimiter = ',', default_value = "shuffled5,blocked5")]
    pub cv: Vec<String>,
    /// The test data set of `--cv transfer` (e.g. the pilot recordings when DATA is the Myo
    /// data set): the gesture classes both hold, matched by name, are used; MVC recordings
    /// are left out on both sides. The selection flags (--subjects, --exclude) apply to
    /// both.
    #[arg(long, value_name = "DIR")]
    pub test_data: Option<PathBuf>,
    /// `--cv transfer`: run even when the two data sets reach the chain at different rates
    /// (refused by default: the feature windows would span different times).
    #[arg(long, requires = "test_data")]
    pub allow_rate_mismatch: bool,
    /// Channel counts (top-k of the mRMR ranking): a range like 1..8 or a list. A count
    /// above the recordings' channels is an error. Default: 1 to the recordings' channel
    /// count, at most 8.
    #[arg(long, value_name = "COUNTS")]
    pub channels: Option<String>,
    /// Fixed channel sets (1-based) evaluated beside the top-k sets, `;` separated; `''` for
    /// none. A set naming a channel the recordings do not have is an error. Default: the
    /// paper's 2,5,8, on recordings with at least 8 channels.
    #[arg(long, value_name = "SETS")]
    pub fixed: Option<String>,
    /// Also evaluate every channel subset (slow: 2^K - 1 subsets per fold).
    #[arg(long)]
    pub exhaustive: bool,
    /// Read each fold's training rows from the feature cache a block at a time instead of
    /// copying them into a matrix (for folds whose matrix would exceed 1 MiB): less peak
    /// memory, slower (the same results; docs/PERFORMANCE.md, thirteenth round).
    #[arg(long)]
    pub low_memory: bool,
    #[command(flatten)]
    pub calibration: super::chain_args::UserCalibrationArgs,
    /// Seed of the shuffled folds.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Write the results as JSON (schema in the README).
    #[arg(long, value_name = "OUT")]
    pub json: Option<PathBuf>,
    /// Write the per-subject table as CSV.
    #[arg(long, value_name = "OUT")]
    pub csv: Option<PathBuf>,
    /// Draw the metric against the number of channels as a figure, SVG or PNG by the
    /// extension: a line per subject and their mean, a column per scheme (the paper's
    /// Figure 4; FE: MdAPE and RMSE rows).
    #[arg(long, value_name = "OUT.svg|OUT.png")]
    pub plot: Option<PathBuf>,
    /// Write the HTML report of the study into this folder (as `wristemg report`).
    #[arg(long, value_name = "DIR")]
    pub report: Option<PathBuf>,
    #[command(flatten)]
    pub quiet: super::progress::QuietArg,
    #[command(flatten)]
    pub chain: ChainArgs,
    #[command(flatten)]
    pub read: ReadArgs,
}

/// Runs the subcommand.
pub fn run(args: Args) -> Result<()> {
    let task = args.select.task()?;
    let cfg = args.chain.config(task)?;
    wristemg_pipeline::start_worker_threads()?;
    if let Some(p) = &args.plot {
        wristemg_report::ImageFormat::from_path(p)?;
    }
    let transfer_asked = args
        .cv
        .iter()
        .any(|n| n.trim().eq_ignore_ascii_case("transfer"));
    if transfer_asked && args.cv.len() > 1 {
        bail!(
            "--cv {}: transfer runs alone (its data are two data sets merged), give it as \
             the only scheme",
            args.cv.join(",")
        );
    }
    let mut ds = args
        .read
        .read(&args.data, &cfg.preprocess)
        .with_context(|| format!("reading {}", args.data.display()))?;
    let mut transfer = None;
    match (&args.test_data, transfer_asked) {
        (Some(t), true) => {
            let test = args
                .read
                .read(t, &cfg.preprocess)
                .with_context(|| format!("--test-data {}", t.display()))?;
            let (merged, mut spec) = merge_for_transfer(
                ds,
                test,
                &args.data.display().to_string(),
                &t.display().to_string(),
            )
            .with_context(|| format!("--cv transfer --test-data {}", t.display()))?;
            spec.allow_rate_mismatch = args.allow_rate_mismatch;
            ds = merged;
            transfer = Some(spec);
        }
        (None, true) => bail!("--cv transfer needs --test-data DIR (the data set to test on)"),
        (Some(t), false) => bail!(
            "--test-data {}: a test data set is for --cv transfer, not --cv {}",
            t.display(),
            args.cv.join(",")
        ),
        (None, false) => {}
    }
    let data = StudyData::build(&ds, &cfg, &args.select.selection()?)
        .with_context(|| format!("preparing {}", args.data.display()))?;
    // From here the study works on the prepared envelopes alone: the recordings as read are
    // not held through it (they count against its peak memory, docs/PERFORMANCE.md).
    drop(ds);
    if let Some(t) = &transfer {
        wristemg_pipeline::study::transfer::check_rates(t, &data).context(
            "--cv transfer (--target-rate-hz HZ sets the chain's rate; --allow-rate-mismatch \
             runs anyway, to measure the mismatch)",
        )?;
    }
    let counts = match &args.channels {
        Some(c) => {
            let counts = parse_counts(c)?;
            if let Some(k) = counts.iter().find(|&&k| k > data.channels) {
                anyhow::bail!(
                    "--channels {c}: a count of {k} channels, but the recordings have {} \
                     (counts 1 to {})",
                    data.channels,
                    data.channels
                );
            }
            counts
        }
        None => (1..=data.channels.min(8)).collect(),
    };
    let mut fixed = Vec::new();
    let sets = match &args.fixed {
        Some(s) => s.as_str(),
        None if data.channels >= 8 => "2,5,8",
        None => "",
    };
    for set in sets.split(';').filter(|s| !s.trim().is_empty()) {
        let list: Vec<usize> = set
            .split(',')
            .map(|c| c.trim().parse::<usize>())
            .collect::<Result<_, _>>()
            .with_context(|| format!("--fixed {set}"))?;
        fixed.push(super::chain_args::parse_channels(&list)?);
    }
    // Every scheme is checked before the features are computed, so a wrong name fails fast.
    let mut schemes = Vec::new();
    for name in &args.cv {
        let mut scheme = cv_scheme(name, &cfg, args.seed, &args.select)?;
        scheme.transfer = transfer.clone();
        if let Some(secs) = args.calibration.calibration_s {
            if !matches!(scheme.name, SchemeName::Loso | SchemeName::Transfer) {
                anyhow::bail!("--calibration-s is for --cv loso or transfer, not {name}");
            }
            scheme.calibration = Some(
                UserCalibration::parse(secs, &args.calibration.calibration_steps)
                    .context("--calibration-s / --calibration-steps")?,
            );
        }
        schemes.push((name, scheme));
    }
    let mut results = Vec::new();
    let bar = super::progress::Bar::new(args.quiet);
    // The window features of every instance, computed once for all the schemes.
    let mut cache = FeatureCache::build(&cfg, &data)
        .with_context(|| format!("computing the features of {}", args.data.display()))?;
    if args.low_memory {
        cache = cache.streaming_folds_above(wristemg_pipeline::study::STREAM_ABOVE);
    }
    for (name, scheme) in schemes {
        let opts = StudyOptions {
            task,
            scheme,
            counts: counts.clone(),
            fixed: fixed.clone(),
            exhaustive: args.exhaustive,
        };
        let r = run_study_with_cache(&cfg, &data, &cache, &opts, &bar)
            .with_context(|| format!("study under {name}"))?;
        results.push(r);
    }
    bar.finish();
    let mut out = std::io::stdout().lock();
    let mut text = render(&results, task, &args.data.display().to_string());
    if cfg.pipeline != Pipeline::Paper {
        if task == Task::Gr && cfg.model.classifier == Classifier::Lda {
            text = text.replacen("(KNN k=10)", "(LDA)", 1);
        }
        if task == Task::Fe && cfg.model.regressor == wristemg_pipeline::config::Regressor::Ridge {
            let what = if cfg.model.ridge_degree == 2 {
                "(quadratic ridge)"
            } else {
                "(linear ridge)"
            };
            text = text.replacen("(regression tree)", what, 1);
        }
        text = format!(
            "pipeline {}: {} signal, {:?} features over {} samples at {} Hz\n{text}",
            cfg.pipeline,
            match cfg.preprocess.signal {
                Signal::Raw => "raw",
                Signal::Envelope => "envelope",
            },
            cfg.features.set,
            cfg.features.window,
            cfg.preprocess.target_rate_hz
        );
    }
    if let Some(t) = &transfer {
        let test_norm = if cfg.preprocess.norm_source == wristemg_pipeline::NormSource::None {
            "none"
        } else if args.calibration.calibration_s.is_some() {
            "its calibration part only"
        } else {
            "its own recordings (no labels; as loso normalises its left-out subject)"
        };
        text = format!(
            "{}\nat the features: training side {}, test side {}; each test subject's \
             normalisation: {test_norm}\n{text}",
            t.describe(),
            side_rate(&data, t, false),
            side_rate(&data, t, true)
        );
    }
    write!(out, "{text}")?;
    for r in &results {
        for sr in &r.per_subject {
            if let Some(c) = &sr.calibration {
                writeln!(out, "calibration {} {}: {c}", r.cv, sr.subject)?;
            }
        }
    }
    if let Some(p) = &args.json {
        let mut doc = to_json(&results)?;
        doc["settings"] = serde_json::to_value(&cfg)?;
        // The pipeline's name, also for `paper` (which the settings leave out).
        doc["settings"]["pipeline"] = cfg.pipeline.name().into();
        if let Some(t) = &transfer {
            let names = |v: &[wristemg_core::Gesture]| -> Vec<&str> {
                v.iter().map(|g| g.name()).collect()
            };
            doc["transfer"] = serde_json::json!({
                "train_data": t.train_name,
                "test_data": t.test_name,
                "test_subjects": t.test_subjects,
                "classes": names(&t.classes),
                "train_only_classes": names(&t.train_only),
                "test_only_classes": names(&t.test_only),
                "mvc_recordings_left_out": [t.mvc_left_out.0, t.mvc_left_out.1],
            });
        }
        std::fs::write(p, serde_json::to_string_pretty(&doc)?)
            .with_context(|| format!("writing {}", p.display()))?;
    }
    if let Some(p) = &args.csv {
        write_csv(&results, p)?;
    }
    if let Some(p) = &args.plot {
        let fig = wristemg_report::channel_figure(&results, p)?;
        writeln!(
            out,
            "wrote {} ({} panels: {})",
            p.display(),
            fig.panels.len(),
            fig.panels
                .iter()
                .map(|f| format!("{}, {}", f.title, f.metric))
                .collect::<Vec<_>>()
                .join("; ")
        )?;
    }
    if let Some(dir) = &args.report {
        let settings = Some(serde_json::to_value(&cfg)?);
        let source = args.data.display().to_string();
        let page = super::report::write_report(&results, settings, &source, dir)?;
        writeln!(out, "wrote {}", page.display())?;
    }
    Ok(())
}

/// The scheme named by `--cv NAME` (shared with `train`); the library names the wrong value,
/// this adds the flags.
pub fn cv_scheme(
    name: &str,
    cfg: &ChainConfig,
    seed: u64,
    select: &SelectArgs,
) -> Result<SchemeSpec> {
    let n: SchemeName = name.parse().with_context(|| format!("--cv {name}"))?;
    if n == SchemeName::Tasks && (select.train_tasks.is_empty() || select.test_tasks.is_empty()) {
        anyhow::bail!("--cv {name}: the tasks scheme needs --train-tasks and --test-tasks");
    }
    SchemeSpec::new(n, cfg, seed, &select.train_tasks, &select.test_tasks)
        .with_context(|| format!("--cv {name}"))
}

/// What the study JSON's less obvious fields mean; written into the document as `notes`
/// (FORMATS.md has the whole schema).
pub const JSON_NOTES: [(&str, &str); 6] = [
    (
        "units",
        "GR metrics (mean_by_k, fixed, by_set, best_subsets) are accuracies as fractions in \
         [0, 1]; FE metrics are {rmse, mdape, r2}: RMSE in units of the recording's \
         95th-percentile force above its minimum, MdAPE in percent, R^2 without unit",
    ),
    (
        "channels",
        "channel numbers are 1-based, as the armband is labelled; a key \"3\" is the top 3 \
         channels of each fold's mRMR ranking, a key \"{2,5,8}\" a fixed set",
    ),
    (
        "ranking.order",
        "mRMR ranking: channels (1-based), best first",
    ),
    (
        "ranking.scores",
        "normalised mRMR score of channel 1, 2, ..., K in channel order (not in order's \
         order), summing to 1; ranking.scores_in_order holds them in order's order",
    ),
    (
        "ranking.relevance",
        "mutual information of channel 1, 2, ..., K with the target, nats, in channel order",
    ),
    (
        "best_subsets",
        "with --exhaustive: per subset size k, the one fixed set of k channels that scores best \
         over all folds (chosen on the test folds, so optimistic); the top-k keys rank channels \
         again in each fold's training part, so their channels can differ between folds and \
         their metric from the best subset's",
    ),
];

/// The JSON document: the first scheme's result at the top level (`task`, `cv`, `mean_by_k`,
/// `per_subject`, `ranking`, ...), every scheme's under `schemes`, and [`JSON_NOTES`] under
/// `notes`.
pub fn to_json(results: &[StudyResult]) -> Result<serde_json::Value> {
    let mut doc = serde_json::to_value(&results[0])?;
    doc["schemes"] = serde_json::to_value(results)?;
    doc["notes"] = JSON_NOTES
        .iter()
        .map(|(k, v)| ((*k).to_string(), serde_json::Value::from(*v)))
        .collect::<serde_json::Map<_, _>>()
        .into();
    Ok(doc)
}

fn cell(m: Option<&Metric>, fe_rmse: bool) -> String {
    match m {
        Some(Metric::Accuracy(a)) => format!("{:6.1}", 100.0 * a),
        Some(Metric::Force { rmse, mdape, .. }) => {
            if fe_rmse {
                format!("{rmse:6.3}")
            } else {
                format!("{mdape:6.1}")
            }
        }
        None => format!("{:>6}", "-"),
    }
}

/// 1-based channel numbers, space separated (`2 5 8`).
pub fn channel_numbers(one_based: &[usize]) -> String {
    one_based
        .iter()
        .map(|c| c.to_string())
        .collect::<Vec<_>>()
        .join(" ")
}

/// The paper-style table: metric against channel count, one row per scheme.
pub fn render(results: &[StudyResult], task: Task, data: &str) -> String {
    let mut s = String::new();
    let Some(first) = results.first() else {
        return s;
    };
    // Top-k counts in increasing order (the map's own order), then the fixed sets.
    let ks: Vec<usize> = first.mean_by_k.keys().copied().collect();
    let fixed: Vec<ChannelList> = first.fixed.keys().cloned().collect();
    s += &format!(
        "{} study on {data}: {} subject{}, {} recordings, {} instances (stride {}), envelope \
         {}, normalisation from {}\n",
        match task {
            Task::Gr => "Gesture recognition (KNN k=10)",
            Task::Fe => "Force estimation (regression tree)",
        },
        first.data.subjects,
        if first.data.subjects == 1 { "" } else { "s" },
        first.data.recordings,
        first.data.instances,
        first.data.stride,
        first.envelope,
        first.data.normalisation
    );
    let rows: Vec<(&str, bool)> = match task {
        Task::Gr => vec![("accuracy %", false)],
        Task::Fe => vec![("MdAPE %", false), ("RMSE", true)],
    };
    let shuffled = results.iter().any(|r| !r.leakage_free);
    s += &format!("{:<24}", "scheme / channels");
    for k in &ks {
        s += &format!(" {:>6}", format!("{k} ch"));
    }
    for f in &fixed {
        s += &format!(" {:>8}", f);
    }
    s += "\n";
    for r in results {
        for (label, rm) in &rows {
            let name = format!(
                "{} {}{}",
                r.cv,
                label,
                if r.leakage_free { "" } else { " *" }
            );
            s += &format!("{name:<24}");
            for k in &ks {
                s += &format!(" {}", cell(r.mean_by_k.get(k), *rm));
            }
            for f in &fixed {
                s += &format!("   {}", cell(r.fixed.get(f), *rm));
            }
            s += "\n";
        }
    }
    s += "(N ch: the N best channels of each fold's mRMR ranking; {..}: a fixed set, 1-based)\n";
    if task == Task::Fe {
        s += "(RMSE in units of each recording's 95th-percentile force above its minimum)\n";
    }
    if shuffled {
        s += "(* samples shuffled across folds: neighbouring windows leak between train and \
              test)\n";
    }
    s += &format!(
        "PCA components kept ({}): {}\n",
        first.cv,
        ks.iter()
            .map(|&k| ChannelSet::TopK(k))
            .chain(fixed.iter().cloned().map(ChannelSet::Fixed))
            .map(|set| format!(
                "{}:{:.1}",
                match &set {
                    ChannelSet::TopK(k) => format!("{k} ch"),
                    ChannelSet::Fixed(f) => f.to_string(),
                },
                first.pca_components.get(&set).copied().unwrap_or(0.0)
            ))
            .collect::<Vec<_>>()
            .join(", ")
    );
    s += &format!(
        "mRMR ranking, pooled over subjects (channels, best first): {}\n",
        channel_numbers(&first.ranking.order)
    );
    s += &format!(
        "per subject ({}): subject, mRMR ranking (best first), {} by number of channels\n",
        first.cv, rows[0].0
    );
    for p in &first.per_subject {
        s += &format!(
            "  {:<10} {:<17}",
            p.subject,
            channel_numbers(&p.ranking.order)
        );
        for &k in &ks {
            s += &format!(" {}", cell(p.by_set.get(&ChannelSet::TopK(k)), false));
        }
        for f in &fixed {
            s += &format!(
                "   {}",
                cell(p.by_set.get(&ChannelSet::Fixed(f.clone())), false)
            );
        }
        s += "\n";
    }
    if first.per_subject.iter().any(|p| !p.best_subsets.is_empty()) {
        s += &format!(
            "best channel subset of each size ({}, exhaustive search): subject, size: channels \
             {}\n",
            first.cv, rows[0].0
        );
        for p in &first.per_subject {
            s += &format!("  {:<10}", p.subject);
            for b in &p.best_subsets {
                s += &format!(
                    "  {}: {} {}",
                    b.k,
                    channel_numbers(&b.channels),
                    cell(Some(&b.metric), false).trim()
                );
            }
            s += "\n";
        }
        s += "(a best subset is one fixed set chosen on the test folds' results, so it is \
              optimistic; the N ch columns rank the channels again in each fold's training part, \
              so their channels can differ between folds and their score from the best subset's)\n";
    }
    s
}

/// The CSV's columns, in order (FORMATS.md documents each).
pub const CSV_COLUMNS: [&str; 11] = [
    "scheme",
    "leakage_free",
    "subject",
    "set_kind",
    "n_channels",
    "channels",
    "metric",
    "value",
    "unit",
    "pca_components",
    "test_instances",
];

/// The metrics of one result, as (metric name, value, unit) rows: percentages where the
/// metric is a share, RMSE in percent of the 95th-percentile force.
fn metric_rows(m: &Metric, balanced: Option<f64>) -> Vec<(&'static str, f64, &'static str)> {
    match *m {
        Metric::Accuracy(a) => {
            let mut v = vec![("accuracy_pct", 100.0 * a, "%")];
            if let Some(b) = balanced {
                v.push(("balanced_accuracy_pct", 100.0 * b, "%"));
            }
            v
        }
        Metric::Force { rmse, mdape, r2 } => vec![
            ("mdape_pct", mdape, "%"),
            ("rmse_pct_p95_force", 100.0 * rmse, "% of p95 force"),
            ("r2", r2, "1"),
        ],
    }
}

/// Writes the study in long form: one row per scheme, subject, channel set and metric.
fn write_csv(results: &[StudyResult], p: &std::path::Path) -> Result<()> {
    let mut w = csv::Writer::from_path(p).with_context(|| format!("writing {}", p.display()))?;
    w.write_record(CSV_COLUMNS)?;
    for r in results {
        for s in &r.per_subject {
            let mut row = |kind: &str,
                           channels: &[usize],
                           m: &Metric,
                           balanced: Option<f64>,
                           pc: Option<f64>|
             -> Result<()> {
                for (name, value, unit) in metric_rows(m, balanced) {
                    w.write_record([
                        r.cv.clone(),
                        r.leakage_free.to_string(),
                        s.subject.clone(),
                        kind.to_string(),
                        channels.len().to_string(),
                        channel_numbers(channels),
                        name.to_string(),
                        value.to_string(),
                        unit.to_string(),
                        pc.map_or(String::new(), |x| x.to_string()),
                        s.instances.to_string(),
                    ])?;
                }
                Ok(())
            };
            for (set, m) in &s.by_set {
                // A top-k set's channels are the subject's own ranking's top k (each fold
                // ranks again on its training part, so a fold may have used others).
                let (kind, channels): (&str, Vec<usize>) = match set {
                    ChannelSet::TopK(k) => {
                        ("top_k", s.ranking.order.iter().take(*k).copied().collect())
                    }
                    ChannelSet::Fixed(f) => ("fixed", f.channels().iter().map(|c| c + 1).collect()),
                };
                row(
                    kind,
                    &channels,
                    m,
                    s.balanced_by_set.get(set).copied(),
                    s.pca_components.get(set).copied(),
                )?;
            }
            for b in &s.best_subsets {
                row("best_subset", &b.channels, &b.metric, None, None)?;
            }
        }
    }
    w.flush()?;
    Ok(())
}
