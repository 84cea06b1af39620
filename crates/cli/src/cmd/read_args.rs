//! How to read recordings: the flags shared by every command that reads them, turned into
//! the library's [`ReadSpec`] (reader options and label choice).

use anyhow::{Context, Result};
use std::path::Path;
use wristemg_core::{Dataset, Recording};
use wristemg_io::{Format, ReadOptions};
use wristemg_pipeline::{LabelChoice, PreprocessConfig, ReadSpec, Selection};

/// The `--format` choice (the readers of `wristemg-io`).
#[derive(clap::ValueEnum, Debug, Clone, Copy, PartialEq, Eq)]
pub enum FormatArg {
    /// The acquisition logger's CSV (`dm_log_*.dat.csv`).
    PilotCsv,
    /// The Myo data set's raw int16 `.dat`.
    MyoDat,
    /// MATLAB 5.0 MAT-file.
    Mat,
    /// Generic CSV with a column mapping (`--columns`).
    GenericCsv,
    /// wristemg's own `.wemg`.
    Wemg,
    /// XDF from LabRecorder (Lab Streaming Layer).
    Xdf,
}

impl From<FormatArg> for Format {
    fn from(f: FormatArg) -> Self {
        match f {
            FormatArg::PilotCsv => Format::PilotCsv,
            FormatArg::MyoDat => Format::MyoDat,
            FormatArg::Mat => Format::Mat,
            FormatArg::GenericCsv => Format::GenericCsv,
            FormatArg::Wemg => Format::Wemg,
            FormatArg::Xdf => Format::Xdf,
        }
    }
}

/// The `--labels` choice.
#[derive(clap::ValueEnum, Debug, Clone, Copy, PartialEq, Eq)]
pub enum LabelsArg {
    /// Equal fifths / thirds, the authors' convention (or the labels the file stores).
    Protocol,
    /// Onset detection on the EMG envelope.
    Onset,
}

impl From<LabelsArg> for LabelChoice {
    fn from(a: LabelsArg) -> Self {
        match a {
            LabelsArg::Protocol => LabelChoice::Protocol,
            LabelsArg::Onset => LabelChoice::Onset,
        }
    }
}

impl From<LabelChoice> for LabelsArg {
    fn from(c: LabelChoice) -> Self {
        match c {
            LabelChoice::Protocol => LabelsArg::Protocol,
            LabelChoice::Onset => LabelsArg::Onset,
        }
    }
}

/// Which recordings of a data set to use, by name: shared by every command that reads a
/// data-set folder (`inspect`, `study`, `train`). Each value is a name or a glob pattern
/// (`*` any text, `?` one character, `[..]` a class), matched case-sensitively.
#[derive(clap::Args, Debug, Clone, Default)]
pub struct FilterArgs {
    /// Only these subjects, comma separated names or globs (e.g. `P1,P2` or `Male*`). A name
    /// that matches no subject is an error listing the data set's subjects.
    #[arg(long, value_delimiter = ',', value_name = "IDS")]
    pub subjects: Option<Vec<String>>,
    /// Only these sessions, comma separated names or globs (as `inspect` lists them).
    #[arg(long, value_delimiter = ',', value_name = "NAMES")]
    pub sessions: Option<Vec<String>>,
    /// Leave out recordings, comma separated names or globs matched against each recording's
    /// subject, file name and path (e.g. `P3` or `*dynamic*`); repeatable.
    #[arg(long, value_delimiter = ',', value_name = "PATTERNS")]
    pub exclude: Vec<String>,
}

impl FilterArgs {
    /// Copies these filters into a library selection.
    pub fn fill(&self, sel: &mut Selection) {
        sel.subjects = self.subjects.clone();
        sel.sessions = self.sessions.clone();
        sel.exclude = self.exclude.clone();
    }

    /// The selection of these filters alone.
    pub fn selection(&self) -> Selection {
        let mut s = Selection::default();
        self.fill(&mut s);
        s
    }
}

/// How to read recordings: shared by `inspect`, `study`, `train`, `predict`, `run` and
/// `bench`.
#[derive(clap::Args, Debug, Clone)]
pub struct ReadArgs {
    /// Input format; recognised from the file or folder when not given.
    #[arg(long, value_enum)]
    pub format: Option<FormatArg>,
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
    /// envelope, with the chain's envelope low-pass; recordings whose segments do not fit
    /// the protocol keep the protocol labels and report a quirk).
    #[arg(long, value_enum, default_value_t = LabelsArg::from(LabelChoice::default()))]
    pub labels: LabelsArg,
}

impl ReadArgs {
    /// The library's reading settings these flags describe.
    pub fn spec(&self) -> Result<ReadSpec> {
        let mut o = ReadOptions {
            format: self.format.map(Format::from),
            drop_repeated: self.drop_repeated,
            ..ReadOptions::default()
        };
        if let Some(c) = &self.columns {
            o.columns = Some(c.parse().with_context(|| format!("--columns {c}"))?);
        }
        Ok(ReadSpec {
            options: o,
            labels: self.labels.into(),
        })
    }

    /// Reads a file or a folder; `pre` is the chain's preprocessing (onset labels use its
    /// envelope low-pass).
    pub fn read(&self, path: &Path, pre: &PreprocessConfig) -> Result<Dataset> {
        Ok(self.spec()?.read_dataset(path, pre)?)
    }

    /// Reads one recording file (see [`ReadArgs::read`]).
    pub fn read_recording(&self, path: &Path, pre: &PreprocessConfig) -> Result<Recording> {
        Ok(self.spec()?.read_recording(path, pre)?)
    }
}
