//! wristemg's own recording format, `.wemg`: a CSV text file with a two-line `#` preamble.
//!
//! ```text
//! # wristemg-recording v1
//! # meta: {"meta":{"subject":"P1",...},"rate_hz":"100","real_timestamps":true,...}
//! time_s,emg1,emg2,...,emg8,Force,quat_w,...,gesture,phase
//! 0.00171781,-8,3,4,4,3,2,7,1,,-0.38909912,...,neutral,rest
//! ```
//!
//! - Line 1 names the format and its version.
//! - Line 2 is one line of JSON (see [`Header`]): the [`Meta`], the nominal rate (as a decimal
//!   string, so it reads back bit-exact), whether `time_s` holds real timestamps (if not, the
//!   column holds `i / rate_hz` for convenience and reads back as `time_s = None`), the number
//!   of samples (so a file cut at a row boundary is detected), the channel count, the force
//!   channels' names and units, the IMU column names, the label source, whether gesture/phase
//!   labels exist, and the quirks.
//! - Then a header row `time_s,emg1..emgK,<force names>,<imu names>,gesture,phase` and one row
//!   per sample. Numbers are written with Rust's shortest round-trip formatting (`{}`), so
//!   they read back bit-exact; `NaN`, `inf`, `-inf` appear as such. Labels are written as
//!   names (`wrist_flexion`, `hold`, `step40`); an empty field means unlabelled.
//!
//! Writing is deterministic: the same recording always gives the same bytes. [`read`] gives
//! back a recording equal (`==`) to the one written.
//!
//! Opening without wristemg (the `#` lines are comments):
//!
//! ```text
//! pandas:  df = pd.read_csv(p, comment="#", float_precision="round_trip")
//! MATLAB:  T = readtable(p, "FileType", "text", "CommentStyle", "#");
//! ```
//!
//! (`float_precision="round_trip"` makes pandas parse the last digit exactly as written; the
//! default parser can differ in the last bit.) The full description is in `crates/io/FORMAT.md`.

use crate::text::{csv_reader, next_record, parse_num, read_bytes};
use crate::{IoError, ReadOptions};
use serde::{Deserialize, Serialize};
use std::fmt::Write as _;
use std::io::Write as _;
use std::path::Path;
use std::str::FromStr;
use wristemg_core::{
    ForceChannel, Gesture, Imu, LabelSource, Labels, Meta, Phase, Quirk, Recording, Signals,
};

/// The first line of every `.wemg` file.
pub const MAGIC: &str = "# wristemg-recording v1";
const META_PREFIX: &str = "# meta: ";

/// A force channel's description in the header.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ForceInfo {
    /// Column name.
    pub name: String,
    /// Unit.
    pub unit: String,
}

/// The JSON object on the `# meta:` line.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Header {
    /// Who, what, where.
    pub meta: Meta,
    /// Nominal rate in Hz, as Rust's shortest round-trip decimal text.
    pub rate_hz: String,
    /// True when `time_s` holds the source's real timestamps.
    pub real_timestamps: bool,
    /// Number of samples (rows).
    pub samples: usize,
    /// EMG channels.
    pub channels: usize,
    /// Force channels, in column order.
    pub force: Vec<ForceInfo>,
    /// IMU column names, if the recording has IMU data.
    pub imu: Option<Vec<String>>,
    /// Where the labels came from.
    pub label_source: LabelSource,
    /// True when the recording has gesture labels (even if all are empty).
    pub gesture_labels: bool,
    /// True when the recording has phase labels.
    pub phase_labels: bool,
    /// Quirks found when the recording was first read.
    pub quirks: Vec<Quirk>,
}

fn column_names(h: &Header) -> Vec<String> {
    let mut v = vec!["time_s".to_string()];
    v.extend((1..=h.channels).map(|c| format!("emg{c}")));
    v.extend(h.force.iter().map(|f| f.name.clone()));
    if let Some(imu) = &h.imu {
        v.extend(imu.iter().cloned());
    }
    v.push("gesture".into());
    v.push("phase".into());
    v
}

/// Writes a recording to `path` (see the module documentation for the layout).
///
/// ```
/// use wristemg_core::{Meta, Recording, Signals};
/// let rec = Recording::new(Meta::default(), 200.0, Signals::new(2, vec![0.1, -3.0, 1e-300, 7.0]).unwrap());
/// let dir = tempfile::tempdir().unwrap();
/// let p = dir.path().join("r.wemg");
/// wristemg_io::wemg::write(&p, &rec).unwrap();
/// assert_eq!(wristemg_io::wemg::read(&p).unwrap(), rec);
/// ```
pub fn write(path: &Path, rec: &Recording) -> Result<(), IoError> {
    let bytes = to_bytes(rec).map_err(|m| IoError::invalid(path, m))?;
    std::fs::write(path, bytes).map_err(|e| IoError::io(path, e))
}

/// The bytes [`write()`] writes.
pub fn to_bytes(rec: &Recording) -> Result<Vec<u8>, String> {
    rec.validate()
        .map_err(|e| format!("cannot write an inconsistent recording: {e}"))?;
    if !(rec.rate_hz.is_finite() && rec.rate_hz > 0.0) {
        return Err(format!("rate {} Hz is not a positive number", rec.rate_hz));
    }
    let n = rec.len();
    let header = Header {
        meta: rec.meta.clone(),
        rate_hz: format!("{}", rec.rate_hz),
        real_timestamps: rec.time_s.is_some(),
        samples: n,
        channels: rec.channels(),
        force: rec
            .force
            .iter()
            .map(|f| ForceInfo {
                name: f.name.clone(),
                unit: f.unit.clone(),
            })
            .collect(),
        imu: rec.imu.as_ref().map(|i| i.names.clone()),
        label_source: rec.labels.source,
        gesture_labels: rec.labels.gesture.is_some(),
        phase_labels: rec.labels.phase.is_some(),
        quirks: rec.quirks.clone(),
    };
    if let Some(imu) = &rec.imu {
        if imu.names.len() != imu.signals.channels {
            return Err(format!(
                "IMU has {} names for {} columns",
                imu.names.len(),
                imu.signals.channels
            ));
        }
    }
    let json = serde_json::to_string(&header)
        .map_err(|e| format!("metadata cannot be written as JSON: {e}"))?;
    let mut out = Vec::with_capacity(64 + n * (rec.channels() + 4) * 8);
    writeln!(out, "{MAGIC}").map_err(|e| e.to_string())?;
    writeln!(out, "{META_PREFIX}{json}").map_err(|e| e.to_string())?;
    let mut w = csv::WriterBuilder::new()
        .terminator(csv::Terminator::Any(b'\n'))
        .from_writer(out);
    w.write_record(column_names(&header))
        .map_err(|e| e.to_string())?;
    let mut fields: Vec<String> = Vec::new();
    for i in 0..n {
        fields.clear();
        let mut push = |v: f64| {
            let mut s = String::new();
            let _ = write!(s, "{v}");
            fields.push(s);
        };
        match &rec.time_s {
            Some(t) => push(t[i]),
            None => push(i as f64 / rec.rate_hz),
        }
        for &v in rec.emg.row(i) {
            push(v);
        }
        for f in &rec.force {
            push(f.values[i]);
        }
        if let Some(imu) = &rec.imu {
            for &v in imu.signals.row(i) {
                push(v);
            }
        }
        let g = rec.labels.gesture.as_ref().and_then(|g| g[i]);
        fields.push(g.map(|g| g.name().to_string()).unwrap_or_default());
        let p = rec.labels.phase.as_ref().and_then(|p| p[i]);
        fields.push(p.map(|p| p.name()).unwrap_or_default());
        w.write_record(&fields).map_err(|e| e.to_string())?;
    }
    w.into_inner().map_err(|e| e.to_string())
}

/// Reads a `.wemg` file back, exactly as written (NaN and infinity are kept).
pub fn read(path: &Path) -> Result<Recording, IoError> {
    let bytes = read_bytes(path)?;
    parse(path, &bytes, true)
}

/// Reads a `.wemg` file with the data-set options: non-finite values are refused unless
/// `opts.allow_non_finite`.
pub fn read_with(path: &Path, opts: &ReadOptions) -> Result<Recording, IoError> {
    let bytes = read_bytes(path)?;
    parse(path, &bytes, opts.allow_non_finite)
}

/// True when the bytes start with the `.wemg` first line.
pub fn sniff(bytes: &[u8]) -> bool {
    bytes.starts_with(MAGIC.as_bytes())
}

/// Parses the bytes of a `.wemg` file.
pub fn parse(path: &Path, bytes: &[u8], allow_non_finite: bool) -> Result<Recording, IoError> {
    if bytes.is_empty() {
        return Err(IoError::Empty {
            path: path.to_path_buf(),
            expected: "a .wemg recording",
        });
    }
    let syntax = |line: u64, message: String| IoError::Syntax {
        path: path.to_path_buf(),
        line,
        message,
    };
    let mut lines = bytes.splitn(3, |&b| b == b'\n');
    let l1 = lines.next().unwrap_or_default();
    let l1 = String::from_utf8_lossy(l1);
    if l1.trim_end() != MAGIC {
        return Err(syntax(
            1,
            format!("'{}' (expected '{MAGIC}')", l1.trim_end()),
        ));
    }
    let l2 = lines
        .next()
        .ok_or_else(|| syntax(2, "missing (expected the '# meta: {...}' line)".into()))?;
    let l2 = std::str::from_utf8(l2).map_err(|_| syntax(2, "not UTF-8 text".into()))?;
    let json = l2
        .trim_end()
        .strip_prefix(META_PREFIX)
        .ok_or_else(|| syntax(2, format!("expected a line starting with '{META_PREFIX}'")))?;
    let h: Header =
        serde_json::from_str(json).map_err(|e| syntax(2, format!("metadata JSON: {e}")))?;
    let rate: f64 = h
        .rate_hz
        .parse()
        .map_err(|_| syntax(2, format!("rate_hz '{}' is not a number", h.rate_hz)))?;
    if h.channels == 0 {
        return Err(syntax(2, "channels is 0 (expected at least 1)".into()));
    }
    let body = lines.next().unwrap_or_default();
    // csv counts lines from 1 in `body`, which starts on line 3 of the file.
    let line_of = |l: u64| l + 2;
    let mut rdr = csv_reader(body, true);
    let mut rec = csv::StringRecord::new();
    let expected = column_names(&h);
    let hl = next_record(&mut rdr, &mut rec, path)?
        .ok_or_else(|| syntax(3, "missing the header row".into()))?;
    let got: Vec<&str> = rec.iter().collect();
    if got != expected {
        return Err(syntax(
            line_of(hl),
            format!(
                "header '{}' (expected '{}')",
                got.join(","),
                expected.join(",")
            ),
        ));
    }
    let width = expected.len();
    let nf = h.force.len();
    let ni = h.imu.as_ref().map_or(0, |v| v.len());
    let n = h.samples;
    // The sample count is checked below; cap the preallocation so a corrupt header cannot
    // request an absurd amount of memory.
    let cap = n.min(bytes.len() / 2 + 1);
    let mut time = Vec::with_capacity(cap);
    let mut emg = Vec::with_capacity(cap.saturating_mul(h.channels).min(bytes.len()));
    let mut force = vec![Vec::new(); nf];
    let mut imu = Vec::new();
    let mut gest = Vec::with_capacity(cap);
    let mut phase = Vec::with_capacity(cap);
    let mut rows = 0usize;
    while let Some(l) = next_record(&mut rdr, &mut rec, path)? {
        let line = line_of(l);
        if rec.len() != width {
            return Err(IoError::ColumnCount {
                path: path.to_path_buf(),
                line,
                expected: width,
                got: rec.len(),
                context: "the header row".into(),
            });
        }
        let num = |c: usize| parse_num(&rec[c], path, line, &expected[c], allow_non_finite);
        // The time column of a recording without real timestamps holds i / rate; it is
        // checked to be a number but not kept.
        let t = parse_num(&rec[0], path, line, "time_s", true)?;
        if h.real_timestamps {
            time.push(num(0)?);
        } else {
            let _ = t;
        }
        for c in 1..=h.channels {
            emg.push(num(c)?);
        }
        for (k, f) in force.iter_mut().enumerate() {
            f.push(num(1 + h.channels + k)?);
        }
        for k in 0..ni {
            imu.push(num(1 + h.channels + nf + k)?);
        }
        let gf = rec[width - 2].trim();
        gest.push(if gf.is_empty() {
            None
        } else {
            Some(
                Gesture::from_str(gf)
                    .map_err(|e| syntax(line, format!("column 'gesture': {e}")))?,
            )
        });
        let pf = rec[width - 1].trim();
        phase.push(if pf.is_empty() {
            None
        } else {
            Some(Phase::from_str(pf).map_err(|e| syntax(line, format!("column 'phase': {e}")))?)
        });
        rows += 1;
    }
    if rows != n {
        return Err(IoError::Invalid {
            path: path.to_path_buf(),
            message: format!(
                "{rows} data rows, the metadata announces {n}; the file is truncated or was edited"
            ),
        });
    }
    let signals =
        Signals::new(h.channels, emg).map_err(|e| IoError::invalid(path, e.to_string()))?;
    let mut out = Recording::new(h.meta, rate, signals);
    if h.real_timestamps {
        out.time_s = Some(time);
    }
    out.force = h
        .force
        .into_iter()
        .zip(force)
        .map(|(fi, values)| ForceChannel {
            name: fi.name,
            unit: fi.unit,
            values,
        })
        .collect();
    if let Some(names) = h.imu {
        if names.is_empty() {
            return Err(syntax(
                2,
                "imu has no columns (expected null or names)".into(),
            ));
        }
        let signals =
            Signals::new(names.len(), imu).map_err(|e| IoError::invalid(path, e.to_string()))?;
        out.imu = Some(Imu { names, signals });
    }
    out.labels = Labels {
        gesture: h.gesture_labels.then_some(gest),
        phase: h.phase_labels.then_some(phase),
        source: h.label_source,
    };
    out.quirks = h.quirks;
    Ok(out)
}
