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
//! The force pipelines (`preprocess.rest_percentile` above 0) also subtract a rest level per
//! channel before the division. Their calibration files carry the wearer's rest levels
//! ([`RestLevels`], the `rest_percentile` of each channel's envelope) beside the scales,
//! which then hold each channel's distance from that rest level to its `norm_percentile`,
//! exactly as [`crate::Fitted::offsets`] and [`crate::Fitted::scales`] do for the training
//! subjects. Such a calibration names the checksum of the model it was computed for and
//! applies to no other.
//!
//! File: JSON, `{"format":"wristemg-calibration","version":1, ...}` (fields of
//! [`Calibration`]).

use crate::config::PreprocessConfig;
use crate::model::{Model, ModelHead};
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};
use std::path::Path;
use wristemg_core::EmgUnit;
use wristemg_learn::Standardiser;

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
    /// For a model trained with a calibration (it carries [`crate::model::Adaptation`]):
    /// the wearer's channel shift, feature statistics and class means. Absent in files
    /// that hold only normalisation constants (every file written before), and then not
    /// written.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub adaptation: Option<UserAdaptation>,
    /// For a model that subtracts a rest level (`preprocess.rest_percentile` above 0): the
    /// wearer's rest level of every channel; `scales` then hold the distances from it to
    /// the `norm_percentile`. Present exactly when `preprocess.rest_percentile` is above 0;
    /// absent in every file written before, and then not written.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rest: Option<RestLevels>,
}

/// A wearer's rest levels for one trained force model (`wristemg calibrate --model` of a
/// model with `preprocess.rest_percentile`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RestLevels {
    /// The checksum of the trained model they were computed for (they apply to no other).
    pub model_checksum: String,
    /// Seconds taken from the start of each calibration recording; absent: the whole
    /// recordings.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub seconds: Option<f64>,
    /// The `preprocess.rest_percentile` of each channel's envelope (envelope units),
    /// channel 1 first, as many as `scales`.
    pub levels: Vec<f64>,
}

/// Whether `s` is 64 lower-case hex digits (a SHA-256 as the model files write it).
fn is_checksum(s: &str) -> bool {
    s.len() == 64
        && s.bytes()
            .all(|b| b.is_ascii_digit() || (b'a'..=b'f').contains(&b))
}

impl RestLevels {
    /// Checks every field against the calibration's `scales` count; `Err((field, reason))`
    /// with the field below `rest`.
    pub fn check(&self, channels: usize) -> Result<(), (String, String)> {
        let f = |name: &str| format!("rest.{name}");
        if !is_checksum(&self.model_checksum) {
            return Err((
                f("model_checksum"),
                "expected 64 lower-case hex digits".into(),
            ));
        }
        if let Some(s) = self.seconds
            && !(s.is_finite() && s > 0.0)
        {
            return Err((f("seconds"), format!("{s} is not a positive number")));
        }
        if self.levels.len() != channels {
            return Err((
                f("levels"),
                format!(
                    "{} values, expected one per channel ({channels}, as scales)",
                    self.levels.len()
                ),
            ));
        }
        if let Some(i) = self.levels.iter().position(|v| !v.is_finite()) {
            return Err((
                f(&format!("levels[{i}]")),
                format!("{} is not a finite number", self.levels[i]),
            ));
        }
        Ok(())
    }
}

/// A wearer's adaptation of one trained model (`wristemg calibrate --model` of a model
/// trained with `--calibration-s`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct UserAdaptation {
    /// The checksum of the trained model it was computed for (it applies to no other).
    pub model_checksum: String,
    /// Seconds taken from the start of each calibration recording.
    pub seconds: f64,
    /// Armband rotation: the model's channel `c` reads the wearer's channel
    /// `(c + channel_shift) mod input channels`. 0 without rotation correction.
    pub channel_shift: usize,
    /// Per-subject re-normalisation: the mean of each of the model's features over the
    /// calibration windows (with the shift applied), in the model's feature order.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub feature_mean: Option<Vec<f64>>,
    /// Their standard deviations (1 for a constant feature), as many as `feature_mean`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub feature_scale: Option<Vec<f64>>,
    /// Class-mean adaptation: the wearer's mean of each calibrated class in the model's
    /// PCA space.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub class_means: Vec<ClassMean>,
    /// Weight of `class_means` against the trained means, in [0, 1] (the model's).
    pub weight: f64,
}

/// One class's mean.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ClassMean {
    /// The class code.
    pub class: u8,
    /// The mean, one value per PCA component.
    pub mean: Vec<f64>,
}

/// What a model records about the adaptation applied to it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AppliedAdaptation {
    /// The channel shift applied.
    pub channel_shift: usize,
    /// The channels the model was trained with (before the shift).
    pub trained_channels: Vec<usize>,
    /// Whether the wearer's feature statistics replaced the standardiser's.
    pub restandardised: bool,
    /// The classes whose means were adapted, and with which weight.
    pub adapted_classes: Vec<u8>,
    /// The weight.
    pub weight: f64,
}

impl UserAdaptation {
    /// Checks every field; `Err((field, reason))` with the field below `adaptation`.
    pub fn check(&self, input_channels: usize) -> Result<(), (String, String)> {
        let f = |name: &str| format!("adaptation.{name}");
        if !is_checksum(&self.model_checksum) {
            return Err((
                f("model_checksum"),
                "expected 64 lower-case hex digits".into(),
            ));
        }
        if !(self.seconds.is_finite() && self.seconds > 0.0) {
            return Err((
                f("seconds"),
                format!("{} is not a positive number", self.seconds),
            ));
        }
        if self.channel_shift >= input_channels {
            return Err((
                f("channel_shift"),
                format!(
                    "{} for {input_channels} channels (expected 0..{input_channels})",
                    self.channel_shift
                ),
            ));
        }
        match (&self.feature_mean, &self.feature_scale) {
            (None, None) => {}
            (Some(m), Some(sc)) => {
                if m.is_empty() || m.len() != sc.len() {
                    return Err((
                        f("feature_scale"),
                        format!(
                            "{} scales for {} means (expected as many, at least one)",
                            sc.len(),
                            m.len()
                        ),
                    ));
                }
                if let Some(i) = m.iter().position(|v| !v.is_finite()) {
                    return Err((
                        f(&format!("feature_mean[{i}]")),
                        "not a finite number".into(),
                    ));
                }
                if let Some(i) = sc.iter().position(|v| !(v.is_finite() && *v > 0.0)) {
                    return Err((
                        f(&format!("feature_scale[{i}]")),
                        "not a positive finite number".into(),
                    ));
                }
            }
            (Some(_), None) => {
                return Err((f("feature_scale"), "missing beside feature_mean".into()));
            }
            (None, Some(_)) => {
                return Err((f("feature_mean"), "missing beside feature_scale".into()));
            }
        }
        let dims = self.class_means.first().map_or(0, |c| c.mean.len());
        for (i, c) in self.class_means.iter().enumerate() {
            if i > 0 && self.class_means[i - 1].class >= c.class {
                return Err((
                    f(&format!("class_means[{i}].class")),
                    "classes must be distinct and increasing".into(),
                ));
            }
            if c.mean.is_empty() || c.mean.len() != dims {
                return Err((
                    f(&format!("class_means[{i}].mean")),
                    format!("{} values, expected {dims} (at least one)", c.mean.len()),
                ));
            }
            if let Some(j) = c.mean.iter().position(|v| !v.is_finite()) {
                return Err((
                    f(&format!("class_means[{i}].mean[{j}]")),
                    "not a finite number".into(),
                ));
            }
        }
        if !(0.0..=1.0).contains(&self.weight) {
            return Err((
                f("weight"),
                format!("{} is not a fraction in [0, 1]", self.weight),
            ));
        }
        Ok(())
    }

    /// Applies the adaptation to `model` (see [`Calibration::apply`]); `scales` are the
    /// calibration's constants, per input channel.
    fn apply_to(
        &self,
        model: &mut Model,
        scales: &[f64],
        file: &str,
    ) -> Result<AppliedAdaptation, String> {
        let Some(a) = model.fitted.adaptation.clone() else {
            return Err(format!(
                "calibration {file} adapts a model trained with a calibration (wristemg train --calibration-s), {} carries none",
                model.name()
            ));
        };
        if model
            .calibration
            .as_ref()
            .is_some_and(|c| c.adaptation.is_some())
        {
            return Err(format!(
                "{} carries an adaptation already: apply calibration {file} to the trained model",
                model.name()
            ));
        }
        if self.model_checksum != model.checksum() {
            return Err(format!(
                "calibration {file} was computed for the model with checksum {}, {} has {}: compute it with `wristemg calibrate --model` of this model",
                self.model_checksum,
                model.name(),
                model.checksum()
            ));
        }
        let n = model.input_channels;
        let trained_channels = model.fitted.channels.clone();
        let channels: Vec<usize> = trained_channels
            .iter()
            .map(|&c| (c + self.channel_shift) % n)
            .collect();
        let mut new_scales = Vec::with_capacity(channels.len());
        for &c in &channels {
            let Some(&s) = scales.get(c) else {
                return Err(format!("calibration {file} has no channel {}", c + 1));
            };
            new_scales.push(s);
        }
        let restandardised = match (
            &a.inner_standardiser,
            &self.feature_mean,
            &self.feature_scale,
        ) {
            (Some(inner), Some(m), Some(sc)) => {
                let user = Standardiser::from_parts(m.clone(), sc.clone()).map_err(|e| {
                    format!("calibration {file}: field 'adaptation.feature_mean': {e}")
                })?;
                model.fitted.standardiser = Standardiser::composed(&user, inner).map_err(|e| {
                    format!(
                        "calibration {file}: field 'adaptation.feature_mean': {} features, the model has {} ({e})",
                        m.len(),
                        inner.dims()
                    )
                })?;
                true
            }
            (None, None, _) => false,
            (Some(_), _, _) => {
                return Err(format!(
                    "calibration {file} holds no feature statistics, the model needs them (it was trained on per-subject standardised features)"
                ));
            }
            (None, Some(_), _) => {
                return Err(format!(
                    "calibration {file} holds feature statistics, the model was trained without per-subject standardisation"
                ));
            }
        };
        let mut adapted_classes = Vec::new();
        if !self.class_means.is_empty() {
            let (Some(stats), ModelHead::Lda { lda }) = (&a.lda, &mut model.fitted.head) else {
                return Err(format!(
                    "calibration {file} holds class means, the model has no adaptable LDA"
                ));
            };
            let means: Vec<(u8, Vec<f64>)> = self
                .class_means
                .iter()
                .map(|c| (c.class, c.mean.clone()))
                .collect();
            *lda = stats
                .adapted(&means, self.weight)
                .map_err(|e| format!("calibration {file}: field 'adaptation.class_means': {e}"))?;
            adapted_classes = means.iter().map(|m| m.0).collect();
        }
        model.fitted.channels = channels;
        model.fitted.scales = new_scales;
        Ok(AppliedAdaptation {
            channel_shift: self.channel_shift,
            trained_channels,
            restandardised,
            adapted_classes,
            weight: self.weight,
        })
    }
}

impl RestLevels {
    /// Replaces the scales and rest levels of the channels `model` uses with the wearer's
    /// (`scales`: the calibration's distances, per input channel); returns the model's
    /// rest levels before.
    fn apply_to(&self, model: &mut Model, scales: &[f64], file: &str) -> Result<Vec<f64>, String> {
        if model.config.preprocess.rest_percentile <= 0.0 {
            return Err(format!(
                "calibration {file} holds rest levels (field 'rest'), {} subtracts none",
                model.name()
            ));
        }
        if model.calibration.is_some() {
            return Err(format!(
                "{} carries a calibration already: apply calibration {file} to the trained model",
                model.name()
            ));
        }
        if self.model_checksum != model.checksum() {
            return Err(format!(
                "calibration {file}: field 'rest.model_checksum': computed for the model with \
                 checksum {}, {} has {}: compute it with `wristemg calibrate --model` of this \
                 model",
                self.model_checksum,
                model.name(),
                model.checksum()
            ));
        }
        let mut new_scales = Vec::with_capacity(model.fitted.channels.len());
        let mut new_offsets = Vec::with_capacity(model.fitted.channels.len());
        for &c in &model.fitted.channels {
            let (Some(&s), Some(&o)) = (scales.get(c), self.levels.get(c)) else {
                return Err(format!("calibration {file} has no channel {}", c + 1));
            };
            new_scales.push(s);
            new_offsets.push(o);
        }
        model.fitted.scales = new_scales;
        Ok(std::mem::replace(&mut model.fitted.offsets, new_offsets))
    }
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
    /// The model's rest levels before, per used channel (models with a
    /// `preprocess.rest_percentile` only; empty and not written otherwise).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub trained_offsets: Vec<f64>,
    /// The per-user adaptation applied (channel shift, feature statistics, class means),
    /// if the calibration held one; absent otherwise.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub adaptation: Option<AppliedAdaptation>,
}

fn err(path: &Path, field: &str, msg: String) -> String {
    format!(
        "calibration file {}: field '{field}': {msg}",
        path.display()
    )
}

impl Calibration {
    /// The model this file was computed for, when it names one: the field that names it
    /// (`adaptation.model_checksum` or `rest.model_checksum`; a file holds at most one of
    /// the two parts) and the checksum. `None` for a file of normalisation constants only,
    /// which fits any model with the same pre-processing.
    pub fn model_named(&self) -> Option<(&'static str, &str)> {
        match (&self.adaptation, &self.rest) {
            (Some(a), _) => Some(("adaptation.model_checksum", a.model_checksum.as_str())),
            (None, Some(r)) => Some(("rest.model_checksum", r.model_checksum.as_str())),
            (None, None) => None,
        }
    }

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
        if let Some(a) = &c.adaptation {
            a.check(c.scales.len())
                .map_err(|(field, reason)| err(path, &field, reason))?;
        }
        let rest_p = c.preprocess.rest_percentile;
        if !(rest_p.is_finite() && rest_p >= 0.0 && rest_p < c.preprocess.norm_percentile) {
            return Err(err(
                path,
                "preprocess.rest_percentile",
                format!(
                    "{rest_p}, expected 0 (no rest level) or a percentile below \
                     preprocess.norm_percentile ({})",
                    c.preprocess.norm_percentile
                ),
            ));
        }
        match (&c.rest, rest_p > 0.0) {
            (Some(r), true) => {
                r.check(c.scales.len())
                    .map_err(|(field, reason)| err(path, &field, reason))?;
                if c.adaptation.is_some() {
                    return Err(err(
                        path,
                        "adaptation",
                        "given beside rest levels: a calibration carries either an LDA \
                         adaptation (gesture models) or rest levels (force models)"
                            .into(),
                    ));
                }
            }
            (None, true) => {
                return Err(err(
                    path,
                    "rest",
                    format!(
                        "missing: preprocess.rest_percentile is {rest_p}, so the file must \
                         carry the wearer's rest levels"
                    ),
                ));
            }
            (Some(_), false) => {
                return Err(err(
                    path,
                    "rest",
                    "given, but preprocess.rest_percentile is 0 (the settings subtract no \
                     rest level)"
                        .into(),
                ));
            }
            (None, false) => {}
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
        // A model calibrated before keeps the constants it was trained with, not the
        // previous wearer's.
        let trained = match &model.calibration {
            Some(prev) => prev.trained_scales.clone(),
            None => model.fitted.scales.clone(),
        };
        let mut trained_offsets = Vec::new();
        let adaptation = match (&self.adaptation, &self.rest) {
            (Some(_), Some(_)) => {
                return Err(format!(
                    "calibration {file} holds both an adaptation and rest levels (field \
                     'adaptation'): a calibration carries one or the other"
                ));
            }
            (Some(a), None) => Some(a.apply_to(model, &self.scales, file)?),
            (None, Some(r)) => {
                trained_offsets = r.apply_to(model, &self.scales, file)?;
                None
            }
            (None, None) if model.config.preprocess.rest_percentile > 0.0 => {
                return Err(format!(
                    "calibration {file}: field 'rest' missing: the model subtracts a rest \
                     level per channel (preprocess.rest_percentile {}); compute the file \
                     with `wristemg calibrate --model` of this model",
                    model.config.preprocess.rest_percentile
                ));
            }
            (None, None) => {
                let mut new = Vec::with_capacity(trained.len());
                for &c in &model.fitted.channels {
                    let Some(&s) = self.scales.get(c) else {
                        return Err(format!("calibration {file} has no channel {}", c + 1));
                    };
                    new.push(s);
                }
                model.fitted.scales = new;
                None
            }
        };
        model.calibration = Some(Applied {
            file: file.to_string(),
            sha256: sha256.to_string(),
            subject: self.subject.clone(),
            trained_scales: trained,
            trained_offsets,
            adaptation,
        });
        model
            .check()
            .map_err(|(f, r)| format!("calibrated model: field {f}: {r}"))?;
        model.refresh_checksum();
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn with_adaptation() -> Calibration {
        Calibration {
            format: CALIBRATION_FORMAT.into(),
            version: CALIBRATION_VERSION,
            subject: "U".into(),
            emg_unit: EmgUnit::default(),
            preprocess: PreprocessConfig::default(),
            scales: vec![1.0; 8],
            sources: vec!["a.dat".into()],
            adaptation: Some(UserAdaptation {
                model_checksum: "0123456789abcdef".repeat(4),
                seconds: 2.0,
                channel_shift: 3,
                feature_mean: Some(vec![0.5, -1.0]),
                feature_scale: Some(vec![2.0, 0.25]),
                class_means: vec![
                    ClassMean {
                        class: 0,
                        mean: vec![0.1, 0.2, 0.3],
                    },
                    ClassMean {
                        class: 2,
                        mean: vec![1.0, 2.0, 3.0],
                    },
                ],
                weight: 0.4,
            }),
            rest: None,
        }
    }

    /// A force model's calibration: rest levels beside the distances.
    fn with_rest() -> Calibration {
        let mut preprocess = PreprocessConfig {
            rest_percentile: 5.0,
            ..PreprocessConfig::default()
        };
        preprocess.norm_source = crate::NormSource::Train;
        Calibration {
            format: CALIBRATION_FORMAT.into(),
            version: CALIBRATION_VERSION,
            subject: "U".into(),
            emg_unit: EmgUnit::default(),
            preprocess,
            scales: vec![3.0; 8],
            sources: vec!["a.mat".into()],
            adaptation: None,
            rest: Some(RestLevels {
                model_checksum: "0123456789abcdef".repeat(4),
                seconds: Some(20.0),
                levels: vec![0.5; 8],
            }),
        }
    }

    /// Writes `c` as JSON edited by `edit` and loads it.
    fn load_edited(
        name: &str,
        c: &Calibration,
        edit: impl Fn(&mut serde_json::Value),
    ) -> Result<Calibration, String> {
        let path = std::env::temp_dir().join(format!(
            "wristemg-calibration-{}-{name}.json",
            std::process::id()
        ));
        let mut v = serde_json::to_value(c).unwrap();
        edit(&mut v);
        std::fs::write(&path, serde_json::to_string(&v).unwrap()).unwrap();
        let r = Calibration::load(&path).map(|(c, _)| c);
        let _ = std::fs::remove_file(&path);
        r
    }

    #[test]
    fn files_with_and_without_adaptation_load() {
        let c = with_adaptation();
        assert_eq!(load_edited("full", &c, |_| {}).unwrap(), c);
        // A file of the earlier layout (no adaptation field) still loads, and is written
        // without one.
        let mut old = c.clone();
        old.adaptation = None;
        let json = serde_json::to_string(&old).unwrap();
        assert!(!json.contains("adaptation"));
        assert_eq!(load_edited("old", &old, |_| {}).unwrap(), old);
        assert!(!json.contains("\"rest"), "{json}");
        // Rest levels round-trip, and without `seconds` none is written.
        let mut r = with_rest();
        assert_eq!(load_edited("rest", &r, |_| {}).unwrap(), r);
        r.rest.as_mut().unwrap().seconds = None;
        let json = serde_json::to_string(&r).unwrap();
        assert!(!json.contains("seconds"), "{json}");
        assert_eq!(load_edited("rest-whole", &r, |_| {}).unwrap(), r);
    }

    #[test]
    fn every_corrupted_missing_or_inconsistent_rest_field_is_refused_by_name() {
        let c = with_rest();
        type Edit = Box<dyn Fn(&mut serde_json::Value)>;
        let cases: Vec<(&str, Edit)> = vec![
            (
                "field 'rest.model_checksum'",
                Box::new(|v| v["rest"]["model_checksum"] = "ABC".into()),
            ),
            (
                "field 'rest': missing field `model_checksum`",
                Box::new(|v| {
                    v["rest"].as_object_mut().unwrap().remove("model_checksum");
                }),
            ),
            (
                "field 'rest.seconds'",
                Box::new(|v| v["rest"]["seconds"] = 0.0.into()),
            ),
            (
                "field 'rest.seconds'",
                Box::new(|v| v["rest"]["seconds"] = "long".into()),
            ),
            (
                "field 'rest.levels'",
                Box::new(|v| v["rest"]["levels"] = serde_json::json!([0.5, 0.5])),
            ),
            (
                "field 'rest': missing field `levels`",
                Box::new(|v| {
                    v["rest"].as_object_mut().unwrap().remove("levels");
                }),
            ),
            (
                "field 'rest.levels[2]'",
                Box::new(|v| v["rest"]["levels"][2] = "low".into()),
            ),
            (
                "field 'rest.extra': unknown field `extra`",
                Box::new(|v| v["rest"]["extra"] = 1.into()),
            ),
            // Inconsistent with the settings: levels missing for a rest percentile, or given
            // without one.
            (
                "field 'rest'",
                Box::new(|v| {
                    v.as_object_mut().unwrap().remove("rest");
                }),
            ),
            (
                "field 'rest'",
                Box::new(|v| {
                    v["preprocess"]
                        .as_object_mut()
                        .unwrap()
                        .remove("rest_percentile");
                }),
            ),
            (
                "field 'preprocess.rest_percentile'",
                Box::new(|v| v["preprocess"]["rest_percentile"] = 99.0.into()),
            ),
            (
                "field 'preprocess.rest_percentile'",
                Box::new(|v| v["preprocess"]["rest_percentile"] = (-5.0).into()),
            ),
            (
                "field 'scales[7]'",
                Box::new(|v| v["scales"][7] = 0.0.into()),
            ),
            (
                "field 'adaptation'",
                Box::new(|v| {
                    v["adaptation"] =
                        serde_json::to_value(with_adaptation().adaptation.unwrap()).unwrap()
                }),
            ),
        ];
        for (i, (field, edit)) in cases.iter().enumerate() {
            let e = load_edited(&format!("badrest{i}"), &c, edit).unwrap_err();
            assert!(e.contains(field), "case {i}: expected {field}, got: {e}");
            assert!(e.contains("wristemg-calibration-"), "names the file: {e}");
        }
    }

    #[test]
    fn every_corrupted_adaptation_field_is_refused_by_name() {
        let c = with_adaptation();
        type Edit = Box<dyn Fn(&mut serde_json::Value)>;
        let cases: Vec<(&str, Edit)> = vec![
            (
                "adaptation.model_checksum",
                Box::new(|v| v["adaptation"]["model_checksum"] = "xyz".into()),
            ),
            (
                "adaptation.seconds",
                Box::new(|v| v["adaptation"]["seconds"] = (-1.0).into()),
            ),
            (
                "adaptation.channel_shift",
                Box::new(|v| v["adaptation"]["channel_shift"] = 8.into()),
            ),
            (
                "adaptation.feature_scale",
                Box::new(|v| v["adaptation"]["feature_scale"] = serde_json::json!([1.0])),
            ),
            (
                "adaptation.feature_scale[1]",
                Box::new(|v| v["adaptation"]["feature_scale"][1] = 0.0.into()),
            ),
            (
                "adaptation.feature_mean",
                Box::new(|v| {
                    v["adaptation"]
                        .as_object_mut()
                        .unwrap()
                        .remove("feature_mean");
                }),
            ),
            (
                "adaptation.class_means[1].class",
                Box::new(|v| v["adaptation"]["class_means"][1]["class"] = 0.into()),
            ),
            (
                "adaptation.class_means[1].mean",
                Box::new(|v| v["adaptation"]["class_means"][1]["mean"] = serde_json::json!([1.0])),
            ),
            (
                "adaptation.weight",
                Box::new(|v| v["adaptation"]["weight"] = 1.5.into()),
            ),
            (
                "adaptation.class_means[0].class",
                Box::new(|v| v["adaptation"]["class_means"][0]["class"] = 300.into()),
            ),
            (
                "adaptation",
                Box::new(|v| v["adaptation"]["surprise"] = 1.into()),
            ),
            (
                "adaptation.channel_shift",
                Box::new(|v| v["adaptation"]["channel_shift"] = "three".into()),
            ),
        ];
        for (i, (field, edit)) in cases.iter().enumerate() {
            let e = load_edited(&format!("bad{i}"), &c, edit).unwrap_err();
            assert!(
                e.contains(&format!("field '{field}")),
                "case {i}: expected field '{field}', got: {e}"
            );
        }
    }
}
