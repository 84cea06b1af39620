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

use crate::csv_input::{csv_reader, next_record, parse_num, read_bytes};
use crate::limits::{
    MAX_CHANNELS, MAX_RATE_HZ, MAX_SAMPLES, MAX_VALUES, MIN_RATE_HZ, check_count, check_rate, clip,
    try_vec,
};
use crate::{IoError, ReadOptions};
use serde::{Deserialize, Serialize};
use std::fmt::Write as _;
use std::io::Write as _;
use std::path::Path;
use std::str::FromStr;
use wristemg_core::{
    EmgUnit, ForceChannel, Gesture, Imu, LabelSource, Labels, Meta, Phase, Quirk, Recording,
    Signals,
};

/// The first line of every `.wemg` file.
pub const MAGIC: &str = "# wristemg-recording v1";
const META_PREFIX: &str = "# meta: ";
/// The start of the last line of a finished incremental file (`# end: {"samples":N,...}`).
pub const END_PREFIX: &str = "# end: ";

/// The JSON object on the `# end:` line that closes an incremental file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct End {
    /// Number of data rows written.
    pub samples: usize,
    /// Quirks found while recording (gaps from disconnects, ...), added to the header's.
    #[serde(default)]
    pub quirks: Vec<Quirk>,
}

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
    /// True for a file written incrementally (by `wristemg record`): `samples` is 0 when it
    /// is written, the rows follow as they are recorded, and a finished file ends with an
    /// [`END_PREFIX`] line holding the real count. A file without that line (the recorder was
    /// killed) is read up to its last complete row, with quirks saying so.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub incremental: bool,
}

/// The header a recording is written with (its `samples` is the recording's length).
pub fn header_of(rec: &Recording) -> Header {
    Header {
        meta: rec.meta.clone(),
        rate_hz: format!("{}", rec.rate_hz),
        real_timestamps: rec.time_s.is_some(),
        samples: rec.len(),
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
        incremental: false,
    }
}

/// The first three lines of a file with this header: the format line, the `# meta:` line and
/// the column names.
pub fn preamble(header: &Header) -> Result<Vec<u8>, String> {
    let json = serde_json::to_string(header)
        .map_err(|e| format!("metadata cannot be written as JSON: {e}"))?;
    let mut out = Vec::new();
    writeln!(out, "{MAGIC}").map_err(|e| e.to_string())?;
    writeln!(out, "{META_PREFIX}{json}").map_err(|e| e.to_string())?;
    let mut w = csv::WriterBuilder::new()
        .terminator(csv::Terminator::Any(b'\n'))
        .from_writer(out);
    w.write_record(column_names(header))
        .map_err(|e| e.to_string())?;
    w.into_inner().map_err(|e| e.to_string())
}

/// One data row as written in a file: `time`, the EMG, force and IMU values, the labels,
/// with Rust's shortest round-trip number formatting, ending in `\n`.
pub fn write_row(
    out: &mut Vec<u8>,
    values: &[f64],
    gesture: Option<Gesture>,
    phase: Option<Phase>,
) {
    for v in values {
        let _ = write!(out, "{v},");
    }
    if let Some(g) = gesture {
        out.extend_from_slice(g.name().as_bytes());
    }
    out.push(b',');
    if let Some(p) = phase {
        out.extend_from_slice(p.name().as_bytes());
    }
    out.push(b'\n');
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
    if !(rec.rate_hz.is_finite() && (MIN_RATE_HZ..=MAX_RATE_HZ).contains(&rec.rate_hz)) {
        return Err(format!(
            "rate {} Hz is outside {MIN_RATE_HZ}..={MAX_RATE_HZ} Hz",
            rec.rate_hz
        ));
    }
    let n = rec.len();
    let header = header_of(rec);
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
            format!("'{}' (expected '{MAGIC}')", clip(l1.trim_end())),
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
    let mut h = h;
    let rate: f64 = h
        .rate_hz
        .parse()
        .map_err(|_| syntax(2, format!("rate_hz '{}' is not a number", clip(&h.rate_hz))))?;
    let rate = check_rate(path, rate, "field 'rate_hz' of the metadata (line 2)")?;
    if h.channels == 0 {
        return Err(syntax(2, "channels is 0 (expected at least 1)".into()));
    }
    let body = lines.next().unwrap_or_default();
    // An incremental file has a row count only when it was closed with its end line.
    let (body, end_quirks, counted) = if h.incremental {
        incremental_body(path, body, &mut h)?
    } else {
        (body, Vec::new(), Some(h.samples))
    };
    // Every size the metadata claims is checked against the limits and the file's real size
    // before anything of that size is built.
    let field = |f: &str| format!("field '{f}' of the metadata (line 2)");
    check_count(path, &field("channels"), h.channels, MAX_CHANNELS)?;
    check_count(path, &field("force"), h.force.len(), MAX_CHANNELS)?;
    let ni = h.imu.as_ref().map_or(0, |v| v.len());
    check_count(path, &field("imu"), ni, MAX_CHANNELS)?;
    check_count(path, &field("samples"), h.samples, MAX_SAMPLES)?;
    check_count(
        path,
        &format!("{} (samples x channels)", field("samples")),
        h.samples.saturating_mul(h.channels.max(ni)),
        MAX_VALUES,
    )?;
    // A row holds at least its separators and its line end: one byte per column.
    let width = 3 + h.channels + h.force.len() + ni;
    let least = h.samples.saturating_mul(width);
    if least > body.len() {
        return Err(IoError::Invalid {
            path: path.to_path_buf(),
            message: format!(
                "the metadata (line 2) announces {} rows of {width} columns, at least {least} \
                 bytes, but only {} bytes follow; the file is truncated or was edited",
                h.samples,
                body.len()
            ),
        });
    }
    let legacy_factor = legacy_unit(&mut h, path)?;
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
                clip(&got.join(",")),
                clip(&expected.join(","))
            ),
        ));
    }
    let width = expected.len();
    let nf = h.force.len();
    let n = h.samples;
    // The sizes were checked against the limits and the file's size above.
    let mut time = try_vec(
        if h.real_timestamps { n } else { 0 },
        path,
        "the timestamps",
    )?;
    let mut emg = try_vec(n * h.channels, path, "the EMG samples")?;
    let mut force = Vec::new();
    for _ in 0..nf {
        force.push(try_vec(n, path, "a force channel")?);
    }
    let mut imu = try_vec(n * ni, path, "the IMU samples")?;
    let mut gest = try_vec(n, path, "the gesture labels")?;
    let mut phase = try_vec(n, path, "the phase labels")?;
    let mut rows = 0usize;
    while let Some(l) = next_record(&mut rdr, &mut rec, path)? {
        let line = line_of(l);
        if h.incremental {
            // The end line's count, or for an unclosed file the limits, bound the rows.
            let over = match counted {
                Some(c) => rows == c,
                None => rows >= MAX_SAMPLES || (rows + 1).saturating_mul(width) > MAX_VALUES,
            };
            if over {
                return Err(IoError::Invalid {
                    path: path.to_path_buf(),
                    message: format!(
                        "line {line}: more data rows than {}; the file was edited",
                        match counted {
                            Some(c) => format!("the {c} its '# end:' line announces"),
                            None => format!("the limit of {MAX_SAMPLES} samples"),
                        }
                    ),
                });
            }
        }
        if rows == n && !h.incremental {
            return Err(IoError::Invalid {
                path: path.to_path_buf(),
                message: format!(
                    "line {line}: more data rows than the {n} the metadata announces; the file \
                     was edited"
                ),
            });
        }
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
                Gesture::from_str(gf).map_err(|e| {
                    syntax(line, format!("column 'gesture': {}", clip(&e.to_string())))
                })?,
            )
        });
        let pf = rec[width - 1].trim();
        phase.push(if pf.is_empty() {
            None
        } else {
            Some(
                Phase::from_str(pf).map_err(|e| {
                    syntax(line, format!("column 'phase': {}", clip(&e.to_string())))
                })?,
            )
        });
        rows += 1;
    }
    if rows != n && counted.is_some() {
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
    out.quirks.extend(end_quirks);
    if let Some(factor) = legacy_factor {
        for v in &mut out.emg.data {
            *v *= factor;
        }
    }
    Ok(out)
}

/// The rows' bytes, the end line's quirks and its row count (none for an unclosed file).
type IncrementalBody<'a> = (&'a [u8], Vec<Quirk>, Option<usize>);

/// The rows of an incremental file: with its `# end:` line removed (its count becomes
/// `h.samples` and its quirks are returned), or, for a file that was never closed, up to the
/// last complete line, with an `unfinished` quirk and a `torn_last_row` quirk when the last
/// line was cut in the middle.
fn incremental_body<'a>(
    path: &Path,
    body: &'a [u8],
    h: &mut Header,
) -> Result<IncrementalBody<'a>, IoError> {
    let trimmed = body.strip_suffix(b"\n").unwrap_or(body);
    let last_start = trimmed
        .iter()
        .rposition(|&b| b == b'\n')
        .map_or(0, |i| i + 1);
    let last = &trimmed[last_start..];
    if body.ends_with(b"\n") && last.starts_with(END_PREFIX.as_bytes()) {
        let json = std::str::from_utf8(&last[END_PREFIX.len()..]).map_err(|_| {
            IoError::invalid(path, "the '# end:' line is not UTF-8 text".to_string())
        })?;
        let end: End = serde_json::from_str(json)
            .map_err(|e| IoError::invalid(path, format!("the '# end:' line's JSON: {e}")))?;
        check_count(
            path,
            "field 'samples' of the '# end:' line",
            end.samples,
            MAX_SAMPLES,
        )?;
        h.samples = end.samples;
        return Ok((&body[..last_start], end.quirks, Some(end.samples)));
    }
    h.samples = 0;
    let mut quirks = vec![Quirk {
        kind: "unfinished".into(),
        detail: "no '# end:' line: the recording stopped before it was closed (the recorder                  was killed or the machine stopped); the rows written up to then are kept"
            .into(),
    }];
    let complete = match body.iter().rposition(|&b| b == b'\n') {
        Some(i) => i + 1,
        None => 0,
    };
    if complete < body.len() {
        let lines_before = body[..complete].iter().filter(|&&b| b == b'\n').count();
        quirks.push(Quirk {
            kind: "torn_last_row".into(),
            detail: format!(
                "line {}: {} bytes without a line end, cut when the recording stopped; ignored",
                lines_before + 3,
                body.len() - complete
            ),
        });
    }
    Ok((&body[..complete], quirks, None))
}

/// Files written before `meta.emg_unit` existed keep the unit in `meta.extra["emg_unit"]`
/// (`counts` or `fraction`): they are brought to the canonical unit on reading, with a quirk.
fn legacy_unit(h: &mut Header, path: &Path) -> Result<Option<f64>, IoError> {
    if h.meta.emg_unit != EmgUnit::Unknown {
        return Ok(None);
    }
    let Some(old) = h.meta.extra.get("emg_unit").cloned() else {
        return Ok(None);
    };
    let stored = format!("{old} (a .wemg file from before meta.emg_unit)");
    let factor = match old.as_str() {
        "counts" => {
            crate::set_emg_unit(&mut h.meta, EmgUnit::MyoCounts, &stored, "none");
            None
        }
        "fraction" => {
            crate::set_emg_unit(
                &mut h.meta,
                EmgUnit::MyoCounts,
                &stored,
                "multiplied by 128 (fraction of full scale to Myo counts)",
            );
            h.quirks.push(Quirk {
                kind: "emg_unit_converted".into(),
                detail: format!("EMG stored as {stored}; multiplied by 128 to Myo counts"),
            });
            Some(crate::FRACTION_TO_COUNTS)
        }
        _ => {
            return Err(IoError::Syntax {
                path: path.to_path_buf(),
                line: 2,
                message: format!(
                    "meta.extra.emg_unit '{}' (expected counts or fraction)",
                    clip(&old)
                ),
            });
        }
    };
    h.meta.extra.remove("emg_unit");
    Ok(factor)
}
