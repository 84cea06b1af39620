//! Reading recordings for the chain: the format reader, then the labels asked for.
//!
//! Every command that reads recordings (the study, training, prediction, the real-time
//! replay, `inspect`) reads through a [`ReadSpec`], so a label choice such as
//! [`LabelChoice::Onset`] means the same thing everywhere.
//!
//! ```
//! use wristemg_pipeline::{ChainConfig, LabelChoice, ReadSpec};
//! let dir = tempfile::tempdir().unwrap();
//! std::fs::write(dir.path().join("a.csv"), "time,emg1,label\n0,1,rest\n0.005,3,wf\n").unwrap();
//! let spec = ReadSpec { labels: LabelChoice::Onset, ..ReadSpec::default() };
//! let ds = spec.read_dataset(dir.path(), &ChainConfig::reference().preprocess).unwrap();
//! // A generic CSV has no protocol timing: its stored labels are kept.
//! assert_eq!(ds.recordings[0].labels.source, wristemg_core::LabelSource::Stored);
//! ```

use crate::config::PreprocessConfig;
use crate::error::PipelineError;
use crate::labels::relabel_onset;
use std::path::{Path, PathBuf};
use wristemg_core::{Dataset, Recording};
use wristemg_io::{IoError, ReadOptions};

/// Where the gesture labels of the pilot logger's `dynamic` and `mvc*` recordings come from.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Hash)]
pub enum LabelChoice {
    /// As the reader gives them: the protocol's equal fifths and thirds (the authors'
    /// convention), or whatever labels the file stores.
    #[default]
    Protocol,
    /// Onset detection on the EMG envelope ([`crate::labels::relabel_onset`]); recordings
    /// whose active segments do not fit the protocol keep the reader's labels and get a
    /// quirk saying why.
    Onset,
}

/// How to read recordings: the reader's options and the label choice.
#[derive(Debug, Clone, Default)]
pub struct ReadSpec {
    /// The reader's options (format, repeated rows, column mapping, ...).
    pub options: ReadOptions,
    /// Which labels to use.
    pub labels: LabelChoice,
}

/// Why recordings could not be read.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ReadError {
    /// The reader refused the file or folder.
    #[error("reading {}", path.display())]
    Read {
        /// What was read.
        path: PathBuf,
        /// The reader's error (names the file and the line or element).
        #[source]
        source: IoError,
    },
    /// Relabelling a recording failed.
    #[error("labelling {}", path.display())]
    Label {
        /// The recording.
        path: PathBuf,
        /// Why.
        #[source]
        source: PipelineError,
    },
}

impl ReadSpec {
    /// Reads a file or a folder into a data set and applies the label choice to every
    /// recording; `pre` gives the envelope low-pass of onset detection.
    pub fn read_dataset(&self, path: &Path, pre: &PreprocessConfig) -> Result<Dataset, ReadError> {
        let mut ds =
            wristemg_io::read_path(path, &self.options).map_err(|source| ReadError::Read {
                path: path.to_path_buf(),
                source,
            })?;
        for r in &mut ds.recordings {
            self.relabel(r, pre)?;
        }
        Ok(ds)
    }

    /// Reads one recording file and applies the label choice.
    pub fn read_recording(
        &self,
        path: &Path,
        pre: &PreprocessConfig,
    ) -> Result<Recording, ReadError> {
        let mut rec =
            wristemg_io::read_recording(path, &self.options).map_err(|source| ReadError::Read {
                path: path.to_path_buf(),
                source,
            })?;
        self.relabel(&mut rec, pre)?;
        Ok(rec)
    }

    /// Applies the label choice to a recording already read.
    pub fn relabel(&self, rec: &mut Recording, pre: &PreprocessConfig) -> Result<(), ReadError> {
        match self.labels {
            LabelChoice::Protocol => Ok(()),
            LabelChoice::Onset => {
                relabel_onset(rec, pre)
                    .map(|_| ())
                    .map_err(|source| ReadError::Label {
                        path: rec.meta.source.clone(),
                        source,
                    })
            }
        }
    }
}
