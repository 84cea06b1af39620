//! The recording model shared by every stage of wristemg.
//!
//! (Over 600 lines on purpose: these types are the vocabulary of every other crate and are
//! kept on one page, with their validation and unit tests.)
//!
//! Data flow: a reader in `wristemg-io` (or the simulator in `wristemg-sim`, or a device) produces
//! a [`Recording`]; recordings are grouped into a [`Dataset`]; the signal chain (`wristemg-dsp`),
//! the window features (`wristemg-features`) and the models (`wristemg-learn`) consume them.
//!
//! # Conventions
//! - EMG is stored sample-major: sample `i`, channel `c` is `emg.data[i * channels + c]`,
//!   in the device's raw units (Myo counts, int8 range -128..127 for the armband).
//! - Channels are numbered from 0 in code and from 1 in anything a person reads (CLI output,
//!   reports), as the paper numbers the Myo pods 1..8.
//! - Times are seconds from the start of the recording; rates are in Hz.
//! - Force is kept in the unit it was recorded in ([`ForceChannel::unit`]): newtons for a
//!   dynamometer, raw counts or a fraction for an FSR.
//!
//! ```
//! use wristemg_core::{Recording, Meta, Signals};
//! let emg = Signals::from_rows(2, &[[1.0, 2.0], [3.0, 4.0], [5.0, 6.0]]).unwrap();
//! let rec = Recording::new(Meta::default(), 200.0, emg);
//! assert_eq!(rec.len(), 3);
//! assert_eq!(rec.emg.channel(1).collect::<Vec<_>>(), vec![2.0, 4.0, 6.0]);
//! ```
#![deny(missing_docs)]

use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::fmt;
use std::path::PathBuf;

pub mod alloc;

/// Errors raised when a recording's parts do not fit together.
#[derive(Debug, thiserror::Error, PartialEq)]
#[non_exhaustive]
pub enum CoreError {
    /// A flat sample buffer whose length is not a multiple of the channel count.
    #[error("{what}: {len} values is not a whole number of {channels}-channel samples")]
    Ragged {
        /// What was being built.
        what: &'static str,
        /// The number of values given.
        len: usize,
        /// The channel count.
        channels: usize,
    },
    /// A per-sample series whose length differs from the EMG's.
    #[error("{what}: has {got} samples, the EMG has {expected}")]
    LengthMismatch {
        /// The series.
        what: String,
        /// Its length.
        got: usize,
        /// The EMG length.
        expected: usize,
    },
    /// Zero channels.
    #[error("{what}: at least one channel is needed")]
    NoChannels {
        /// What was being built.
        what: &'static str,
    },
    /// A name that is not one of the known values.
    #[error("unknown {what} '{value}' (expected one of: {expected})")]
    UnknownName {
        /// The kind of name (gesture, hand, phase).
        what: &'static str,
        /// The value given.
        value: String,
        /// The accepted values.
        expected: &'static str,
    },
}

/// A multichannel signal, sample-major (`data[i * channels + c]`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct Signals {
    /// Number of channels.
    pub channels: usize,
    /// The values, sample-major.
    pub data: Vec<f64>,
}

impl Signals {
    /// Builds from a flat sample-major buffer.
    pub fn new(channels: usize, data: Vec<f64>) -> Result<Self, CoreError> {
        if channels == 0 {
            return Err(CoreError::NoChannels { what: "signals" });
        }
        if data.len() % channels != 0 {
            return Err(CoreError::Ragged {
                what: "signals",
                len: data.len(),
                channels,
            });
        }
        Ok(Self { channels, data })
    }

    /// Builds from rows of `channels` values each.
    pub fn from_rows<R: AsRef<[f64]>>(channels: usize, rows: &[R]) -> Result<Self, CoreError> {
        let mut data = Vec::with_capacity(rows.len() * channels);
        for r in rows {
            let r = r.as_ref();
            if r.len() != channels {
                return Err(CoreError::Ragged {
                    what: "signals row",
                    len: r.len(),
                    channels,
                });
            }
            data.extend_from_slice(r);
        }
        Self::new(channels, data)
    }

    /// Number of samples.
    pub fn len(&self) -> usize {
        self.data.len().checked_div(self.channels).unwrap_or(0)
    }

    /// True when there are no samples.
    pub fn is_empty(&self) -> bool {
        self.data.is_empty()
    }

    /// Sample `i` (all channels).
    ///
    /// # Panics
    /// If `i >= len()`.
    pub fn row(&self, i: usize) -> &[f64] {
        &self.data[i * self.channels..(i + 1) * self.channels]
    }

    /// Iterates over the samples.
    pub fn rows(&self) -> std::slice::ChunksExact<'_, f64> {
        self.data.chunks_exact(self.channels.max(1))
    }

    /// Iterates over one channel.
    pub fn channel(&self, c: usize) -> impl Iterator<Item = f64> + '_ {
        self.data
            .iter()
            .skip(c)
            .step_by(self.channels.max(1))
            .copied()
    }

    /// One channel copied into a vector.
    pub fn channel_vec(&self, c: usize) -> Vec<f64> {
        self.channel(c).collect()
    }

    /// Keeps only the listed channels, in the order given.
    ///
    /// # Panics
    /// If a channel index is out of range.
    pub fn select(&self, channels: &[usize]) -> Signals {
        let mut data = Vec::with_capacity(self.len() * channels.len());
        for r in self.rows() {
            data.extend(channels.iter().map(|&c| r[c]));
        }
        Signals {
            channels: channels.len(),
            data,
        }
    }

    /// Samples `start..end`.
    pub fn slice(&self, start: usize, end: usize) -> Signals {
        Signals {
            channels: self.channels,
            data: self.data[start * self.channels..end * self.channels].to_vec(),
        }
    }
}

/// Which arm the armband is on.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize, Default,
)]
#[serde(rename_all = "lowercase")]
pub enum Hand {
    /// Left forearm.
    Left,
    /// Right forearm.
    Right,
    /// Not recorded.
    #[default]
    Unknown,
}

impl Hand {
    /// Lower-case name.
    pub fn name(self) -> &'static str {
        match self {
            Hand::Left => "left",
            Hand::Right => "right",
            Hand::Unknown => "unknown",
        }
    }
}

impl fmt::Display for Hand {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for Hand {
    type Err = CoreError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.to_ascii_lowercase().as_str() {
            "left" | "l" => Ok(Hand::Left),
            "right" | "r" => Ok(Hand::Right),
            "unknown" | "" => Ok(Hand::Unknown),
            _ => Err(CoreError::UnknownName {
                what: "hand",
                value: s.into(),
                expected: "left, right, unknown",
            }),
        }
    }
}

/// A gesture (class label). The numeric codes are the Myo data set's class indices
/// (Côté-Allard et al., 2019): 0 neutral, 1 radial deviation, 2 wrist flexion, 3 ulnar deviation,
/// 4 wrist extension, 5 hand close, 6 hand open. The paper's five gestures plus rest are 0..=5.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Gesture {
    /// Rest / neutral posture (no movement).
    Neutral = 0,
    /// Wrist radial deviation (WRD).
    RadialDeviation = 1,
    /// Wrist flexion (WF).
    WristFlexion = 2,
    /// Wrist ulnar deviation (WUD).
    UlnarDeviation = 3,
    /// Wrist extension (WE).
    WristExtension = 4,
    /// Hand close / grasp (HC).
    HandClose = 5,
    /// Hand open (only in the Myo data set, not one of the paper's gestures).
    HandOpen = 6,
}

impl Gesture {
    /// Every gesture, in code order.
    pub const ALL: [Gesture; 7] = [
        Gesture::Neutral,
        Gesture::RadialDeviation,
        Gesture::WristFlexion,
        Gesture::UlnarDeviation,
        Gesture::WristExtension,
        Gesture::HandClose,
        Gesture::HandOpen,
    ];
    /// The paper's five gestures plus rest.
    pub const PAPER: [Gesture; 6] = [
        Gesture::Neutral,
        Gesture::RadialDeviation,
        Gesture::WristFlexion,
        Gesture::UlnarDeviation,
        Gesture::WristExtension,
        Gesture::HandClose,
    ];

    /// The numeric class code.
    pub fn code(self) -> u8 {
        self as u8
    }

    /// From the numeric class code.
    pub fn from_code(code: u8) -> Option<Gesture> {
        Gesture::ALL.get(code as usize).copied()
    }

    /// Snake-case name used in files and JSON.
    pub fn name(self) -> &'static str {
        match self {
            Gesture::Neutral => "neutral",
            Gesture::RadialDeviation => "radial_deviation",
            Gesture::WristFlexion => "wrist_flexion",
            Gesture::UlnarDeviation => "ulnar_deviation",
            Gesture::WristExtension => "wrist_extension",
            Gesture::HandClose => "hand_close",
            Gesture::HandOpen => "hand_open",
        }
    }

    /// The paper's abbreviation (WF, WE, WRD, WUD, HC), "REST" and "HO".
    pub fn abbrev(self) -> &'static str {
        match self {
            Gesture::Neutral => "REST",
            Gesture::RadialDeviation => "WRD",
            Gesture::WristFlexion => "WF",
            Gesture::UlnarDeviation => "WUD",
            Gesture::WristExtension => "WE",
            Gesture::HandClose => "HC",
            Gesture::HandOpen => "HO",
        }
    }
}

impl fmt::Display for Gesture {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for Gesture {
    type Err = CoreError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let l = s.trim().to_ascii_lowercase();
        let g = match l.as_str() {
            "neutral" | "rest" | "0" => Gesture::Neutral,
            "radial_deviation" | "wrd" | "radial" | "1" => Gesture::RadialDeviation,
            "wrist_flexion" | "wf" | "flexion" | "2" => Gesture::WristFlexion,
            "ulnar_deviation" | "wud" | "ulnar" | "3" => Gesture::UlnarDeviation,
            "wrist_extension" | "we" | "extension" | "4" => Gesture::WristExtension,
            "hand_close" | "hc" | "close" | "grasp" | "5" => Gesture::HandClose,
            "hand_open" | "ho" | "open" | "6" => Gesture::HandOpen,
            _ => {
                return Err(CoreError::UnknownName {
                    what: "gesture",
                    value: s.into(),
                    expected: "neutral, radial_deviation, wrist_flexion, ulnar_deviation, \
                               wrist_extension, hand_close, hand_open (or 0..6, WF/WE/WRD/WUD/HC)",
                });
            }
        };
        Ok(g)
    }
}

/// The phase of the paper's protocol a sample belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Phase {
    /// At rest before the contraction.
    Rest,
    /// Holding the gesture (at MVC in the paper's protocol).
    Hold,
    /// Relaxed after the contraction.
    Relax,
    /// A level of the step-force task; the value is the target in newtons.
    Step(u16),
}

impl Phase {
    /// Text form: `rest`, `hold`, `relax`, `step<N>` (N in newtons).
    pub fn name(self) -> String {
        match self {
            Phase::Rest => "rest".into(),
            Phase::Hold => "hold".into(),
            Phase::Relax => "relax".into(),
            Phase::Step(n) => format!("step{n}"),
        }
    }
}

impl std::str::FromStr for Phase {
    type Err = CoreError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let l = s.trim().to_ascii_lowercase();
        match l.as_str() {
            "rest" => Ok(Phase::Rest),
            "hold" => Ok(Phase::Hold),
            "relax" => Ok(Phase::Relax),
            _ => l
                .strip_prefix("step")
                .and_then(|n| n.parse().ok())
                .map(Phase::Step)
                .ok_or(CoreError::UnknownName {
                    what: "phase",
                    value: s.into(),
                    expected: "rest, hold, relax, step<newtons>",
                }),
        }
    }
}

/// Where a recording's labels came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum LabelSource {
    /// No labels.
    #[default]
    None,
    /// From the file or folder name (one label for the whole file).
    FileName,
    /// From the protocol's nominal timing (equal thirds/fifths).
    ProtocolTiming,
    /// From onset detection on the EMG envelope.
    Onset,
    /// Stored in the file (own format, generic CSV, simulator ground truth).
    Stored,
}

/// Per-sample labels. Each vector, when present, has one entry per sample; `None` = unlabelled.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Labels {
    /// The gesture performed at each sample.
    pub gesture: Option<Vec<Option<Gesture>>>,
    /// The protocol phase at each sample.
    pub phase: Option<Vec<Option<Phase>>>,
    /// Where the labels came from.
    pub source: LabelSource,
}

/// A force channel (dynamometer, FSR), one value per EMG sample.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ForceChannel {
    /// Name (e.g. `force`, `Force`).
    pub name: String,
    /// Unit as recorded: `N` for a dynamometer, `counts` or `fraction` for an FSR.
    pub unit: String,
    /// The values.
    pub values: Vec<f64>,
}

/// Inertial data (orientation quaternion, accelerometer, gyroscope), one row per EMG sample.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Imu {
    /// Column names, e.g. `quat_w`, `acc_x` (g), `gyro_x` (deg/s).
    pub names: Vec<String>,
    /// The values, sample-major.
    pub signals: Signals,
}

/// The unit of a recording's EMG values.
///
/// Readers convert every recording they understand to one canonical unit, [`EmgUnit::MyoCounts`]
/// (the Myo Armband's signed 8-bit output), so that a model trained on one file applies to
/// another stored differently (the grip-force set keeps some files as int8 counts and others
/// as fractions of full scale). Data whose unit a reader cannot know is [`EmgUnit::Unknown`]
/// and is kept as read; a model refuses it unless it was trained on the same.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum EmgUnit {
    /// Myo Armband counts: raw int8 samples, `-128..=127` (the canonical unit).
    MyoCounts,
    /// Not known (e.g. a generic CSV that does not declare it): values as stored.
    #[default]
    Unknown,
}

impl EmgUnit {
    /// Snake-case name used in files, JSON and `inspect`.
    pub fn name(self) -> &'static str {
        match self {
            EmgUnit::MyoCounts => "myo_counts",
            EmgUnit::Unknown => "unknown",
        }
    }

    /// The largest magnitude the device can produce in this unit (`Some(128.0)` for Myo
    /// counts), or `None` when the unit is unknown.
    pub fn full_scale(self) -> Option<f64> {
        match self {
            EmgUnit::MyoCounts => Some(128.0),
            EmgUnit::Unknown => None,
        }
    }
}

impl fmt::Display for EmgUnit {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for EmgUnit {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "myo_counts" | "counts" => Ok(EmgUnit::MyoCounts),
            "unknown" => Ok(EmgUnit::Unknown),
            _ => Err(format!("EMG unit '{s}': expected myo_counts or unknown")),
        }
    }
}

/// Who, what and where a recording is.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Meta {
    /// Subject id (e.g. `P1`, `Male0`).
    pub subject: String,
    /// Which forearm.
    pub hand: Hand,
    /// Session id (e.g. `training0`); empty when the data set has one session.
    pub session: String,
    /// The task (e.g. `mvcflex`, `dynamic`, `wrist_flexion`, `step_force`).
    pub task: String,
    /// Repetition / cycle index within the session, where known.
    pub cycle: Option<u32>,
    /// The file the recording was read from.
    pub source: PathBuf,
    /// The format it was read in (e.g. `pilot-csv`, `myo-dat`, `mat`, `generic-csv`, `wemg`).
    pub format: String,
    /// The unit of [`Recording::emg`] after reading (readers convert to
    /// [`EmgUnit::MyoCounts`] where they know the stored unit).
    #[serde(default)]
    pub emg_unit: EmgUnit,
    /// Anything else (sex, age, forearm circumference, device serial, ...).
    pub extra: BTreeMap<String, String>,
}

/// A quirk found while reading: not an error, but something a researcher should know.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Quirk {
    /// Short machine-readable kind: `repeated_rows`, `clipping`, `gap`, `nan`, `skipped_element`,
    /// `uneven_timestamps`, `duplicate_file`, ...
    pub kind: String,
    /// What was found, for a person.
    pub detail: String,
}

/// One recording: EMG, optional force and IMU, per-sample labels and metadata.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Recording {
    /// Metadata.
    pub meta: Meta,
    /// The nominal sampling rate, Hz.
    pub rate_hz: f64,
    /// Real timestamps (s from start), one per sample, when the source has them.
    pub time_s: Option<Vec<f64>>,
    /// The EMG.
    pub emg: Signals,
    /// Force channels.
    pub force: Vec<ForceChannel>,
    /// Inertial data.
    pub imu: Option<Imu>,
    /// Labels.
    pub labels: Labels,
    /// Quirks found while reading.
    pub quirks: Vec<Quirk>,
}

impl Recording {
    /// A recording with EMG only.
    pub fn new(meta: Meta, rate_hz: f64, emg: Signals) -> Self {
        Self {
            meta,
            rate_hz,
            time_s: None,
            emg,
            force: Vec::new(),
            imu: None,
            labels: Labels::default(),
            quirks: Vec::new(),
        }
    }

    /// Number of samples.
    pub fn len(&self) -> usize {
        self.emg.len()
    }

    /// True when there are no samples.
    pub fn is_empty(&self) -> bool {
        self.emg.is_empty()
    }

    /// Number of EMG channels.
    pub fn channels(&self) -> usize {
        self.emg.channels
    }

    /// Duration in seconds: from the timestamps when present, else samples / nominal rate.
    pub fn duration_s(&self) -> f64 {
        match &self.time_s {
            Some(t) if t.len() >= 2 => {
                let n = t.len() as f64;
                // The span covers n-1 intervals; add one mean interval so that the duration of
                // n evenly spaced samples is n / rate, as in the no-timestamp case.
                (t[t.len() - 1] - t[0]) * n / (n - 1.0)
            }
            _ => self.len() as f64 / self.rate_hz,
        }
    }

    /// The rate implied by the timestamps (samples per second over the span), if any.
    pub fn effective_rate_hz(&self) -> Option<f64> {
        match &self.time_s {
            Some(t) if t.len() >= 2 && t[t.len() - 1] > t[0] => {
                Some((t.len() - 1) as f64 / (t[t.len() - 1] - t[0]))
            }
            _ => None,
        }
    }

    /// The first force channel, if any.
    pub fn primary_force(&self) -> Option<&ForceChannel> {
        self.force.first()
    }

    /// Checks that every per-sample series has the EMG's length.
    pub fn validate(&self) -> Result<(), CoreError> {
        let n = self.len();
        let check = |what: String, got: usize| {
            if got == n {
                Ok(())
            } else {
                Err(CoreError::LengthMismatch {
                    what,
                    got,
                    expected: n,
                })
            }
        };
        if let Some(t) = &self.time_s {
            check("timestamps".into(), t.len())?;
        }
        for f in &self.force {
            check(format!("force channel '{}'", f.name), f.values.len())?;
        }
        if let Some(imu) = &self.imu {
            check("imu".into(), imu.signals.len())?;
        }
        if let Some(g) = &self.labels.gesture {
            check("gesture labels".into(), g.len())?;
        }
        if let Some(p) = &self.labels.phase {
            check("phase labels".into(), p.len())?;
        }
        Ok(())
    }

    /// Gesture label of sample `i`, if labelled.
    pub fn gesture_at(&self, i: usize) -> Option<Gesture> {
        self.labels.gesture.as_ref().and_then(|g| g[i])
    }

    /// Labels the whole recording with one gesture.
    pub fn label_all(&mut self, g: Gesture, source: LabelSource) {
        self.labels.gesture = Some(vec![Some(g); self.len()]);
        self.labels.source = source;
    }
}

/// A set of recordings, e.g. everything under one data-set folder.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Dataset {
    /// The format the recordings were read in.
    pub format: String,
    /// The folder or file given.
    pub root: PathBuf,
    /// The recordings, in a stable order (subject, session, task, cycle, path).
    pub recordings: Vec<Recording>,
    /// Quirks that concern the set rather than one file (e.g. byte-identical copies).
    pub quirks: Vec<Quirk>,
}

/// The key recordings are grouped by: subject, hand and session.
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
pub struct GroupKey {
    /// Subject id.
    pub subject: String,
    /// Hand.
    pub hand: Hand,
    /// Session id.
    pub session: String,
}

impl Dataset {
    /// The distinct subject ids, sorted.
    pub fn subjects(&self) -> Vec<String> {
        let mut s: Vec<String> = self
            .recordings
            .iter()
            .map(|r| r.meta.subject.clone())
            .collect();
        s.sort();
        s.dedup();
        s
    }

    /// Recordings grouped by subject, hand and session (indices into `recordings`).
    pub fn groups(&self) -> BTreeMap<GroupKey, Vec<usize>> {
        let mut m: BTreeMap<GroupKey, Vec<usize>> = BTreeMap::new();
        for (i, r) in self.recordings.iter().enumerate() {
            m.entry(GroupKey {
                subject: r.meta.subject.clone(),
                hand: r.meta.hand,
                session: r.meta.session.clone(),
            })
            .or_default()
            .push(i);
        }
        m
    }

    /// The recordings of one subject.
    pub fn of_subject<'a>(&'a self, subject: &'a str) -> impl Iterator<Item = &'a Recording> + 'a {
        self.recordings
            .iter()
            .filter(move |r| r.meta.subject == subject)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn signals_reject_ragged_buffers() {
        assert!(matches!(
            Signals::new(3, vec![1.0; 7]),
            Err(CoreError::Ragged { len: 7, .. })
        ));
        assert!(Signals::new(0, vec![]).is_err());
    }

    #[test]
    fn select_reorders_channels() {
        let s = Signals::from_rows(3, &[[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]]).unwrap();
        let t = s.select(&[2, 0]);
        assert_eq!(t.data, vec![3.0, 1.0, 6.0, 4.0]);
        assert_eq!(t.len(), 2);
    }

    #[test]
    fn gesture_codes_round_trip() {
        for g in Gesture::ALL {
            assert_eq!(Gesture::from_code(g.code()), Some(g));
            assert_eq!(g.name().parse::<Gesture>().unwrap(), g);
        }
        assert!("wiggle".parse::<Gesture>().is_err());
    }

    #[test]
    fn phase_parses_steps() {
        assert_eq!("step40".parse::<Phase>().unwrap(), Phase::Step(40));
        assert_eq!(Phase::Step(40).name(), "step40");
        assert!("stepx".parse::<Phase>().is_err());
    }

    #[test]
    fn effective_rate_and_validation() {
        let emg = Signals::new(1, vec![0.0; 5]).unwrap();
        let mut r = Recording::new(Meta::default(), 100.0, emg);
        r.time_s = Some(vec![0.0, 0.02, 0.04, 0.06, 0.08]);
        assert!((r.effective_rate_hz().unwrap() - 50.0).abs() < 1e-9);
        assert!((r.duration_s() - 0.1).abs() < 1e-9);
        assert!(r.validate().is_ok());
        r.force.push(ForceChannel {
            name: "f".into(),
            unit: "N".into(),
            values: vec![0.0; 4],
        });
        assert!(matches!(
            r.validate(),
            Err(CoreError::LengthMismatch { got: 4, .. })
        ));
    }

    #[test]
    fn dataset_groups_by_subject_hand_session() {
        let mk = |s: &str, h: Hand| {
            let mut m = Meta {
                subject: s.into(),
                hand: h,
                ..Meta::default()
            };
            m.session = "a".into();
            Recording::new(m, 1.0, Signals::new(1, vec![0.0]).unwrap())
        };
        let d = Dataset {
            recordings: vec![
                mk("P1", Hand::Left),
                mk("P1", Hand::Right),
                mk("P0", Hand::Left),
            ],
            ..Dataset::default()
        };
        assert_eq!(d.subjects(), vec!["P0", "P1"]);
        assert_eq!(d.groups().len(), 3);
    }
}

/// Helpers for tests and examples: where the shared real data lives.
pub mod testing {
    use std::path::PathBuf;

    /// The `shared/` folder beside the repository checkout (`<repo>/../shared`), or the folder
    /// named by the `WRISTEMG_SHARED` environment variable. Tests on the real data read from
    /// here; the data is never copied into the repository.
    pub fn shared_dir() -> PathBuf {
        if let Some(p) = std::env::var_os("WRISTEMG_SHARED") {
            return PathBuf::from(p);
        }
        // crates/core -> repo root -> its parent
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../../shared")
    }

    /// `shared/data/<rel>`.
    pub fn data_path(rel: &str) -> PathBuf {
        shared_dir().join("data").join(rel)
    }

    /// `shared/golden/<rel>`.
    pub fn golden_path(rel: &str) -> PathBuf {
        shared_dir().join("golden").join(rel)
    }
}
