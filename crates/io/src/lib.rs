//! Readers and the writer of wristemg: every recording format the project meets, into one
//! [`wristemg_core::Recording`] model.
//!
//! (Over 600 lines on purpose: format detection, the dispatching readers and the folder
//! walk with its cycle and depth checks are the crate's one entry point.)
//!
//! # Principal items
//! - [`read_path`]: a file or a whole folder (recursive) -> [`Dataset`], format recognised
//!   automatically ([`ReadOptions::format`] overrides), recordings in a stable order (subject,
//!   session, task, cycle, path), byte-identical files reported, channel counts checked.
//! - [`read_recording`]: one file -> [`Recording`].
//! - The formats ([`Format`]), one module each: [`pilot`] (the acquisition logger's CSV),
//!   [`myo`] (the Myo data set's raw int16 `.dat`), [`mat`] (MATLAB 5.0 MAT-files, our own
//!   reader), [`generic`] (CSV with a [`ColumnMap`]), [`wemg`] (the project's own lossless
//!   format, the only one written), [`xdf`] (LabRecorder's XDF files of Lab Streaming Layer
//!   streams).
//! - [`inspect::summarize`]: what a data set holds, for `wristemg inspect`.
//! - [`IoError`]: every failure, naming the file, the line or element and what was expected.
//!
//! Data flow: bytes -> format detection -> format parser -> `Recording` (+ quirks) ->
//! `Dataset` (sorted, checked) -> dsp / features / learn, or `inspect`, or `wemg::write`.
//!
//! # Conventions
//! - EMG comes out in one canonical unit, Myo counts ([`wristemg_core::EmgUnit::MyoCounts`],
//!   -128..127), wherever the reader knows the stored unit: the logger CSV, the Myo `.dat` and
//!   MAT-files holding int8/int16 counts are kept as they are; a MAT-file holding fractions of
//!   full scale in [-1, 1] (grip-force v1, v3, v4) is multiplied by 128 ([`FRACTION_TO_COUNTS`]),
//!   with an `emg_unit_converted` quirk. `meta.emg_unit` holds the unit,
//!   `meta.extra["emg_stored_unit"]` what the file held and `meta.extra["emg_conversion"]`
//!   what was done (`none` or the factor). A generic CSV is `Unknown` (values as stored)
//!   unless its column mapping declares `unit=counts` or `unit=fraction`; a `.wemg` file keeps
//!   the unit in its metadata. Nothing else is rescaled, filtered or resampled silently; the
//!   only resampling (a MAT force vector of another length, held onto the EMG samples) is
//!   reported as a quirk. Force keeps its stored unit ([`wristemg_core::ForceChannel::unit`]).
//! - Timestamps are kept as logged (not shifted to start at zero); `rate_hz` is the nominal
//!   rate, the effective rate comes from the timestamps ([`Recording::effective_rate_hz`]).
//! - NaN / infinity in a signal is an error by default (naming line and column);
//!   [`ReadOptions::allow_non_finite`] keeps them and reports a `nan` quirk.
//! - Anything unusual but usable becomes a [`wristemg_core::Quirk`] on the recording (or the
//!   data set), never a message on stderr. Quirks are aggregated: one entry per kind, its
//!   detail giving the number of occurrences and the first few. Every recording is checked
//!   after its reader: timestamps going backwards (`decreasing_timestamps`), repeated
//!   (`repeated_timestamps`), uneven or at odds with the nominal rate; EMG in Myo counts
//!   beyond +-128 (`out_of_range`, the armband cannot produce it).
//!
//! # Limits (untrusted input)
//! Every file is untrusted. Every size a file claims is checked against the file's real size
//! and against the documented limits of [`limits`] before anything is allocated (files of at
//! most 256 MiB, 2^22 samples and 1024 channels per recording, 2^25 values per array, CSV
//! fields of 1 KiB and lines of 1 MiB, a MAT element inflated only up to the size its tag
//! declares, never more than 256 MiB nor more than zlib's 1032:1); large buffers use
//! `try_reserve` and fail with [`IoError::OutOfMemory`] naming what was being allocated.
//! Errors quote at most 80 characters of file content. Sampling rates must lie in
//! 1..=100 000 Hz ([`IoError::Rate`] names the file and where the rate came from). Devices,
//! FIFOs and sockets are refused ([`IoError::NotRegular`]); `-` reads standard input, equally
//! bounded. Folder walks visit each folder once (canonical paths), stop 32 levels down and
//! report every skipped entry as a data-set quirk (see [`read_path`]).
//! - Channels are numbered from 0 in code, from 1 in files people read (`emg1..emgK`).
//!
//! # Example
//! ```
//! use wristemg_io::{read_path, ReadOptions};
//! let dir = tempfile::tempdir().unwrap();
//! std::fs::write(dir.path().join("a.csv"), "time,emg1,emg2,label\n0,1,2,rest\n0.005,3,4,wf\n").unwrap();
//! let ds = read_path(dir.path(), &ReadOptions::default()).unwrap();
//! assert_eq!(ds.format, "generic-csv");
//! assert_eq!(ds.recordings[0].channels(), 2);
//! assert_eq!(ds.recordings[0].rate_hz, 200.0);
//! ```
#![deny(missing_docs)]

mod csv_input;
mod error;
pub mod generic;
pub mod inspect;
pub mod limits;
pub mod mat;
pub mod myo;
pub mod pilot;
pub mod wemg;
pub mod xdf;

pub use error::IoError;
pub use generic::ColumnMap;

use limits::{QuirkLog, check_rate, clip};
use rayon::prelude::*;
use std::collections::{BTreeSet, HashMap, HashSet};
use std::hash::{Hash, Hasher};
use std::path::{Path, PathBuf};
use wristemg_core::{Dataset, EmgUnit, Meta, Quirk, Recording};

/// The recording formats this crate reads.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Format {
    /// The acquisition logger's CSV (`dm_log_*.dat.csv`).
    PilotCsv,
    /// The Myo data set's raw int16 `classe_<i>.dat`.
    MyoDat,
    /// MATLAB 5.0 MAT-file.
    Mat,
    /// Generic CSV with a column mapping.
    GenericCsv,
    /// wristemg's own `.wemg`.
    Wemg,
    /// XDF (LabRecorder's files of Lab Streaming Layer streams).
    Xdf,
}

impl Format {
    /// Every format.
    pub const ALL: [Format; 6] = [
        Format::PilotCsv,
        Format::MyoDat,
        Format::Mat,
        Format::GenericCsv,
        Format::Wemg,
        Format::Xdf,
    ];

    /// The format's name (as `--format` takes it and `Meta::format` records it).
    ///
    /// ```
    /// use wristemg_io::Format;
    /// for f in Format::ALL { assert_eq!(f.name().parse::<Format>().unwrap(), f); }
    /// ```
    pub fn name(self) -> &'static str {
        match self {
            Format::PilotCsv => "pilot-csv",
            Format::MyoDat => "myo-dat",
            Format::Mat => "mat",
            Format::GenericCsv => "generic-csv",
            Format::Wemg => "wemg",
            Format::Xdf => "xdf",
        }
    }

    /// File extensions read in this format when the format is forced on a folder.
    fn extensions(self) -> &'static [&'static str] {
        match self {
            Format::PilotCsv | Format::GenericCsv => &["csv"],
            Format::MyoDat => &["dat"],
            Format::Mat => &["mat"],
            Format::Wemg => &["wemg"],
            Format::Xdf => &["xdf"],
        }
    }
}

impl std::fmt::Display for Format {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for Format {
    type Err = IoError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let l = s.trim().to_ascii_lowercase();
        Ok(match l.as_str() {
            "pilot-csv" | "pilot" => Format::PilotCsv,
            "myo-dat" | "myo" | "dat" => Format::MyoDat,
            "mat" => Format::Mat,
            "generic-csv" | "csv" | "generic" => Format::GenericCsv,
            "wemg" => Format::Wemg,
            "xdf" => Format::Xdf,
            _ => return Err(IoError::UnknownFormatName { value: s.into() }),
        })
    }
}

/// How to read.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ReadOptions {
    /// Read everything in this format instead of recognising it.
    pub format: Option<Format>,
    /// Remove the logger's repeated (sample-and-hold) rows; recorded in a quirk.
    pub drop_repeated: bool,
    /// The generic CSV column mapping (defaults: see [`generic`]).
    pub columns: Option<ColumnMap>,
    /// Keep NaN / infinity instead of refusing the file (a `nan` quirk reports them).
    pub allow_non_finite: bool,
}

/// Adds a `nan` quirk when a recording holds non-finite values.
pub(crate) fn non_finite_quirk(rec: &Recording, quirks: &mut Vec<Quirk>) {
    let mut n = csv_input::count_non_finite(&rec.emg.data);
    for f in &rec.force {
        n += csv_input::count_non_finite(&f.values);
    }
    if let Some(i) = &rec.imu {
        n += csv_input::count_non_finite(&i.signals.data);
    }
    if let Some(t) = &rec.time_s {
        n += csv_input::count_non_finite(t);
    }
    if n > 0 {
        quirks.push(Quirk {
            kind: "nan".into(),
            detail: format!("{n} non-finite values kept as stored"),
        });
    }
}

fn first_line(bytes: &[u8]) -> String {
    let text = String::from_utf8_lossy(&bytes[..bytes.len().min(8192)]);
    text.lines()
        .find(|l| !l.trim().is_empty() && !l.starts_with('#'))
        .unwrap_or("")
        .to_string()
}

/// Recognises the format of a file from its name and first bytes; `None` when it is not a
/// recording this crate knows (e.g. the Myo data set's `experiment.csv`).
///
/// ```
/// use std::path::Path;
/// use wristemg_io::{detect_format, Format};
/// assert_eq!(detect_format(Path::new("x/classe_3.dat"), &[0; 16]), Some(Format::MyoDat));
/// assert_eq!(detect_format(Path::new("a.csv"), b"t,ch1,ch2\n"), Some(Format::GenericCsv));
/// assert_eq!(detect_format(Path::new("experiment.csv"), b"Sex,M,,\n"), None);
/// ```
pub fn detect_format(path: &Path, bytes: &[u8]) -> Option<Format> {
    let name = path.file_name()?.to_string_lossy().to_ascii_lowercase();
    let ext = path
        .extension()
        .map(|e| e.to_string_lossy().to_ascii_lowercase())
        .unwrap_or_default();
    if ext == "wemg" || wemg::sniff(bytes) {
        return Some(Format::Wemg);
    }
    if ext == "mat" || mat::sniff(bytes) {
        return Some(Format::Mat);
    }
    if ext == "xdf" || xdf::sniff(bytes) {
        return Some(Format::Xdf);
    }
    if ext == "dat" && myo::class_index(&name).is_some() {
        return Some(Format::MyoDat);
    }
    if ext == "csv" && name != "experiment.csv" {
        let line = first_line(bytes);
        if pilot::sniff(&line) {
            return Some(Format::PilotCsv);
        }
        if generic::sniff(&line) {
            return Some(Format::GenericCsv);
        }
        if name.starts_with("dm_log_") {
            return Some(Format::PilotCsv);
        }
    }
    None
}

/// Recognises a format from the content alone (standard input has no name).
fn detect_content(bytes: &[u8]) -> Option<Format> {
    if wemg::sniff(bytes) {
        return Some(Format::Wemg);
    }
    if mat::sniff(bytes) {
        return Some(Format::Mat);
    }
    if xdf::sniff(bytes) {
        return Some(Format::Xdf);
    }
    let line = first_line(bytes);
    if pilot::sniff(&line) {
        Some(Format::PilotCsv)
    } else if generic::sniff(&line) {
        Some(Format::GenericCsv)
    } else {
        None
    }
}

fn parse_as(
    format: Format,
    path: &Path,
    bytes: &[u8],
    opts: &ReadOptions,
) -> Result<Recording, IoError> {
    match format {
        Format::PilotCsv => pilot::parse(path, bytes, opts),
        Format::MyoDat => myo::parse(path, bytes),
        Format::Mat => mat::parse_recording(path, bytes, opts),
        Format::Xdf => xdf::parse(path, bytes, opts),
        Format::GenericCsv => generic::parse(path, bytes, opts),
        Format::Wemg => {
            let mut rec = wemg::parse(path, bytes, opts.allow_non_finite)?;
            // Through the data-set reader a .wemg recording names the file it was read from;
            // where it first came from is kept in `extra` (`wemg::read` keeps it unchanged).
            if rec.meta.source != path {
                let origin = rec.meta.source.display().to_string();
                rec.meta.extra.insert("origin_source".into(), origin);
                rec.meta.source = path.to_path_buf();
            }
            if rec.meta.format != Format::Wemg.name() {
                let origin = std::mem::replace(&mut rec.meta.format, Format::Wemg.name().into());
                rec.meta.extra.insert("origin_format".into(), origin);
            }
            Ok(rec)
        }
    }
    .and_then(|mut rec| {
        check_recording(path, &mut rec)?;
        Ok(rec)
    })
}

/// Multiplier from a fraction of full scale (-1..1) to Myo counts (-128..128).
pub const FRACTION_TO_COUNTS: f64 = 128.0;

/// Records the stored EMG unit and the conversion applied (`meta.extra["emg_stored_unit"]`,
/// `["emg_conversion"]`) and sets `meta.emg_unit`.
pub(crate) fn set_emg_unit(meta: &mut Meta, unit: EmgUnit, stored: &str, conversion: &str) {
    meta.emg_unit = unit;
    meta.extra.insert("emg_stored_unit".into(), stored.into());
    meta.extra
        .insert("emg_conversion".into(), conversion.into());
}

/// Converts EMG stored as fractions of full scale to Myo counts, in place, with a quirk.
pub(crate) fn fraction_to_counts(
    rec_meta: &mut Meta,
    data: &mut [f64],
    stored: &str,
    quirks: &mut Vec<Quirk>,
) {
    for v in data.iter_mut() {
        *v *= FRACTION_TO_COUNTS;
    }
    set_emg_unit(
        rec_meta,
        EmgUnit::MyoCounts,
        stored,
        "multiplied by 128 (fraction of full scale to Myo counts)",
    );
    quirks.push(Quirk {
        kind: "emg_unit_converted".into(),
        detail: format!(
            "EMG stored as {stored}; multiplied by 128 to Myo counts (the canonical unit)"
        ),
    });
}

/// The checks every recording passes after its reader: a possible nominal rate, quirks for
/// decreasing / repeated / uneven timestamps and for EMG beyond the device's range, and one
/// quirk per kind.
fn check_recording(path: &Path, rec: &mut Recording) -> Result<(), IoError> {
    check_rate(path, rec.rate_hz, "the format's nominal rate")?;
    let mut log = QuirkLog::default();
    for q in std::mem::take(&mut rec.quirks) {
        log.push_quirk(q);
    }
    let mut found = Vec::new();
    if let Some(t) = &rec.time_s {
        timestamp_quirks(t, rec.rate_hz, &mut found);
    }
    range_quirk(rec, &mut found);
    // A .wemg file carries the quirks of its first reading; those are not repeated.
    for q in found {
        if !log.has(&q.kind) {
            log.push_quirk(q);
        }
    }
    rec.quirks = log.into_vec();
    Ok(())
}

/// An `out_of_range` quirk when EMG in Myo counts goes beyond what the device can produce.
fn range_quirk(rec: &Recording, quirks: &mut Vec<Quirk>) {
    let Some(fs) = rec.meta.emg_unit.full_scale() else {
        return;
    };
    let ch = rec.channels().max(1);
    let mut n = 0usize;
    let mut worst = 0.0f64;
    let mut first = None;
    for (k, &v) in rec.emg.data.iter().enumerate() {
        if v.is_finite() && v.abs() > fs {
            n += 1;
            worst = worst.max(v.abs());
            first.get_or_insert(k);
        }
    }
    if let Some(k) = first {
        quirks.push(Quirk {
            kind: "out_of_range".into(),
            detail: format!(
                "{n} EMG values beyond +-{fs} Myo counts, which the armband cannot produce \
                 (largest |x| {worst:e}; first at sample {}, channel {})",
                k / ch,
                k % ch + 1
            ),
        });
    }
}

/// Reports decreasing (reordered), repeated and uneven timestamps, and an effective rate far
/// from the nominal.
pub(crate) fn timestamp_quirks(t: &[f64], nominal_hz: f64, quirks: &mut Vec<Quirk>) {
    if t.len() < 2 {
        return;
    }
    let mut back = 0usize;
    let mut first_back = None;
    let mut same = 0usize;
    for (i, w) in t.windows(2).enumerate() {
        let d = w[1] - w[0];
        if d < 0.0 {
            back += 1;
            first_back.get_or_insert((i + 1, w[0], w[1]));
        } else if d == 0.0 {
            same += 1;
        }
    }
    if let Some((i, a, b)) = first_back {
        quirks.push(Quirk {
            kind: "decreasing_timestamps".into(),
            detail: format!(
                "{back} timestamps are earlier than the one before (first at sample {i}: {a} s \
                 then {b} s); samples may be out of order; kept as logged"
            ),
        });
    }
    if same > 0 {
        quirks.push(Quirk {
            kind: "repeated_timestamps".into(),
            detail: format!("{same} timestamp intervals are zero (kept as logged)"),
        });
    }
    if t.len() < 3 {
        return;
    }
    let mut d: Vec<f64> = t
        .windows(2)
        .map(|w| w[1] - w[0])
        .filter(|x| x.is_finite())
        .collect();
    if d.is_empty() {
        return;
    }
    d.sort_by(f64::total_cmp);
    let (lo, med, hi) = (d[0], d[d.len() / 2], d[d.len() - 1]);
    // More than 10% between the shortest and the longest interval: the samples are not on a
    // regular grid, so anything assuming one (filters, windows in samples) is approximate.
    if med > 0.0 && hi > 1.1 * lo {
        quirks.push(Quirk {
            kind: "uneven_timestamps".into(),
            detail: format!(
                "sample intervals range {:.2}..{:.2} ms (median {:.2} ms)",
                lo * 1e3,
                hi * 1e3,
                med * 1e3
            ),
        });
    }
    let span = t[t.len() - 1] - t[0];
    if span.is_finite() && span > 0.0 && nominal_hz > 0.0 {
        let eff = (t.len() - 1) as f64 / span;
        if (eff / nominal_hz - 1.0).abs() > 0.05 {
            quirks.push(Quirk {
                kind: "rate_mismatch".into(),
                detail: format!(
                    "effective rate {eff:.2} Hz differs from the nominal {nominal_hz} Hz by more than 5%"
                ),
            });
        }
    }
}

/// Reads one recording file, recognising its format unless `opts.format` names one.
///
/// `-` (or `/dev/stdin`) reads standard input, bounded like a file; its format is recognised
/// from the content when `opts.format` does not name it. Devices, FIFOs and sockets are refused.
pub fn read_recording(path: &Path, opts: &ReadOptions) -> Result<Recording, IoError> {
    let bytes = csv_input::read_bytes(path)?;
    let detected = if csv_input::is_stdin(path) {
        detect_content(&bytes)
    } else {
        detect_format(path, &bytes)
    };
    let format = match opts.format.or(detected) {
        Some(f) => f,
        None => {
            return Err(IoError::UnknownFormat {
                path: path.to_path_buf(),
                detail: "not .wemg, .mat, .xdf, classe_<i>.dat, or a CSV with emg*/ch* or logger columns"
                    .into(),
            });
        }
    };
    parse_as(format, path, &bytes, opts)
}

/// What a folder walk found, and what it skipped (as data-set quirks).
#[derive(Default)]
struct Walk {
    files: Vec<PathBuf>,
    /// Canonical paths of the folders visited: none is visited twice, so links to a parent
    /// (loops) or to a sibling end there.
    folders: HashSet<PathBuf>,
    /// Canonical path of each file taken -> the path it was first reached by.
    seen: HashMap<PathBuf, PathBuf>,
    warnings: QuirkLog,
}

fn walk(dir: &Path, depth: u32, w: &mut Walk) {
    let rd = match std::fs::read_dir(dir) {
        Ok(rd) => rd,
        Err(e) => {
            w.warnings.push(
                "unreadable",
                format!("folder {} skipped: {e}", dir.display()),
            );
            return;
        }
    };
    let mut entries = Vec::new();
    for e in rd {
        match e {
            Ok(e) => {
                let p = e.path();
                if !p
                    .file_name()
                    .is_some_and(|n| n.to_string_lossy().starts_with('.'))
                {
                    entries.push(p);
                }
            }
            Err(e) => w.warnings.push(
                "unreadable",
                format!("an entry of {} skipped: {e}", dir.display()),
            ),
        }
    }
    entries.sort();
    for p in entries {
        let md = match std::fs::metadata(&p) {
            Ok(md) => md,
            Err(e) => {
                w.warnings.push(
                    "unreadable",
                    format!("{} skipped (a dangling link?): {e}", p.display()),
                );
                continue;
            }
        };
        let canon = match std::fs::canonicalize(&p) {
            Ok(c) => c,
            Err(e) => {
                w.warnings
                    .push("unreadable", format!("{} skipped: {e}", p.display()));
                continue;
            }
        };
        if md.is_dir() {
            if w.folders.contains(&canon) {
                let here = std::fs::canonicalize(dir).unwrap_or_else(|_| dir.to_path_buf());
                let kind = if here.starts_with(&canon) {
                    "symlink_loop"
                } else {
                    "revisited_folder"
                };
                w.warnings.push(
                    kind,
                    format!(
                        "{} leads to {}, already visited; skipped",
                        p.display(),
                        canon.display()
                    ),
                );
                continue;
            }
            if depth + 1 > limits::MAX_DEPTH {
                w.warnings.push(
                    "too_deep",
                    format!(
                        "folder {} is more than {} levels down; skipped",
                        p.display(),
                        limits::MAX_DEPTH
                    ),
                );
                continue;
            }
            w.folders.insert(canon);
            walk(&p, depth + 1, w);
        } else if md.is_file() {
            if let Some(first) = w.seen.get(&canon) {
                w.warnings.push(
                    "linked_file",
                    format!(
                        "{} is {} reached by another path; read once",
                        p.display(),
                        first.display()
                    ),
                );
                continue;
            }
            w.seen.insert(canon, p.clone());
            w.files.push(p);
        } else {
            w.warnings.push(
                "not_regular_file",
                format!(
                    "{} is a {}; skipped",
                    p.display(),
                    csv_input::kind_of(&md.file_type())
                ),
            );
        }
    }
}

fn hash_bytes(b: &[u8]) -> u64 {
    let mut h = std::collections::hash_map::DefaultHasher::new();
    b.hash(&mut h);
    h.finish()
}

/// Reads a file or every recording under a folder (recursively) into a data set.
///
/// Files that are not recordings (README, `experiment.csv`, ...) are skipped (counted in a
/// data-set quirk `ignored_files`); a folder with no recording at all is an error. All
/// recordings must have the same EMG channel count. Byte-identical files are reported as a
/// data-set quirk `duplicate_file` (and on the later copy); both copies are kept.
///
/// The walk never visits a folder twice (canonical paths): links back to a parent, links to a
/// folder already read, files reached twice, folders deeper than [`limits::MAX_DEPTH`],
/// unreadable entries and non-regular files (FIFOs, devices) are skipped and each reported
/// as a data-set quirk (`symlink_loop`, `revisited_folder`, `linked_file`, `too_deep`,
/// `unreadable`, `not_regular_file`). A path that is itself a device, FIFO or socket is an
/// error; `-` reads one recording from standard input.
pub fn read_path(path: &Path, opts: &ReadOptions) -> Result<Dataset, IoError> {
    let mut ds = Dataset {
        root: path.to_path_buf(),
        ..Dataset::default()
    };
    let md = if csv_input::is_stdin(path) {
        None
    } else {
        let md = std::fs::metadata(path).map_err(|e| IoError::io(path, e))?;
        if !md.is_file() && !md.is_dir() {
            return Err(IoError::NotRegular {
                path: path.to_path_buf(),
                kind: csv_input::kind_of(&md.file_type()),
            });
        }
        Some(md)
    };
    if md.as_ref().is_none_or(|m| m.is_file()) {
        let rec = read_recording(path, opts)?;
        ds.format = opts
            .format
            .map(|f| f.name().to_string())
            .unwrap_or_else(|| rec.meta.format.clone());
        ds.recordings.push(rec);
        return Ok(ds);
    }
    let mut w = Walk::default();
    w.folders
        .insert(std::fs::canonicalize(path).map_err(|e| IoError::io(path, e))?);
    walk(path, 0, &mut w);
    let files = std::mem::take(&mut w.files);
    let mut formats = BTreeSet::new();
    let mut ignored = Vec::new();
    let mut seen: HashMap<(usize, u64), PathBuf> = HashMap::new();
    let mut picked: Vec<(&PathBuf, Format)> = Vec::new();
    for f in &files {
        let name = f
            .file_name()
            .map(|n| n.to_string_lossy().to_ascii_lowercase())
            .unwrap_or_default();
        let format = match opts.format {
            Some(fmt) => {
                let ext = f
                    .extension()
                    .map(|e| e.to_string_lossy().to_ascii_lowercase())
                    .unwrap_or_default();
                (fmt.extensions().contains(&ext.as_str()) && name != "experiment.csv")
                    .then_some(fmt)
            }
            None => {
                // Detection needs only the start of the file; read it whole only if it is a
                // recording.
                match csv_input::read_head(f, 8192) {
                    Ok(head) => detect_format(f, &head),
                    Err(e) => {
                        w.warnings
                            .push("unreadable", format!("skipped: {}", clip(&e.to_string())));
                        continue;
                    }
                }
            }
        };
        let Some(format) = format else {
            if name != "experiment.csv" {
                ignored.push(f.clone());
            }
            continue;
        };
        picked.push((f, format));
    }
    // The recordings are read and parsed in parallel (rayon), then taken in the walk's
    // order: the same dataset, and the same first error, as one after the other.
    let parsed: Vec<Result<(Recording, usize, u64), IoError>> = picked
        .par_iter()
        .map(|&(f, format)| {
            let bytes = csv_input::read_bytes(f)?;
            let rec = parse_as(format, f, &bytes, opts)?;
            Ok((rec, bytes.len(), hash_bytes(&bytes)))
        })
        .collect();
    for (&(f, format), r) in picked.iter().zip(parsed) {
        let (mut rec, len, hash) = r?;
        let key = (len, hash);
        if let Some(first) = seen.get(&key) {
            // Compared byte for byte (the hash only finds candidates).
            let same = match (csv_input::read_bytes(first), csv_input::read_bytes(f)) {
                (Ok(a), Ok(b)) => a == b,
                _ => false,
            };
            if same {
                let q = Quirk {
                    kind: "duplicate_file".into(),
                    detail: format!(
                        "{} is a byte-identical copy of {}",
                        f.display(),
                        first.display()
                    ),
                };
                rec.quirks.push(q.clone());
                ds.quirks.push(q);
            }
        } else {
            seen.insert(key, f.clone());
        }
        formats.insert(format);
        ds.recordings.push(rec);
    }
    let warnings = w.warnings.into_vec();
    if ds.recordings.is_empty() {
        let skipped: Vec<String> = warnings.iter().map(|q| q.kind.clone()).collect();
        return Err(IoError::NoRecordings {
            path: path.to_path_buf(),
            detail: format!(
                "{} files looked at{}{}; expected .wemg, .mat, classe_<i>.dat, logger or generic CSV",
                files.len(),
                opts.format
                    .map_or(String::new(), |f| format!(" for format {f}")),
                if skipped.is_empty() {
                    String::new()
                } else {
                    format!(", entries skipped: {}", skipped.join(", "))
                }
            ),
        });
    }
    ds.quirks.extend(warnings);
    if !ignored.is_empty() {
        let shown: Vec<String> = ignored
            .iter()
            .take(5)
            .map(|p| p.display().to_string())
            .collect();
        ds.quirks.push(Quirk {
            kind: "ignored_files".into(),
            detail: format!(
                "{} files not recognised as recordings: {}{}",
                ignored.len(),
                shown.join(", "),
                if ignored.len() > 5 { ", ..." } else { "" }
            ),
        });
    }
    let first = &ds.recordings[0];
    for r in &ds.recordings[1..] {
        if r.channels() != first.channels() {
            return Err(IoError::ChannelMismatch {
                first: first.meta.source.clone(),
                first_channels: first.channels(),
                second: r.meta.source.clone(),
                second_channels: r.channels(),
            });
        }
    }
    ds.recordings.sort_by(|a, b| {
        let k = |r: &Recording| {
            (
                r.meta.subject.clone(),
                r.meta.session.clone(),
                r.meta.task.clone(),
                r.meta.cycle,
                r.meta.source.clone(),
            )
        };
        k(a).cmp(&k(b))
    });
    ds.format = formats
        .iter()
        .map(|f| f.name())
        .collect::<Vec<_>>()
        .join("+");
    if formats.len() > 1 {
        ds.quirks.push(Quirk {
            kind: "mixed_formats".into(),
            detail: format!("the folder holds several formats: {}", ds.format),
        });
    }
    ds.quirks = limits::merge_quirks(std::mem::take(&mut ds.quirks));
    Ok(ds)
}
