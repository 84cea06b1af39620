//! The acquisition logger's CSV (`wrist-effort-pilot/P<n>/dm_log_<date>_<time>_<task>.dat.csv`).
//!
//! The logger writes a header row and one row per logged sample; every row ends with a
//! trailing comma (an empty last field), and the file ends with one row of empty fields. The
//! logger polls the 200 Hz Myo stream at about 90-100 Hz, so timestamps are uneven and
//! consecutive rows often repeat the previous EMG values (sample-and-hold).
//!
//! What is kept: `TimeStamp` -> [`Recording::time_s`] (as logged, not shifted to zero),
//! `myo_emg0..7` -> 8 EMG channels, `myo_quat*`, `myo_acc*`, `myo_gyro*` -> [`Recording::imu`].
//! `myo_avg`, the two `dummy` columns, `myo_max` and `myo_reset` are ignored (the dummy columns
//! hold a constant, `myo_reset` a blank or a NUL byte).
//!
//! Labels follow the protocol (data README): static postures label the whole file; `dynamic`
//! is cut into equal fifths (neutral, flexion, neutral, extension, neutral); `mvcflex` and
//! `mvcext` into equal thirds (rest, hold, relax). Segment `k` of `m` covers sample indices
//! `n*k/m .. n*(k+1)/m` (integer division). This is the authors' convention and only an
//! approximation: the `dynamic` files last 27.5-35.9 s, not 25 s.

use crate::csv_input::{csv_reader, next_record, parse_num};
use crate::limits::MAX_SAMPLES;
use crate::{IoError, ReadOptions};
use std::path::Path;
use wristemg_core::{
    EmgUnit, Gesture, Hand, Imu, LabelSource, Labels, Meta, Phase, Quirk, Recording, Signals,
};

/// The logger's nominal rate (Hz). The effective rate comes from the timestamps.
pub const NOMINAL_RATE_HZ: f64 = 100.0;

const EMG_COLS: [&str; 8] = [
    "myo_emg0", "myo_emg1", "myo_emg2", "myo_emg3", "myo_emg4", "myo_emg5", "myo_emg6", "myo_emg7",
];
const IMU_COLS: [(&str, &str); 10] = [
    ("myo_quatw", "quat_w"),
    ("myo_quatx", "quat_x"),
    ("myo_quaty", "quat_y"),
    ("myo_quatz", "quat_z"),
    ("myo_accx", "acc_x"),
    ("myo_accy", "acc_y"),
    ("myo_accz", "acc_z"),
    ("myo_gyrox", "gyro_x"),
    ("myo_gyroy", "gyro_y"),
    ("myo_gyroz", "gyro_z"),
];

/// True when a header line looks like the logger's.
pub(crate) fn sniff(first_line: &str) -> bool {
    let cols: Vec<&str> = first_line.split(',').map(str::trim).collect();
    cols.contains(&"TimeStamp") && cols.contains(&"myo_emg0")
}

/// The task named in a logger file name: the last `_`-separated word before `.csv` /
/// `.dat.csv`. Handles the irregular names (`..._00%3A00%3A44.dat_p6_dynamic.csv`, P0's names
/// without `p0_`).
///
/// ```
/// use wristemg_io::pilot::task_from_file_name;
/// assert_eq!(task_from_file_name("dm_log_2022-11-07_22%3A44%3A18_p1_mvcflex.dat.csv").as_deref(), Some("mvcflex"));
/// assert_eq!(task_from_file_name("dm_log_2022-11-07_00%3A00%3A44.dat_p6_dynamic.csv").as_deref(), Some("dynamic"));
/// assert_eq!(task_from_file_name("dm_log_2022-11-07_20%29%42_neutral.dat.csv").as_deref(), Some("neutral"));
/// ```
pub fn task_from_file_name(name: &str) -> Option<String> {
    let stem = name.strip_suffix(".csv")?;
    let stem = stem.strip_suffix(".dat").unwrap_or(stem);
    let task = stem.rsplit(['_', '.']).next()?;
    (!task.is_empty()).then(|| task.to_ascii_lowercase())
}

/// The start time encoded in a logger file name, as `YYYY-MM-DDTHH:MM:SS`, and whether the
/// encoding was irregular. The time is URL-encoded (`%3A` = `:`); P0's names use a bare `%`
/// as the separator (`20%29%42`), which is read as `20:29:42`.
pub fn start_time_from_file_name(name: &str) -> Option<(String, bool)> {
    let rest = name.strip_prefix("dm_log_")?;
    let mut parts = rest.splitn(3, '_');
    let date = parts.next()?;
    let time = parts.next()?;
    let date_ok = date.len() == 10
        && date.char_indices().all(|(i, c)| {
            if i == 4 || i == 7 {
                c == '-'
            } else {
                c.is_ascii_digit()
            }
        });
    if !date_ok {
        return None;
    }
    let is_hms = |t: &str, sep: char| {
        let f: Vec<&str> = t.split(sep).collect();
        f.len() == 3
            && f.iter()
                .all(|x| x.len() == 2 && x.chars().all(|c| c.is_ascii_digit()))
    };
    // A URL-decoded `HH:MM:SS` is the regular case; `.dat` may follow it in irregular names.
    let time = time.strip_suffix(".dat").unwrap_or(time);
    if time.contains("%3A") || time.contains("%3a") {
        let dec = crate::csv_input::percent_decode(time)?;
        if is_hms(&dec, ':') {
            return Some((format!("{date}T{dec}"), false));
        }
        return None;
    }
    if is_hms(time, '%') {
        return Some((format!("{date}T{}", time.replace('%', ":")), true));
    }
    None
}

/// The subject id: the folder name when it is `P<n>`, else `p<n>_` in the file name, else the
/// folder name as it is.
fn subject_of(path: &Path) -> String {
    let folder = path
        .parent()
        .and_then(|p| p.file_name())
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    let is_pn = |s: &str| {
        s.len() >= 2
            && (s.starts_with('P') || s.starts_with('p'))
            && s[1..].chars().all(|c| c.is_ascii_digit())
    };
    if is_pn(&folder) {
        return folder.to_ascii_uppercase();
    }
    let name = path
        .file_name()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    for w in name.split(['_', '.']) {
        if is_pn(w) {
            return w.to_ascii_uppercase();
        }
    }
    folder
}

/// The protocol's labels for a task over `n` samples, or `None` for an unknown task.
pub fn protocol_labels(task: &str, n: usize) -> Option<Labels> {
    use Gesture::*;
    let segments: Vec<(Gesture, Phase)> = match task {
        "neutral" => vec![(Neutral, Phase::Hold)],
        "flexion" => vec![(WristFlexion, Phase::Hold)],
        "extension" => vec![(WristExtension, Phase::Hold)],
        "dynamic" => vec![
            (Neutral, Phase::Hold),
            (WristFlexion, Phase::Hold),
            (Neutral, Phase::Hold),
            (WristExtension, Phase::Hold),
            (Neutral, Phase::Hold),
        ],
        "mvcflex" => vec![
            (Neutral, Phase::Rest),
            (WristFlexion, Phase::Hold),
            (Neutral, Phase::Relax),
        ],
        "mvcext" => vec![
            (Neutral, Phase::Rest),
            (WristExtension, Phase::Hold),
            (Neutral, Phase::Relax),
        ],
        _ => return None,
    };
    let m = segments.len();
    let mut gesture = Vec::with_capacity(n);
    let mut phase = Vec::with_capacity(n);
    for (k, &(g, p)) in segments.iter().enumerate() {
        let (a, b) = (n * k / m, n * (k + 1) / m);
        gesture.extend(std::iter::repeat_n(Some(g), b - a));
        phase.extend(std::iter::repeat_n(Some(p), b - a));
    }
    Some(Labels {
        gesture: Some(gesture),
        phase: Some(phase),
        source: LabelSource::ProtocolTiming,
    })
}

/// Reads one logger CSV file.
pub fn read(path: &Path, opts: &ReadOptions) -> Result<Recording, IoError> {
    let bytes = crate::csv_input::read_bytes(path)?;
    parse(path, &bytes, opts)
}

/// Parses the bytes of one logger CSV file (`path` is used for errors and metadata).
pub fn parse(path: &Path, bytes: &[u8], opts: &ReadOptions) -> Result<Recording, IoError> {
    if bytes.iter().all(|b| b.is_ascii_whitespace()) {
        return Err(IoError::Empty {
            path: path.to_path_buf(),
            expected: "a logger CSV with a header row and data rows",
        });
    }
    let mut rdr = csv_reader(bytes, false);
    let mut rec = csv::StringRecord::new();
    let header_line = next_record(&mut rdr, &mut rec, path)?.unwrap_or(1);
    let header: Vec<String> = rec.iter().map(|s| s.trim().to_string()).collect();
    let find = |name: &str| header.iter().position(|h| h == name);
    let missing = |what: &str| IoError::Missing {
        path: path.to_path_buf(),
        what: format!("column '{what}' in the header (line {header_line})"),
        expected: "the logger's columns TimeStamp, myo_emg0..myo_emg7".into(),
    };
    let t_col = find("TimeStamp").ok_or_else(|| missing("TimeStamp"))?;
    let mut emg_cols = [0usize; 8];
    for (c, name) in EMG_COLS.iter().enumerate() {
        emg_cols[c] = find(name).ok_or_else(|| missing(name))?;
    }
    let imu_cols: Option<Vec<usize>> = IMU_COLS.iter().map(|(n, _)| find(n)).collect();
    let width = header.len();

    let mut time = Vec::new();
    let mut emg = Vec::new();
    let mut imu = Vec::new();
    // The logger ends each file with one row of empty fields; it is accepted only as the last
    // row, so an empty row in the middle (a damaged file) is still reported.
    let mut empty_row_line: Option<u64> = None;
    while let Some(line) = next_record(&mut rdr, &mut rec, path)? {
        if let Some(l) = empty_row_line {
            return Err(IoError::Syntax {
                path: path.to_path_buf(),
                line: l,
                message: "a row of empty fields before the end of the data (expected it only \
                          as the final row)"
                    .into(),
            });
        }
        if rec.len() != width {
            return Err(IoError::ColumnCount {
                path: path.to_path_buf(),
                line,
                expected: width,
                got: rec.len(),
                context: format!("the header on line {header_line}"),
            });
        }
        if rec.iter().all(|f| f.trim().is_empty()) {
            empty_row_line = Some(line);
            continue;
        }
        if time.len() >= MAX_SAMPLES {
            return Err(IoError::TooLarge {
                path: path.to_path_buf(),
                what: format!("line {line}: more than {MAX_SAMPLES} data rows"),
                limit: format!("at most {MAX_SAMPLES} samples per recording"),
            });
        }
        let num =
            |col: usize| parse_num(&rec[col], path, line, &header[col], opts.allow_non_finite);
        time.push(num(t_col)?);
        for &c in &emg_cols {
            emg.push(num(c)?);
        }
        if let Some(ic) = &imu_cols {
            for &c in ic {
                imu.push(num(c)?);
            }
        }
    }
    let n = time.len();
    if n == 0 {
        return Err(IoError::Empty {
            path: path.to_path_buf(),
            expected: "at least one data row after the header",
        });
    }

    let mut quirks = Vec::new();
    if empty_row_line.is_none() {
        quirks.push(Quirk {
            kind: "no_final_empty_row".into(),
            detail: "the logger's final row of empty fields is missing; the file may have been \
                     cut at a row boundary"
                .into(),
        });
    }
    // Sample-and-hold: a row whose 8 EMG values equal the previous row's.
    let repeated: Vec<bool> = (0..n)
        .map(|i| i > 0 && emg[i * 8..i * 8 + 8] == emg[(i - 1) * 8..i * 8])
        .collect();
    let n_rep = repeated.iter().filter(|&&r| r).count();
    if n_rep > 0 {
        quirks.push(Quirk {
            kind: "repeated_rows".into(),
            detail: format!(
                "{n_rep} of {n} rows ({:.1}%) repeat the previous row's EMG values \
                 (sample-and-hold; fraction {:.4})",
                100.0 * n_rep as f64 / n as f64,
                n_rep as f64 / n as f64
            ),
        });
    }
    if opts.drop_repeated && n_rep > 0 {
        let keep = |v: &Vec<f64>, w: usize| -> Vec<f64> {
            v.chunks_exact(w)
                .zip(&repeated)
                .filter(|(_, r)| !**r)
                .flat_map(|(c, _)| c.iter().copied())
                .collect()
        };
        time = keep(&time, 1);
        emg = keep(&emg, 8);
        if imu_cols.is_some() {
            imu = keep(&imu, IMU_COLS.len());
        }
        quirks.push(Quirk {
            kind: "dropped_repeated_rows".into(),
            detail: format!(
                "dropped {n_rep} repeated rows on request; {} rows kept",
                n - n_rep
            ),
        });
    }

    let name = path
        .file_name()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    let task = task_from_file_name(&name).unwrap_or_default();
    let mut meta = Meta {
        subject: subject_of(path),
        hand: Hand::Right,
        session: String::new(),
        task: task.clone(),
        cycle: None,
        source: path.to_path_buf(),
        format: crate::Format::PilotCsv.name().into(),
        ..Meta::default()
    };
    crate::set_emg_unit(
        &mut meta,
        EmgUnit::MyoCounts,
        "Myo counts (int8 range, written as decimal text)",
        "none",
    );
    match start_time_from_file_name(&name) {
        Some((t, irregular)) => {
            meta.extra.insert("start_time".into(), t);
            if irregular {
                quirks.push(Quirk {
                    kind: "irregular_name".into(),
                    detail: format!(
                        "the time in '{name}' uses '%' as separator instead of '%3A'; read as \
                         {}",
                        meta.extra["start_time"]
                    ),
                });
            }
        }
        None => quirks.push(Quirk {
            kind: "irregular_name".into(),
            detail: format!("no start time could be read from '{name}'"),
        }),
    }

    let emg = Signals::new(8, emg).map_err(|e| IoError::invalid(path, e.to_string()))?;
    let mut out = Recording::new(meta, NOMINAL_RATE_HZ, emg);
    let n = out.len();
    out.time_s = Some(time);
    if imu_cols.is_some() {
        out.imu = Some(Imu {
            names: IMU_COLS.iter().map(|(_, n)| n.to_string()).collect(),
            signals: Signals::new(IMU_COLS.len(), imu)
                .map_err(|e| IoError::invalid(path, e.to_string()))?,
        });
    }
    match protocol_labels(&task, n) {
        Some(l) => out.labels = l,
        None => quirks.push(Quirk {
            kind: "unknown_task".into(),
            detail: format!(
                "task '{task}' is not one of the protocol's (neutral, flexion, extension, \
                 dynamic, mvcflex, mvcext); left unlabelled"
            ),
        }),
    }
    if opts.allow_non_finite {
        crate::non_finite_quirk(&out, &mut quirks);
    }
    out.quirks = quirks;
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn start_times() {
        assert_eq!(
            start_time_from_file_name("dm_log_2022-11-07_22%3A44%3A18_p1_mvcflex.dat.csv"),
            Some(("2022-11-07T22:44:18".into(), false))
        );
        assert_eq!(
            start_time_from_file_name("dm_log_2022-11-07_20%29%42_neutral.dat.csv"),
            Some(("2022-11-07T20:29:42".into(), true))
        );
        assert_eq!(
            start_time_from_file_name("dm_log_2022-11-07_00%3A00%3A44.dat_p6_dynamic.csv"),
            Some(("2022-11-07T00:00:44".into(), false))
        );
        assert_eq!(start_time_from_file_name("other.csv"), None);
    }

    #[test]
    fn fifths_and_thirds() {
        let l = protocol_labels("dynamic", 10).unwrap();
        let g = l.gesture.unwrap();
        assert_eq!(g[0], Some(Gesture::Neutral));
        assert_eq!(g[2], Some(Gesture::WristFlexion));
        assert_eq!(g[3], Some(Gesture::WristFlexion));
        assert_eq!(g[6], Some(Gesture::WristExtension));
        assert_eq!(g[9], Some(Gesture::Neutral));
        let l = protocol_labels("mvcext", 7).unwrap();
        let p = l.phase.unwrap();
        // boundaries 7*1/3 = 2, 7*2/3 = 4
        assert_eq!(p[1], Some(Phase::Rest));
        assert_eq!(p[2], Some(Phase::Hold));
        assert_eq!(p[4], Some(Phase::Relax));
        assert_eq!(l.gesture.unwrap()[3], Some(Gesture::WristExtension));
        assert!(protocol_labels("wiggle", 5).is_none());
    }
}
