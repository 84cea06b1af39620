//! What a data set holds, for `wristemg inspect` (JSON and a terminal table).
//!
//! # JSON schema (stable; fields are only ever added)
//! ```text
//! {
//!   "format": "pilot-csv",            // format name, or names joined by "+" when mixed
//!   "root": "/path/given",
//!   "subjects": ["P0", ...],          // sorted, distinct
//!   "n_recordings": 36,
//!   "total_samples": 56317, "total_duration_s": 612.3,
//!   "channels": [8],                  // distinct EMG channel counts
//!   "emg_units": {"myo_counts": 36},  // recordings per EMG unit (after reading)
//!   "emg_converted": 0,               // recordings converted to Myo counts on reading
//!   "tasks": [...], "hands": [...], "sessions": [...],   // sorted, distinct
//!   "label_counts": {"neutral": 123, ...},                // labelled samples per gesture
//!   "repeated_rows": 0.22,            // over all samples
//!   "quirks": [{"kind": "...", "detail": "..."}],         // data-set level (duplicate_file, ...)
//!   "quirk_counts": {"repeated_rows": 36, ...},           // recordings having each kind
//!   "recordings": [{
//!     "path", "subject", "hand", "session", "task", "cycle" (null or n),
//!     "emg_unit"           "myo_counts" (canonical) or "unknown",
//!     "emg_stored_unit"    how the file stored it (null when the reader did not say),
//!     "emg_conversion"     "none" or the conversion applied (null when not said),
//!     "samples", "channels", "duration_s",
//!     "rate_hz"            nominal,
//!     "effective_rate_hz"  from the timestamps, else = rate_hz,
//!     "has_force", "force_unit" (null or unit of the first force channel),
//!     "repeated_rows"      fraction of samples whose EMG equals the previous sample's,
//!     "clipped"            fraction of EMG values at the int8 limits -128 / 127 (0 when the
//!                          EMG was converted from fractions of full scale),
//!     "gaps"               timestamp intervals longer than 3x the median interval,
//!     "nan"                non-finite values kept (EMG, force, IMU, time),
//!     "labels"             {gesture name: samples},
//!     "quirks"             [{"kind", "detail"}]
//!   }]
//! }
//! ```

use serde::Serialize;
use std::collections::{BTreeMap, BTreeSet};
use std::fmt;
use wristemg_core::{Dataset, Quirk, Recording};

/// One recording's line of the summary.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RecordingSummary {
    /// The file.
    pub path: String,
    /// Subject id.
    pub subject: String,
    /// Hand name.
    pub hand: String,
    /// Session id.
    pub session: String,
    /// Task.
    pub task: String,
    /// Cycle, where known.
    pub cycle: Option<u32>,
    /// The EMG unit after reading (`myo_counts`, `unknown`), see `wristemg_core::EmgUnit`.
    pub emg_unit: String,
    /// How the file stored the EMG (`meta.extra["emg_stored_unit"]`), when the reader said.
    pub emg_stored_unit: Option<String>,
    /// The conversion applied to reach `emg_unit` (`none`, `multiplied by 128 ...`).
    pub emg_conversion: Option<String>,
    /// Samples.
    pub samples: usize,
    /// EMG channels.
    pub channels: usize,
    /// Duration, s.
    pub duration_s: f64,
    /// Nominal rate, Hz.
    pub rate_hz: f64,
    /// Rate from the timestamps (else the nominal rate), Hz.
    pub effective_rate_hz: f64,
    /// True when there is at least one force channel.
    pub has_force: bool,
    /// Unit of the first force channel.
    pub force_unit: Option<String>,
    /// Fraction of samples repeating the previous sample's EMG.
    pub repeated_rows: f64,
    /// Fraction of EMG values at -128 or 127.
    pub clipped: f64,
    /// Timestamp intervals over 3x the median.
    pub gaps: usize,
    /// Non-finite values kept.
    pub nan: usize,
    /// Samples per gesture label.
    pub labels: BTreeMap<String, usize>,
    /// Quirks found while reading.
    pub quirks: Vec<Quirk>,
}

/// The summary of a data set (see the module documentation for the JSON).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Summary {
    /// Format name.
    pub format: String,
    /// The path given.
    pub root: String,
    /// Sorted subject ids.
    pub subjects: Vec<String>,
    /// Number of recordings.
    pub n_recordings: usize,
    /// Samples over all recordings.
    pub total_samples: usize,
    /// Duration over all recordings, s.
    pub total_duration_s: f64,
    /// Distinct EMG channel counts.
    pub channels: Vec<usize>,
    /// Recordings per EMG unit (`myo_counts`, `unknown`).
    pub emg_units: BTreeMap<String, usize>,
    /// Recordings whose EMG was converted to the canonical unit on reading.
    pub emg_converted: usize,
    /// Sorted distinct tasks.
    pub tasks: Vec<String>,
    /// Sorted distinct hands.
    pub hands: Vec<String>,
    /// Sorted distinct sessions.
    pub sessions: Vec<String>,
    /// Labelled samples per gesture over the set.
    pub label_counts: BTreeMap<String, usize>,
    /// Fraction of repeated rows over all samples.
    pub repeated_rows: f64,
    /// Data-set level quirks.
    pub quirks: Vec<Quirk>,
    /// Number of recordings with each quirk kind.
    pub quirk_counts: BTreeMap<String, usize>,
    /// Per recording.
    pub recordings: Vec<RecordingSummary>,
}

fn repeated(rec: &Recording) -> usize {
    let rows: Vec<&[f64]> = rec.emg.rows().collect();
    rows.windows(2).filter(|w| w[0] == w[1]).count()
}

/// Timestamp intervals longer than 3x the median interval.
pub fn gaps(time_s: &[f64]) -> usize {
    if time_s.len() < 3 {
        return 0;
    }
    let d: Vec<f64> = time_s.windows(2).map(|w| w[1] - w[0]).collect();
    let mut s = d.clone();
    s.sort_by(f64::total_cmp);
    let med = s[s.len() / 2];
    if !(med.is_finite() && med > 0.0) {
        return 0;
    }
    d.iter().filter(|&&x| x > 3.0 * med).count()
}

fn summarize_one(rec: &Recording) -> RecordingSummary {
    let n = rec.len();
    let conversion = rec.meta.extra.get("emg_conversion").cloned();
    // Clipping at the int8 limits means something only for values stored as counts.
    let converted = conversion.as_deref().is_some_and(|c| c != "none");
    let clipped = if converted || rec.emg.data.is_empty() {
        0.0
    } else {
        let c = rec
            .emg
            .data
            .iter()
            .filter(|&&v| v == -128.0 || v == 127.0)
            .count();
        c as f64 / rec.emg.data.len() as f64
    };
    let mut nan = crate::csv_input::count_non_finite(&rec.emg.data);
    for f in &rec.force {
        nan += crate::csv_input::count_non_finite(&f.values);
    }
    if let Some(i) = &rec.imu {
        nan += crate::csv_input::count_non_finite(&i.signals.data);
    }
    if let Some(t) = &rec.time_s {
        nan += crate::csv_input::count_non_finite(t);
    }
    let mut labels = BTreeMap::new();
    if let Some(g) = &rec.labels.gesture {
        for x in g.iter().flatten() {
            *labels.entry(x.name().to_string()).or_insert(0) += 1;
        }
    }
    RecordingSummary {
        path: rec.meta.source.display().to_string(),
        subject: rec.meta.subject.clone(),
        hand: rec.meta.hand.name().into(),
        session: rec.meta.session.clone(),
        task: rec.meta.task.clone(),
        cycle: rec.meta.cycle,
        emg_unit: rec.meta.emg_unit.name().into(),
        emg_stored_unit: rec.meta.extra.get("emg_stored_unit").cloned(),
        emg_conversion: conversion,
        samples: n,
        channels: rec.channels(),
        duration_s: if rec.rate_hz > 0.0 || rec.time_s.is_some() {
            rec.duration_s()
        } else {
            0.0
        },
        rate_hz: rec.rate_hz,
        effective_rate_hz: rec.effective_rate_hz().unwrap_or(rec.rate_hz),
        has_force: !rec.force.is_empty(),
        force_unit: rec.primary_force().map(|f| f.unit.clone()),
        repeated_rows: if n > 0 {
            repeated(rec) as f64 / n as f64
        } else {
            0.0
        },
        clipped,
        gaps: rec.time_s.as_deref().map_or(0, gaps),
        nan,
        labels,
        quirks: rec.quirks.clone(),
    }
}

/// Summarises a data set.
///
/// ```
/// use wristemg_core::{Dataset, Meta, Recording, Signals};
/// let rec = Recording::new(Meta::default(), 200.0, Signals::new(1, vec![1.0, 1.0, 127.0, 2.0]).unwrap());
/// let ds = Dataset { recordings: vec![rec], ..Dataset::default() };
/// let s = wristemg_io::inspect::summarize(&ds);
/// assert_eq!(s.recordings[0].repeated_rows, 0.25);
/// assert_eq!(s.recordings[0].clipped, 0.25);
/// assert!(s.to_string().contains("1 recording"));
/// ```
pub fn summarize(ds: &Dataset) -> Summary {
    let recordings: Vec<RecordingSummary> = ds.recordings.iter().map(summarize_one).collect();
    let set = |f: &dyn Fn(&RecordingSummary) -> String| -> Vec<String> {
        recordings
            .iter()
            .map(f)
            .collect::<BTreeSet<_>>()
            .into_iter()
            .collect()
    };
    let mut label_counts = BTreeMap::new();
    let mut quirk_counts = BTreeMap::new();
    for r in &recordings {
        for (k, v) in &r.labels {
            *label_counts.entry(k.clone()).or_insert(0) += v;
        }
        let kinds: BTreeSet<&str> = r.quirks.iter().map(|q| q.kind.as_str()).collect();
        for k in kinds {
            *quirk_counts.entry(k.to_string()).or_insert(0) += 1;
        }
    }
    let mut emg_units = BTreeMap::new();
    for r in &recordings {
        *emg_units.entry(r.emg_unit.clone()).or_insert(0) += 1;
    }
    let emg_converted = recordings
        .iter()
        .filter(|r| r.emg_conversion.as_deref().is_some_and(|c| c != "none"))
        .count();
    let total_samples: usize = recordings.iter().map(|r| r.samples).sum();
    let rep: f64 = recordings
        .iter()
        .map(|r| r.repeated_rows * r.samples as f64)
        .sum();
    Summary {
        format: ds.format.clone(),
        root: ds.root.display().to_string(),
        subjects: ds.subjects(),
        n_recordings: recordings.len(),
        total_samples,
        total_duration_s: recordings.iter().map(|r| r.duration_s).sum(),
        channels: recordings
            .iter()
            .map(|r| r.channels)
            .collect::<BTreeSet<_>>()
            .into_iter()
            .collect(),
        emg_units,
        emg_converted,
        tasks: set(&|r| r.task.clone()),
        hands: set(&|r| r.hand.clone()),
        sessions: set(&|r| r.session.clone()),
        label_counts,
        repeated_rows: if total_samples > 0 {
            rep / total_samples as f64
        } else {
            0.0
        },
        quirks: ds.quirks.clone(),
        quirk_counts,
        recordings,
    }
}

impl Summary {
    /// The terminal table (same as `Display`).
    pub fn render_text(&self) -> String {
        self.to_string()
    }
}

fn pct(x: f64) -> String {
    format!("{:.1}%", 100.0 * x)
}

fn labels_short(m: &BTreeMap<String, usize>) -> String {
    if m.is_empty() {
        return "-".into();
    }
    m.iter()
        .map(|(k, v)| format!("{k}:{v}"))
        .collect::<Vec<_>>()
        .join(" ")
}

/// Above this many recordings the table shows one line per subject.
const PER_RECORDING_MAX: usize = 40;

/// The line under the per-recording table that spells out its column names.
const LEGEND_RECORDINGS: &str = "(cycle: protocol repetition; ch: EMG channels; dur_s: \
    duration, s; rate: nominal rate, Hz; eff: effective rate from the timestamps, Hz; rep: \
    rows repeating the previous row's EMG (sample-and-hold); clip: EMG values at the int8 \
    limits -128/127; gaps: timestamp intervals over 3x the median; nan: non-finite values; \
    labels: samples per gesture label)";

/// The line under the per-subject table (large data sets) that spells out its column names.
const LEGEND_SUBJECTS: &str = "(recs: recordings; dur_s: total duration, s; eff: mean \
    effective rate from the timestamps, Hz; rep: rows repeating the previous row's EMG \
    (sample-and-hold); clip: EMG values at the int8 limits -128/127; tasks: distinct tasks)";

impl fmt::Display for Summary {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let n = self.n_recordings;
        writeln!(
            f,
            "{}: format {}, {} recording{}, {} subject{}",
            self.root,
            self.format,
            n,
            if n == 1 { "" } else { "s" },
            self.subjects.len(),
            if self.subjects.len() == 1 { "" } else { "s" }
        )?;
        let join = |v: &[String]| {
            let v: Vec<&str> = v
                .iter()
                .map(|s| if s.is_empty() { "(none)" } else { s.as_str() })
                .collect();
            v.join(", ")
        };
        writeln!(f, "subjects: {}", join(&self.subjects))?;
        writeln!(
            f,
            "hands: {}   sessions: {}",
            join(&self.hands),
            join(&self.sessions)
        )?;
        writeln!(f, "tasks: {}", join(&self.tasks))?;
        writeln!(
            f,
            "channels: {}",
            self.channels
                .iter()
                .map(|c| c.to_string())
                .collect::<Vec<_>>()
                .join(", ")
        )?;
        writeln!(
            f,
            "EMG unit: {}{}",
            self.emg_units
                .iter()
                .map(|(u, k)| format!("{u} ({k})"))
                .collect::<Vec<_>>()
                .join(", "),
            if self.emg_converted > 0 {
                format!(
                    "; {} recording{} converted to Myo counts on reading",
                    self.emg_converted,
                    if self.emg_converted == 1 { "" } else { "s" }
                )
            } else {
                String::new()
            }
        )?;
        writeln!(f)?;
        if n <= PER_RECORDING_MAX {
            writeln!(
                f,
                "{:<10} {:<7} {:<10} {:<16} {:>5} {:>7} {:>3} {:>7} {:>6} {:>6} {:>6} {:>6} {:>4} {:>4}  labels",
                "subject",
                "hand",
                "session",
                "task",
                "cycle",
                "samples",
                "ch",
                "dur_s",
                "rate",
                "eff",
                "rep",
                "clip",
                "gaps",
                "nan"
            )?;
            for r in &self.recordings {
                writeln!(
                    f,
                    "{:<10} {:<7} {:<10} {:<16} {:>5} {:>7} {:>3} {:>7.2} {:>6.1} {:>6.1} {:>6} {:>6} {:>4} {:>4}  {}{}",
                    r.subject,
                    r.hand,
                    if r.session.is_empty() {
                        "-"
                    } else {
                        &r.session
                    },
                    r.task,
                    r.cycle.map_or("-".into(), |c| c.to_string()),
                    r.samples,
                    r.channels,
                    r.duration_s,
                    r.rate_hz,
                    r.effective_rate_hz,
                    pct(r.repeated_rows),
                    pct(r.clipped),
                    r.gaps,
                    r.nan,
                    labels_short(&r.labels),
                    r.force_unit
                        .as_ref()
                        .map_or(String::new(), |u| format!("  force [{u}]")),
                )?;
            }
            writeln!(f, "{LEGEND_RECORDINGS}")?;
        } else {
            writeln!(
                f,
                "{:<10} {:>5} {:>8} {:>9} {:>6} {:>6} {:>6}  tasks",
                "subject", "recs", "samples", "dur_s", "eff", "rep", "clip"
            )?;
            for s in &self.subjects {
                let rs: Vec<&RecordingSummary> =
                    self.recordings.iter().filter(|r| &r.subject == s).collect();
                let samples: usize = rs.iter().map(|r| r.samples).sum();
                let w = samples.max(1) as f64;
                let eff =
                    rs.iter().map(|r| r.effective_rate_hz).sum::<f64>() / rs.len().max(1) as f64;
                let rep = rs
                    .iter()
                    .map(|r| r.repeated_rows * r.samples as f64)
                    .sum::<f64>()
                    / w;
                let clip = rs.iter().map(|r| r.clipped * r.samples as f64).sum::<f64>() / w;
                let tasks: BTreeSet<&str> = rs.iter().map(|r| r.task.as_str()).collect();
                writeln!(
                    f,
                    "{:<10} {:>5} {:>8} {:>9.1} {:>6.1} {:>6} {:>6}  {}",
                    s,
                    rs.len(),
                    samples,
                    rs.iter().map(|r| r.duration_s).sum::<f64>(),
                    eff,
                    pct(rep),
                    pct(clip),
                    tasks.len()
                )?;
            }
            writeln!(f, "{LEGEND_SUBJECTS}")?;
        }
        writeln!(f)?;
        writeln!(
            f,
            "total: {} recordings, {} samples, {:.1} s, repeated rows {}",
            n,
            self.total_samples,
            self.total_duration_s,
            pct(self.repeated_rows)
        )?;
        writeln!(f, "labels: {}", labels_short(&self.label_counts))?;
        if !self.quirk_counts.is_empty() {
            writeln!(
                f,
                "quirks (recordings): {}",
                self.quirk_counts
                    .iter()
                    .map(|(k, v)| format!("{k} {v}"))
                    .collect::<Vec<_>>()
                    .join(", ")
            )?;
        }
        for q in &self.quirks {
            writeln!(f, "data set: {}: {}", q.kind, q.detail)?;
        }
        Ok(())
    }
}
