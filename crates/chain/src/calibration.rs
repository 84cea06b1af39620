//! Calibration files: a new wearer's own normalisation constants, applied to a trained model
//! without retraining.
//!
//! The chain divides each channel's envelope by a constant (the 95th percentile of the
//! calibration envelopes, paper §3.1 "normalised to the 95th percentile of MVC"). A model keeps
//! the constants of its training subjects in [`crate::Fitted::scales`]. A [`Calibration`]
//! holds one constant per input channel computed from a short recording of the new wearer
//! (rest and MVC) with the same pre-processing; [`Calibration::apply`] replaces the model's
//! constants with those of the channels it uses and records which calibration it carries in
//! [`crate::Model::calibration`].
//!
//! File: JSON, `{"format":"wristemg-calibration","version":1, ...}` (fields of
//! [`Calibration`]).

use crate::config::PreprocessConfig;
use crate::model::Model;
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};
use std::path::Path;
use wristemg_core::EmgUnit;

/// Format tag of a calibration file.
pub const CALIBRATION_FORMAT: &str = "wristemg-calibration";
/// Version written.
pub const CALIBRATION_VERSION: u32 = 1;
/// Largest calibration file read, bytes.
pub const MAX_FILE_BYTES: u64 = 1 << 20;
/// Most channels.
pub const MAX_CHANNELS: usize = 1024;

/// A calibration file's content.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Calibration {
    /// [`CALIBRATION_FORMAT`].
    pub format: String,
    /// [`CALIBRATION_VERSION`].
    pub version: u32,
    /// The wearer.
    pub subject: String,
    /// The EMG unit of the recordings it was computed from.
    pub emg_unit: EmgUnit,
    /// The pre-processing the constants were computed with (must equal the model's).
    pub preprocess: PreprocessConfig,
    /// One constant per input channel (envelope units), channel 1 first.
    pub scales: Vec<f64>,
    /// The recordings it was computed from.
    pub sources: Vec<String>,
}

/// What a model records about the calibration applied to it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Applied {
    /// The calibration file.
    pub file: String,
    /// SHA-256 (hex) of its bytes.
    pub sha256: String,
    /// The wearer.
    pub subject: String,
    /// The model's constants before, per used channel.
    pub trained_scales: Vec<f64>,
}

fn err(path: &Path, field: &str, msg: String) -> String {
    format!(
        "calibration file {}: field '{field}': {msg}",
        path.display()
    )
}

impl Calibration {
    /// Writes the file (pretty JSON).
    pub fn save(&self, path: &Path) -> Result<(), String> {
        let json = serde_json::to_string_pretty(self).map_err(|e| e.to_string())?;
        std::fs::write(path, json + "\n").map_err(|e| format!("{}: {e}", path.display()))
    }

    /// Reads and checks a file; returns it with the SHA-256 of its bytes. Errors name the
    /// file and the field.
    pub fn load(path: &Path) -> Result<(Calibration, String), String> {
        let md = std::fs::metadata(path).map_err(|e| format!("{}: {e}", path.display()))?;
        if !md.is_file() || md.len() > MAX_FILE_BYTES {
            return Err(format!(
                "calibration file {}: expected a regular file of at most {MAX_FILE_BYTES} bytes",
                path.display()
            ));
        }
        let bytes = std::fs::read(path).map_err(|e| format!("{}: {e}", path.display()))?;
        let mut de = serde_json::Deserializer::from_slice(&bytes);
        let c: Calibration = serde_path_to_error::deserialize(&mut de)
            .map_err(|e| err(path, &e.path().to_string(), e.inner().to_string()))?;
        if c.format != CALIBRATION_FORMAT {
            return Err(err(
                path,
                "format",
                format!("'{}', expected '{CALIBRATION_FORMAT}'", c.format),
            ));
        }
        if c.version != CALIBRATION_VERSION {
            return Err(err(
                path,
                "version",
                format!("{}, expected {CALIBRATION_VERSION}", c.version),
            ));
        }
        if c.scales.is_empty() || c.scales.len() > MAX_CHANNELS {
            return Err(err(
                path,
                "scales",
                format!("{} values, expected 1..={MAX_CHANNELS}", c.scales.len()),
            ));
        }
        if let Some((i, v)) = c
            .scales
            .iter()
            .enumerate()
            .find(|(_, v)| !(v.is_finite() && **v > 0.0))
        {
            return Err(err(
                path,
                &format!("scales[{i}]"),
                format!("{v} is not a positive finite number"),
            ));
        }
        let sha: String = Sha256::digest(&bytes)
            .iter()
            .map(|b| format!("{b:02x}"))
            .collect();
        Ok((c, sha))
    }

    /// Replaces `model`'s normalisation constants with this calibration's for the channels
    /// the model uses, and records it in the model. Refuses a calibration of another channel
    /// count, EMG unit or pre-processing.
    pub fn apply(&self, model: &mut Model, file: &str, sha256: &str) -> Result<(), String> {
        if self.scales.len() != model.input_channels {
            return Err(format!(
                "calibration {file} has {} channels, the model takes {}",
                self.scales.len(),
                model.input_channels
            ));
        }
        if self.emg_unit != model.emg_unit {
            return Err(format!(
                "calibration {file} was computed on EMG in {}, the model was trained on {}",
                self.emg_unit, model.emg_unit
            ));
        }
        if self.preprocess != model.config.preprocess {
            return Err(format!(
                "calibration {file} was computed with other pre-processing than the model's \
                 (compute it with `wristemg calibrate --model` of this model)"
            ));
        }
        if model.config.preprocess.rest_percentile > 0.0 {
            // A calibration file holds the high percentile only; these models also need the
            // wearer's rest level, which the file does not carry yet.
            return Err(format!(
                "calibration {file}: the model subtracts a rest level per channel \
                 (preprocess.rest_percentile {}), which calibration files do not carry yet: \
                 train on the wearer's own recordings instead",
                model.config.preprocess.rest_percentile
            ));
        }
        // A model calibrated before keeps the constants it was trained with, not the
        // previous wearer's.
        let trained = match &model.calibration {
            Some(prev) => prev.trained_scales.clone(),
            None => model.fitted.scales.clone(),
        };
        let mut new = Vec::with_capacity(trained.len());
        for &c in &model.fitted.channels {
            let Some(&s) = self.scales.get(c) else {
                return Err(format!("calibration {file} has no channel {}", c + 1));
            };
            new.push(s);
        }
        model.fitted.scales = new;
        model.calibration = Some(Applied {
            file: file.to_string(),
            sha256: sha256.to_string(),
            subject: self.subject.clone(),
            trained_scales: trained,
        });
        model
            .check()
            .map_err(|(f, r)| format!("calibrated model: field {f}: {r}"))?;
        model.refresh_checksum();
        Ok(())
    }
}
