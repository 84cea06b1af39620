//! Readers and the writer of wristemg: every recording format the project meets, into one
//! [`wristemg_core::Recording`] model.
//!
//! # Principal items
//! - [`read_path`]: a file or a whole folder (recursive) -> [`Dataset`], format recognised
//!   automatically ([`ReadOptions::format`] overrides), recordings in a stable order (subject,
//!   session, task, cycle, path), byte-identical files reported, channel counts checked.
//! - [`read_recording`]: one file -> [`Recording`].
//! - The formats ([`Format`]), one module each: [`pilot`] (the acquisition logger's CSV),
//!   [`myo`] (the Myo data set's raw int16 `.dat`), [`mat`] (MATLAB 5.0 MAT-files, our own
//!   reader), [`generic`] (CSV with a [`ColumnMap`]), [`wemg`] (the project's own lossless
//!   format, the only one written).
//! - [`inspect::summarize`]: what a data set holds, for `wristemg inspect`.
//! - [`IoError`]: every failure, naming the file, the line or element and what was expected.
//!
//! Data flow: bytes -> format detection -> format parser -> `Recording` (+ quirks) ->
//! `Dataset` (sorted, checked) -> dsp / features / learn, or `inspect`, or `wemg::write`.
//!
//! # Conventions
//! - Values are kept exactly as stored: Myo counts stay counts (-128..127), a MAT-file's
//!   normalised EMG stays a fraction of full scale; `meta.extra["emg_unit"]` says which
//!   (`counts` / `fraction`). Nothing is rescaled, filtered or resampled silently; the only
//!   resampling (a MAT force vector of another length, held onto the EMG samples) is reported
//!   as a quirk.
//! - Timestamps are kept as logged (not shifted to start at zero); `rate_hz` is the nominal
//!   rate, the effective rate comes from the timestamps ([`Recording::effective_rate_hz`]).
//! - NaN / infinity in a signal is an error by default (naming line and column);
//!   [`ReadOptions::allow_non_finite`] keeps them and reports a `nan` quirk.
//! - Anything unusual but usable becomes a [`wristemg_core::Quirk`] on the recording (or the
//!   data set), never a message on stderr.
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

mod error;
pub mod generic;
pub mod inspect;
pub mod mat;
pub mod myo;
pub mod pilot;
mod text;
pub mod wemg;

pub use error::IoError;
pub use generic::ColumnMap;

use std::collections::{BTreeSet, HashMap};
use std::hash::{Hash, Hasher};
use std::path::{Path, PathBuf};
use wristemg_core::{Dataset, Quirk, Recording};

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
}

impl Format {
    /// Every format.
    pub const ALL: [Format; 5] = [
        Format::PilotCsv,
        Format::MyoDat,
        Format::Mat,
        Format::GenericCsv,
        Format::Wemg,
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
        }
    }

    /// File extensions read in this format when the format is forced on a folder.
    fn extensions(self) -> &'static [&'static str] {
        match self {
            Format::PilotCsv | Format::GenericCsv => &["csv"],
            Format::MyoDat => &["dat"],
            Format::Mat => &["mat"],
            Format::Wemg => &["wemg"],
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
    let mut n = text::count_non_finite(&rec.emg.data);
    for f in &rec.force {
        n += text::count_non_finite(&f.values);
    }
    if let Some(i) = &rec.imu {
        n += text::count_non_finite(&i.signals.data);
    }
    if let Some(t) = &rec.time_s {
        n += text::count_non_finite(t);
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
}

/// Reads one recording file, recognising its format unless `opts.format` names one.
pub fn read_recording(path: &Path, opts: &ReadOptions) -> Result<Recording, IoError> {
    let bytes = text::read_bytes(path)?;
    let format = match opts.format.or_else(|| detect_format(path, &bytes)) {
        Some(f) => f,
        None => {
            return Err(IoError::UnknownFormat {
                path: path.to_path_buf(),
                detail: "not .wemg, .mat, classe_<i>.dat, or a CSV with emg*/ch* or logger columns"
                    .into(),
            });
        }
    };
    parse_as(format, path, &bytes, opts)
}

fn walk(dir: &Path, depth: u32, out: &mut Vec<PathBuf>) -> Result<(), IoError> {
    // A depth limit guards against symbolic-link loops.
    if depth > 32 {
        return Ok(());
    }
    let mut entries: Vec<PathBuf> = std::fs::read_dir(dir)
        .map_err(|e| IoError::io(dir, e))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            !p.file_name()
                .is_some_and(|n| n.to_string_lossy().starts_with('.'))
        })
        .collect();
    entries.sort();
    for p in entries {
        let md = std::fs::metadata(&p).map_err(|e| IoError::io(&p, e))?;
        if md.is_dir() {
            walk(&p, depth + 1, out)?;
        } else if md.is_file() {
            out.push(p);
        }
    }
    Ok(())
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
pub fn read_path(path: &Path, opts: &ReadOptions) -> Result<Dataset, IoError> {
    let md = std::fs::metadata(path).map_err(|e| IoError::io(path, e))?;
    let mut ds = Dataset {
        root: path.to_path_buf(),
        ..Dataset::default()
    };
    if md.is_file() {
        let rec = read_recording(path, opts)?;
        ds.format = opts
            .format
            .map(|f| f.name().to_string())
            .unwrap_or_else(|| rec.meta.format.clone());
        ds.recordings.push(rec);
        return Ok(ds);
    }
    let mut files = Vec::new();
    walk(path, 0, &mut files)?;
    let mut formats = BTreeSet::new();
    let mut ignored = Vec::new();
    let mut seen: HashMap<(usize, u64), PathBuf> = HashMap::new();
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
                let head = read_head(f)?;
                detect_format(f, &head)
            }
        };
        let Some(format) = format else {
            if name != "experiment.csv" {
                ignored.push(f.clone());
            }
            continue;
        };
        let bytes = text::read_bytes(f)?;
        let mut rec = parse_as(format, f, &bytes, opts)?;
        let key = (bytes.len(), hash_bytes(&bytes));
        if let Some(first) = seen.get(&key) {
            let same = std::fs::read(first).map(|b| b == bytes).unwrap_or(false);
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
    if ds.recordings.is_empty() {
        return Err(IoError::NoRecordings {
            path: path.to_path_buf(),
            detail: format!(
                "{} files looked at{}; expected .wemg, .mat, classe_<i>.dat, logger or generic CSV",
                files.len(),
                opts.format
                    .map_or(String::new(), |f| format!(" for format {f}"))
            ),
        });
    }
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
    Ok(ds)
}

fn read_head(path: &Path) -> Result<Vec<u8>, IoError> {
    use std::io::Read;
    let f = std::fs::File::open(path).map_err(|e| IoError::io(path, e))?;
    let mut buf = Vec::with_capacity(8192);
    f.take(8192)
        .read_to_end(&mut buf)
        .map_err(|e| IoError::io(path, e))?;
    Ok(buf)
}
