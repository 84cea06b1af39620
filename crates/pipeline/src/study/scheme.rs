//! The cross-validation schemes the study runs, by name.

use crate::config::ChainConfig;
use crate::error::PipelineError;
use std::fmt;
use std::str::FromStr;
use wristemg_learn::CvScheme;

/// A cross-validation scheme's name: `shuffled<K>`, `blocked<K>` (K folds, 5 when omitted,
/// at least 2), `loco`, `sessions`, `loso`, `tasks` or `transfer`. Parsed case-insensitively; shown in
/// lower case with its K (`shuffled5`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum SchemeName {
    /// Instances shuffled into K folds (the paper's; test windows neighbour training ones).
    Shuffled(usize),
    /// K contiguous blocks per recording with a purge gap.
    Blocked(usize),
    /// Leave one cycle (or recording) out.
    Loco,
    /// Leave one session out.
    Sessions,
    /// Leave one subject out.
    Loso,
    /// Train on some tasks, test on others.
    Tasks,
    /// Train on one data set, test each subject of another ([`super::transfer`]).
    Transfer,
}

/// Folds of the `shuffled` and `blocked` schemes when the name gives no K.
pub const DEFAULT_FOLDS: usize = 5;

impl FromStr for SchemeName {
    type Err = PipelineError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let bad = || PipelineError::Setting {
            name: "cross-validation scheme",
            value: s.into(),
            expected: "shuffled<K> or blocked<K> (K folds, 2 or more), loco, sessions, loso, \
                       tasks or transfer"
                .into(),
        };
        let l = s.trim().to_ascii_lowercase();
        let k_of = |rest: &str| -> Result<usize, PipelineError> {
            if rest.is_empty() {
                return Ok(DEFAULT_FOLDS);
            }
            match rest.parse::<usize>() {
                Ok(k) if k >= 2 => Ok(k),
                _ => Err(bad()),
            }
        };
        if let Some(rest) = l.strip_prefix("shuffled") {
            return Ok(SchemeName::Shuffled(k_of(rest)?));
        }
        if let Some(rest) = l.strip_prefix("blocked") {
            return Ok(SchemeName::Blocked(k_of(rest)?));
        }
        match l.as_str() {
            "loco" => Ok(SchemeName::Loco),
            "sessions" => Ok(SchemeName::Sessions),
            "loso" => Ok(SchemeName::Loso),
            "tasks" => Ok(SchemeName::Tasks),
            "transfer" => Ok(SchemeName::Transfer),
            _ => Err(bad()),
        }
    }
}

impl fmt::Display for SchemeName {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let s = match self {
            SchemeName::Shuffled(k) => format!("shuffled{k}"),
            SchemeName::Blocked(k) => format!("blocked{k}"),
            SchemeName::Loco => "loco".into(),
            SchemeName::Sessions => "sessions".into(),
            SchemeName::Loso => "loso".into(),
            SchemeName::Tasks => "tasks".into(),
            SchemeName::Transfer => "transfer".into(),
        };
        f.pad(&s)
    }
}

/// A cross-validation scheme ready to form folds.
#[derive(Debug, Clone, PartialEq)]
pub struct SchemeSpec {
    /// Its name.
    pub name: SchemeName,
    /// The scheme.
    pub scheme: CvScheme,
    /// Whether folds are formed within each subject (all but `loso`).
    pub per_subject: bool,
    /// `loso` only: the short per-user calibration taken from each held-out subject before
    /// its test ([`super::calibrated`]); `None` for every other scheme.
    pub calibration: Option<super::calibrated::UserCalibration>,
    /// `transfer` only: the two data sets' sides and shared classes
    /// ([`super::transfer::merge_for_transfer`]); `None` for every other scheme.
    pub transfer: Option<super::transfer::TransferSpec>,
}

impl SchemeSpec {
    /// The scheme `name` under the chain settings `cfg`: the `blocked` purge gap is the
    /// feature window + 50 samples (the reference's); `shuffled` uses `seed`; `tasks` trains
    /// on `train_tasks` and tests on `test_tasks` (an error when either list is empty).
    pub fn new(
        name: SchemeName,
        cfg: &ChainConfig,
        seed: u64,
        train_tasks: &[String],
        test_tasks: &[String],
    ) -> Result<Self, PipelineError> {
        let (scheme, per_subject) = match name {
            SchemeName::Shuffled(k) => (CvScheme::Shuffled { k, seed }, true),
            SchemeName::Blocked(k) => (
                CvScheme::Blocked {
                    k,
                    purge: cfg.features.window + 50,
                },
                true,
            ),
            SchemeName::Loco => (CvScheme::LeaveOneCycleOut, true),
            SchemeName::Sessions => (CvScheme::Sessions, true),
            SchemeName::Loso => (CvScheme::LeaveOneSubjectOut, false),
            // The folds come from the transfer's sides (`transfer::transfer_folds`); the
            // learn crate's scheme is not used.
            SchemeName::Transfer => (CvScheme::LeaveOneSubjectOut, false),
            SchemeName::Tasks => {
                if train_tasks.is_empty() || test_tasks.is_empty() {
                    return Err(PipelineError::Setting {
                        name: "cross-validation scheme",
                        value: name.to_string(),
                        expected: format!(
                            "a list of training tasks and a list of test tasks (got {} and {})",
                            train_tasks.len(),
                            test_tasks.len()
                        ),
                    });
                }
                (
                    CvScheme::Tasks {
                        train: train_tasks.to_vec(),
                        test: test_tasks.to_vec(),
                    },
                    true,
                )
            }
        };
        Ok(Self {
            name,
            scheme,
            per_subject,
            calibration: None,
            transfer: None,
        })
    }

    /// [`SchemeSpec::new`] of the scheme named `s` (see [`SchemeName`]).
    pub fn parse(
        s: &str,
        cfg: &ChainConfig,
        seed: u64,
        train_tasks: &[String],
        test_tasks: &[String],
    ) -> Result<Self, PipelineError> {
        Self::new(s.parse()?, cfg, seed, train_tasks, test_tasks)
    }

    /// The scheme's name as results show it: the name, and for a calibrated `loso` its
    /// calibration (`loso+cal2s[rotate,norm,adapt]`, `transfer+cal3s[norm]`).
    pub fn label(&self) -> String {
        match &self.calibration {
            Some(c) => format!("{}{}", self.name, c.describe()),
            None => self.name.to_string(),
        }
    }

    /// True for the schemes whose test instances never neighbour a training window of the
    /// same recording in time (everything but `shuffled`).
    pub fn leakage_free(&self) -> bool {
        !matches!(self.scheme, CvScheme::Shuffled { .. })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip_and_bad_names_name_the_value() {
        for (s, n) in [
            ("shuffled5", SchemeName::Shuffled(5)),
            ("Blocked", SchemeName::Blocked(5)),
            ("blocked10", SchemeName::Blocked(10)),
            ("loso", SchemeName::Loso),
        ] {
            assert_eq!(s.parse::<SchemeName>().unwrap(), n);
        }
        assert_eq!(SchemeName::Blocked(10).to_string(), "blocked10");
        for bad in ["shuffled1", "blockedx", "kfold"] {
            let e = bad.parse::<SchemeName>().unwrap_err().to_string();
            assert!(e.contains(bad) && !e.contains("--"), "{e}");
        }
        let cfg = ChainConfig::reference();
        let e = SchemeSpec::new(SchemeName::Tasks, &cfg, 0, &[], &["dynamic".into()])
            .unwrap_err()
            .to_string();
        assert!(e.contains("tasks") && !e.contains("--"), "{e}");
    }
}
