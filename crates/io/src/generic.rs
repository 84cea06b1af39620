//! Generic CSV: a header row, then one row per sample, columns chosen by a [`ColumnMap`].
//!
//! # The mapping option
//! A [`ColumnMap`] parses from a short text, `key=value` pairs separated by commas, lists
//! inside a value separated by `;`, a trailing `*` meaning "every column starting with":
//!
//! ```text
//! time=t,emg=ch*,force=F,label=gesture,rate=200
//! emg=a;b;c,force=grip;pinch,force_unit=N,phase=stage
//! ```
//!
//! Keys: `time` (timestamp column, seconds), `emg` (channel columns, in the order given; a
//! pattern expands in header order), `force` (force columns), `force_unit` (their unit;
//! default `unknown`), `label` (gesture names or codes, parsed by `Gesture::from_str`; empty =
//! unlabelled), `phase` (`rest`/`hold`/`relax`/`step<N>`), `rate` (nominal rate in Hz,
//! 1..=100000), `unit` (the EMG's stored unit: `counts` / `myo_counts` kept as they are,
//! `fraction` of full scale multiplied by 128 to Myo counts, `unknown`; without it the
//! recording's `meta.emg_unit` is `Unknown`).
//!
//! Without a mapping (or for keys it leaves out) the defaults are: time = a column named
//! `time` or `time_s`; emg = every column whose name starts with `emg` or `ch`; force = every
//! column starting with `force`; label = `label` or `gesture`; phase = `phase` (names compared
//! ignoring case). The rate defaults to 1 / the median timestamp interval, or 200 Hz (the Myo
//! rate) with a quirk when there is no time column. Other columns are ignored (reported as a
//! quirk). Lines starting with `#` are comments, so `.wemg` files also read as generic CSV.
//!
//! Metadata: the subject is the name of the folder holding the file, the task is the file
//! stem; hand and session are unknown. Labels, when a label or phase column exists, have
//! `LabelSource::Stored`.

use crate::csv_input::{csv_reader, next_record, parse_num};
use crate::limits::{
    MAX_CHANNELS, MAX_RATE_HZ, MAX_SAMPLES, MIN_RATE_HZ, check_count, check_rate, clip,
};
use crate::{IoError, ReadOptions};
use std::path::Path;
use std::str::FromStr;
use wristemg_core::{
    EmgUnit, ForceChannel, Gesture, LabelSource, Labels, Meta, Phase, Quirk, Recording, Signals,
};

/// Which columns of a generic CSV hold what. Empty / `None` fields use the defaults (see the
/// module documentation).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ColumnMap {
    /// The timestamp column (seconds).
    pub time: Option<String>,
    /// EMG channel columns: exact names or prefixes ending in `*`.
    pub emg: Vec<String>,
    /// Force columns: exact names or prefixes ending in `*`.
    pub force: Vec<String>,
    /// The unit of the force columns.
    pub force_unit: Option<String>,
    /// The gesture label column.
    pub label: Option<String>,
    /// The protocol phase column.
    pub phase: Option<String>,
    /// The nominal sampling rate, Hz.
    pub rate_hz: Option<f64>,
    /// The unit the EMG columns are stored in (`unit=`); without it the recording's
    /// [`EmgUnit`] is `Unknown` and values are kept as stored.
    pub emg_unit: Option<StoredUnit>,
}

/// The EMG unit a generic CSV declares with `unit=`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StoredUnit {
    /// Myo counts (`unit=counts` or `unit=myo_counts`): kept as they are.
    MyoCounts,
    /// Fractions of full scale in [-1, 1] (`unit=fraction`): multiplied by 128 to Myo counts.
    Fraction,
    /// Not known (`unit=unknown`, the default): kept as stored.
    Unknown,
}

impl FromStr for ColumnMap {
    type Err = IoError;

    /// ```
    /// use wristemg_io::ColumnMap;
    /// let m: ColumnMap = "time=t,emg=ch*,force=F,label=gesture,rate=200".parse().unwrap();
    /// assert_eq!(m.emg, vec!["ch*"]);
    /// assert_eq!(m.rate_hz, Some(200.0));
    /// assert!("emg".parse::<ColumnMap>().is_err());
    /// ```
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let bad = |reason: String| IoError::BadOption {
            option: s.to_string(),
            reason,
        };
        let mut m = ColumnMap::default();
        for part in s.split(',').map(str::trim).filter(|p| !p.is_empty()) {
            let (k, v) = part
                .split_once('=')
                .ok_or_else(|| bad(format!("'{}' is not key=value", clip(part))))?;
            let v = v.trim();
            if v.is_empty() {
                return Err(bad(format!("'{}' has an empty value", clip(k))));
            }
            let list = || {
                v.split(';')
                    .map(|x| x.trim().to_string())
                    .filter(|x| !x.is_empty())
                    .collect()
            };
            match k.trim() {
                "time" => m.time = Some(v.into()),
                "emg" => m.emg = list(),
                "force" => m.force = list(),
                "force_unit" => m.force_unit = Some(v.into()),
                "label" | "gesture" => m.label = Some(v.into()),
                "phase" => m.phase = Some(v.into()),
                "rate" | "rate_hz" => {
                    let r: f64 = v
                        .parse()
                        .map_err(|_| bad(format!("rate '{}' is not a number", clip(v))))?;
                    if !(r.is_finite() && (MIN_RATE_HZ..=MAX_RATE_HZ).contains(&r)) {
                        return Err(bad(format!(
                            "rate '{}' must be a number of Hz in {MIN_RATE_HZ}..={MAX_RATE_HZ}",
                            clip(v)
                        )));
                    }
                    m.rate_hz = Some(r);
                }
                "unit" | "emg_unit" => {
                    m.emg_unit = Some(match v.to_ascii_lowercase().as_str() {
                        "counts" | "myo_counts" => StoredUnit::MyoCounts,
                        "fraction" => StoredUnit::Fraction,
                        "unknown" => StoredUnit::Unknown,
                        _ => {
                            return Err(bad(format!(
                                "unit '{}' (expected counts, myo_counts, fraction or unknown)",
                                clip(v)
                            )));
                        }
                    });
                }
                other => {
                    return Err(bad(format!(
                        "unknown key '{}' (expected time, emg, force, force_unit, label, \
                         phase, rate, unit)",
                        clip(other)
                    )));
                }
            }
        }
        Ok(m)
    }
}

/// Column indices resolved against a header.
struct Resolved {
    time: Option<usize>,
    emg: Vec<usize>,
    force: Vec<usize>,
    label: Option<usize>,
    phase: Option<usize>,
}

fn resolve_one(header: &[String], name: &str) -> Option<usize> {
    header
        .iter()
        .position(|h| h == name)
        .or_else(|| header.iter().position(|h| h.eq_ignore_ascii_case(name)))
}

fn resolve_list(
    header: &[String],
    pats: &[String],
    path: &Path,
    what: &str,
) -> Result<Vec<usize>, IoError> {
    let mut out = Vec::new();
    for p in pats {
        if let Some(prefix) = p.strip_suffix('*') {
            let pl = prefix.to_ascii_lowercase();
            let found: Vec<usize> = (0..header.len())
                .filter(|&i| header[i].to_ascii_lowercase().starts_with(&pl))
                .collect();
            if found.is_empty() {
                return Err(IoError::Missing {
                    path: path.to_path_buf(),
                    what: format!("{what} columns matching '{}'", clip(p)),
                    expected: format!("a header column starting with '{}'", clip(prefix)),
                });
            }
            out.extend(found);
        } else {
            out.push(resolve_one(header, p).ok_or_else(|| IoError::Missing {
                path: path.to_path_buf(),
                what: format!("{what} column '{}'", clip(p)),
                expected: format!("one of the header's columns: {}", clip(&header.join(", "))),
            })?);
        }
    }
    Ok(out)
}

fn resolve(header: &[String], map: &ColumnMap, path: &Path) -> Result<Resolved, IoError> {
    let named = |opt: &Option<String>,
                 defaults: &[&str],
                 what: &str|
     -> Result<Option<usize>, IoError> {
        match opt {
            Some(n) => resolve_one(header, n)
                .map(Some)
                .ok_or_else(|| IoError::Missing {
                    path: path.to_path_buf(),
                    what: format!("{what} column '{}'", clip(n)),
                    expected: format!("one of the header's columns: {}", clip(&header.join(", "))),
                }),
            None => Ok(defaults.iter().find_map(|d| resolve_one(header, d))),
        }
    };
    let time = named(&map.time, &["time", "time_s"], "time")?;
    let label = named(&map.label, &["label", "gesture"], "label")?;
    let phase = named(&map.phase, &["phase"], "phase")?;
    let taken = |i: usize| Some(i) == time || Some(i) == label || Some(i) == phase;
    let emg = if map.emg.is_empty() {
        (0..header.len())
            .filter(|&i| {
                let l = header[i].to_ascii_lowercase();
                !taken(i) && (l.starts_with("emg") || l.starts_with("ch"))
            })
            .collect()
    } else {
        resolve_list(header, &map.emg, path, "EMG")?
    };
    if emg.is_empty() {
        return Err(IoError::Missing {
            path: path.to_path_buf(),
            what: "EMG columns".into(),
            expected: "columns named emg*/ch*, or a mapping such as emg=name1;name2".into(),
        });
    }
    let force = if map.force.is_empty() {
        (0..header.len())
            .filter(|&i| !taken(i) && header[i].to_ascii_lowercase().starts_with("force"))
            .collect()
    } else {
        resolve_list(header, &map.force, path, "force")?
    };
    Ok(Resolved {
        time,
        emg,
        force,
        label,
        phase,
    })
}

/// True when a header line holds at least one default EMG column (for format detection).
pub(crate) fn sniff(first_line: &str) -> bool {
    first_line.split(',').any(|c| {
        let l = c.trim().trim_matches('"').to_ascii_lowercase();
        l.starts_with("emg") || l.starts_with("ch")
    })
}

/// Reads one generic CSV file.
pub fn read(path: &Path, opts: &ReadOptions) -> Result<Recording, IoError> {
    let bytes = crate::csv_input::read_bytes(path)?;
    parse(path, &bytes, opts)
}

/// Parses the bytes of a generic CSV file.
pub fn parse(path: &Path, bytes: &[u8], opts: &ReadOptions) -> Result<Recording, IoError> {
    let default_map = ColumnMap::default();
    let map = opts.columns.as_ref().unwrap_or(&default_map);
    let mut rdr = csv_reader(bytes, true);
    let mut rec = csv::StringRecord::new();
    let Some(header_line) = next_record(&mut rdr, &mut rec, path)? else {
        return Err(IoError::Empty {
            path: path.to_path_buf(),
            expected: "a CSV header row and data rows",
        });
    };
    let header: Vec<String> = rec.iter().map(|s| s.trim().to_string()).collect();
    let cols = resolve(&header, map, path)?;
    let width = header.len();
    let ch = cols.emg.len();
    check_count(path, "EMG columns", ch, MAX_CHANNELS)?;
    check_count(path, "force columns", cols.force.len(), MAX_CHANNELS)?;
    let mut time = Vec::new();
    let mut emg = Vec::new();
    let mut force: Vec<Vec<f64>> = vec![Vec::new(); cols.force.len()];
    let mut gestures = Vec::new();
    let mut phases = Vec::new();
    let mut rows = 0usize;
    while let Some(line) = next_record(&mut rdr, &mut rec, path)? {
        if rec.len() != width {
            return Err(IoError::ColumnCount {
                path: path.to_path_buf(),
                line,
                expected: width,
                got: rec.len(),
                context: format!("the header on line {header_line}"),
            });
        }
        if rows >= MAX_SAMPLES {
            return Err(IoError::TooLarge {
                path: path.to_path_buf(),
                what: format!("line {line}: more than {MAX_SAMPLES} data rows"),
                limit: format!("at most {MAX_SAMPLES} samples per recording"),
            });
        }
        rows += 1;
        let num = |c: usize| parse_num(&rec[c], path, line, &header[c], opts.allow_non_finite);
        if let Some(t) = cols.time {
            time.push(num(t)?);
        }
        for &c in &cols.emg {
            emg.push(num(c)?);
        }
        for (k, &c) in cols.force.iter().enumerate() {
            force[k].push(num(c)?);
        }
        if let Some(c) = cols.label {
            let f = rec[c].trim();
            gestures.push(if f.is_empty() {
                None
            } else {
                Some(Gesture::from_str(f).map_err(|e| IoError::Syntax {
                    path: path.to_path_buf(),
                    line,
                    message: format!("column '{}': {}", clip(&header[c]), clip(&e.to_string())),
                })?)
            });
        }
        if let Some(c) = cols.phase {
            let f = rec[c].trim();
            phases.push(if f.is_empty() {
                None
            } else {
                Some(Phase::from_str(f).map_err(|e| IoError::Syntax {
                    path: path.to_path_buf(),
                    line,
                    message: format!("column '{}': {}", clip(&header[c]), clip(&e.to_string())),
                })?)
            });
        }
    }
    if emg.is_empty() {
        return Err(IoError::Empty {
            path: path.to_path_buf(),
            expected: "at least one data row after the header",
        });
    }
    let mut quirks = Vec::new();
    let used: Vec<usize> = cols
        .time
        .iter()
        .chain(&cols.emg)
        .chain(&cols.force)
        .chain(cols.label.iter())
        .chain(cols.phase.iter())
        .copied()
        .collect();
    let ignored: Vec<&str> = (0..width)
        .filter(|i| !used.contains(i) && !header[*i].is_empty())
        .map(|i| header[i].as_str())
        .collect();
    if !ignored.is_empty() {
        quirks.push(Quirk {
            kind: "ignored_columns".into(),
            detail: format!("columns not mapped: {}", ignored.join(", ")),
        });
    }
    let rate = match (map.rate_hz, cols.time) {
        (Some(r), _) => check_rate(path, r, "the column mapping's rate=")?,
        (None, Some(t)) => {
            let mut d: Vec<f64> = time
                .windows(2)
                .map(|w| w[1] - w[0])
                .filter(|x| *x > 0.0)
                .collect();
            d.sort_by(f64::total_cmp);
            match d.get(d.len() / 2) {
                Some(&m) if m.is_finite() && m > 0.0 => check_rate(
                    path,
                    1.0 / m,
                    &format!(
                        "the median interval ({m} s) of the time column '{}' (set rate=<Hz>)",
                        clip(&header[t])
                    ),
                )?,
                _ => {
                    quirks.push(Quirk {
                        kind: "assumed_rate".into(),
                        detail: "timestamps give no rate; 200 Hz assumed (set rate=<Hz>)".into(),
                    });
                    200.0
                }
            }
        }
        (None, None) => {
            quirks.push(Quirk {
                kind: "assumed_rate".into(),
                detail: "no time column and no rate given; 200 Hz assumed (set rate=<Hz>)".into(),
            });
            200.0
        }
    };
    let meta = Meta {
        subject: path
            .parent()
            .and_then(|p| p.file_name())
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default(),
        task: path
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default(),
        source: path.to_path_buf(),
        format: crate::Format::GenericCsv.name().into(),
        ..Meta::default()
    };
    let mut meta = meta;
    match map.emg_unit.unwrap_or(StoredUnit::Unknown) {
        StoredUnit::MyoCounts => crate::set_emg_unit(
            &mut meta,
            EmgUnit::MyoCounts,
            "Myo counts (declared with unit=)",
            "none",
        ),
        StoredUnit::Fraction => crate::fraction_to_counts(
            &mut meta,
            &mut emg,
            "fractions of full scale (declared with unit=)",
            &mut quirks,
        ),
        StoredUnit::Unknown => crate::set_emg_unit(
            &mut meta,
            EmgUnit::Unknown,
            "not declared (set unit= in the column mapping)",
            "none",
        ),
    }
    let signals = Signals::new(ch, emg).map_err(|e| IoError::invalid(path, e.to_string()))?;
    let mut out = Recording::new(meta, rate, signals);
    if cols.time.is_some() {
        out.time_s = Some(time);
    }
    let unit = map.force_unit.clone().unwrap_or_else(|| "unknown".into());
    for (k, &c) in cols.force.iter().enumerate() {
        out.force.push(ForceChannel {
            name: header[c].clone(),
            unit: unit.clone(),
            values: std::mem::take(&mut force[k]),
        });
    }
    if cols.label.is_some() || cols.phase.is_some() {
        out.labels = Labels {
            gesture: cols.label.map(|_| gestures),
            phase: cols.phase.map(|_| phases),
            source: LabelSource::Stored,
        };
    }
    if opts.allow_non_finite {
        crate::non_finite_quirk(&out, &mut quirks);
    }
    out.quirks = quirks;
    Ok(out)
}
