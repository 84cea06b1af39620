//! Option groups shared by several subcommands.

use anyhow::{Context, Result};
use std::path::Path;
use wristemg_core::Dataset;
use wristemg_io::{Format, ReadOptions};

/// How to read recordings: shared by `inspect`, `study`, `train`, `predict` and `run`.
#[derive(clap::Args, Debug, Clone)]
pub struct ReadArgs {
    /// Input format; recognised from the file or folder when not given.
    /// One of: pilot-csv, myo-dat, mat, generic-csv, wemg.
    #[arg(long, value_name = "FORMAT")]
    pub format: Option<String>,
    /// Drop the logger's sample-and-hold repeated rows (rows whose 8 EMG values equal the
    /// previous row's). They are kept by default and reported by `inspect`.
    #[arg(long)]
    pub drop_repeated: bool,
    /// Column mapping for generic CSV files, e.g.
    /// `time=t,emg=ch*,force=F,label=gesture,rate=200,unit=counts` (time in seconds, rate in
    /// Hz within 1..=100000; `unit` is the EMG's stored unit: `counts` kept as Myo counts,
    /// `fraction` of full scale multiplied by 128, `unknown` by default).
    #[arg(long, value_name = "MAP")]
    pub columns: Option<String>,
    /// Labels of the pilot logger's `dynamic` and `mvc*` recordings: `protocol` (equal
    /// fifths / thirds, the authors' convention) or `onset` (onset detection on the EMG
    /// envelope; recordings whose segments do not fit the protocol keep the protocol labels
    /// and report a quirk).
    #[arg(long, default_value = "protocol", value_parser = ["protocol", "onset"])]
    pub labels: String,
}

impl ReadArgs {
    /// The reader options these flags describe.
    pub fn options(&self) -> Result<ReadOptions> {
        let mut o = ReadOptions::default();
        if let Some(f) = &self.format {
            o.format = Some(
                f.parse::<Format>()
                    .with_context(|| format!("--format {f}"))?,
            );
        }
        o.drop_repeated = self.drop_repeated;
        if let Some(c) = &self.columns {
            o.columns = Some(c.parse().with_context(|| format!("--columns {c}"))?);
        }
        Ok(o)
    }

    /// Reads a file or a folder.
    pub fn read(&self, path: &Path) -> Result<Dataset> {
        let opts = self.options()?;
        let mut ds = wristemg_io::read_path(path, &opts)
            .with_context(|| format!("reading {}", path.display()))?;
        if self.labels == "onset" {
            for r in &mut ds.recordings {
                wristemg_pipeline::labels::relabel_onset(r)
                    .with_context(|| format!("labelling {}", r.meta.source.display()))?;
            }
        }
        Ok(ds)
    }
}
