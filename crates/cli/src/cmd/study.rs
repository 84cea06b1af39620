//! `wristemg study`: the paper's channel study (metric against the number of channels).

use super::chain_args::{ChainArgs, SelectArgs, parse_counts};
use super::read_args::ReadArgs;
use anyhow::{Context, Result};
use std::io::Write;
use std::path::PathBuf;
use wristemg_pipeline::{
    ChainConfig, ChannelList, ChannelSet, Metric, SchemeName, SchemeSpec, StudyData, StudyOptions,
    StudyResult, Task, run_study,
};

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
    /// subject out), tasks (--train-tasks / --test-tasks). Default: shuffled5 and blocked5
    /// side by side.
    #[arg(long, value_delimiter = ',', default_value = "shuffled5,blocked5")]
    pub cv: Vec<String>,
    /// Channel counts (top-k of the mRMR ranking): a range like 1..8 or a list.
    #[arg(long, default_value = "1..8")]
    pub channels: String,
    /// Fixed channel sets (1-based) evaluated beside the top-k sets, `;` separated.
    #[arg(long, default_value = "2,5,8")]
    pub fixed: String,
    /// Also evaluate every channel subset (slow: 2^K - 1 subsets per fold).
    #[arg(long)]
    pub exhaustive: bool,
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
    pub chain: ChainArgs,
    #[command(flatten)]
    pub read: ReadArgs,
}

/// Runs the subcommand.
pub fn run(args: Args) -> Result<()> {
    let cfg = args.chain.config()?;
    if let Some(p) = &args.plot {
        wristemg_report::ImageFormat::from_path(p)?;
    }
    let task = args.select.task()?;
    let ds = args.read.read(&args.data, &cfg.preprocess)?;
    let data = StudyData::build(&ds, &cfg, &args.select.selection()?)
        .with_context(|| format!("preparing {}", args.data.display()))?;
    let counts = parse_counts(&args.channels)?;
    let mut fixed = Vec::new();
    for set in args.fixed.split(';').filter(|s| !s.trim().is_empty()) {
        let list: Vec<usize> = set
            .split(',')
            .map(|c| c.trim().parse::<usize>())
            .collect::<Result<_, _>>()
            .with_context(|| format!("--fixed {set}"))?;
        fixed.push(super::chain_args::parse_channels(&list)?);
    }
    let mut results = Vec::new();
    for name in &args.cv {
        let scheme = cv_scheme(name, &cfg, args.seed, &args.select)?;
        let opts = StudyOptions {
            task,
            scheme,
            counts: counts.clone(),
            fixed: fixed.clone(),
            exhaustive: args.exhaustive,
        };
        let r = run_study(&cfg, &data, &opts).with_context(|| format!("study under {name}"))?;
        results.push(r);
    }
    let mut out = std::io::stdout().lock();
    write!(
        out,
        "{}",
        render(&results, task, &args.data.display().to_string())
    )?;
    if let Some(p) = &args.json {
        let mut doc = to_json(&results)?;
        doc["settings"] = serde_json::to_value(&cfg)?;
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

/// The JSON document: the first scheme's result at the top level (`task`, `cv`, `mean_by_k`,
/// `per_subject`, `ranking`, ...) and every scheme's under `schemes`.
pub fn to_json(results: &[StudyResult]) -> Result<serde_json::Value> {
    let mut doc = serde_json::to_value(&results[0])?;
    doc["schemes"] = serde_json::to_value(results)?;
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
        "{} study on {data}: {} subjects, {} recordings, {} instances (stride {}), envelope {}, \
         normalisation from {}\n",
        match task {
            Task::Gr => "Gesture recognition (KNN k=10)",
            Task::Fe => "Force estimation (regression tree)",
        },
        first.data.subjects,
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
    s += &format!("{:<24}", "scheme / channels");
    for k in &ks {
        s += &format!(" {:>6}", format!("k={k}"));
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
    s += "(* samples shuffled across folds: neighbouring windows leak between train and test)\n";
    s += &format!(
        "PCA components ({}): {}\n",
        first.cv,
        ks.iter()
            .map(|&k| ChannelSet::TopK(k))
            .chain(fixed.iter().cloned().map(ChannelSet::Fixed))
            .map(|set| format!(
                "{set}:{:.1}",
                first.pca_components.get(&set).copied().unwrap_or(0.0)
            ))
            .collect::<Vec<_>>()
            .join(" ")
    );
    s += &format!(
        "mRMR ranking, pooled (1-based): {:?}\n",
        first.ranking.order
    );
    s += "per subject (first scheme): subject, ranking, metric by k\n";
    for p in &first.per_subject {
        s += &format!(
            "  {:<10} {:<26}",
            p.subject,
            format!("{:?}", p.ranking.order)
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
    s
}

fn write_csv(results: &[StudyResult], p: &std::path::Path) -> Result<()> {
    let mut w = csv::Writer::from_path(p).with_context(|| format!("writing {}", p.display()))?;
    w.write_record([
        "cv",
        "subject",
        "channels",
        "accuracy",
        "rmse",
        "mdape",
        "r2",
        "pca_components",
    ])?;
    for r in results {
        for s in &r.per_subject {
            for (set, m) in &s.by_set {
                let pc = s
                    .pca_components
                    .get(set)
                    .copied()
                    .unwrap_or(f64::NAN)
                    .to_string();
                let rec = match m {
                    Metric::Accuracy(a) => vec![
                        r.cv.clone(),
                        s.subject.clone(),
                        set.to_string(),
                        a.to_string(),
                        String::new(),
                        String::new(),
                        String::new(),
                        pc,
                    ],
                    Metric::Force { rmse, mdape, r2 } => vec![
                        r.cv.clone(),
                        s.subject.clone(),
                        set.to_string(),
                        String::new(),
                        rmse.to_string(),
                        mdape.to_string(),
                        r2.to_string(),
                        pc,
                    ],
                };
                w.write_record(rec)?;
            }
        }
    }
    w.flush()?;
    Ok(())
}
