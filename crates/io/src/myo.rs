//! The Myo data set's raw files (Côté-Allard et al., 2019):
//! `<Female|Male><n>/training0/classe_<i>.dat`.
//!
//! Each file is raw little-endian int16, 8 channels interleaved (sample 0 ch0..ch7, sample 1
//! ch0..ch7, ...), recorded at 200 Hz. The file index `i` encodes the class and the cycle:
//! gesture = `i mod 7` ([`Gesture::from_code`]), cycle = `i div 7`. The subject is the folder
//! above the session folder, the session is the folder holding the file. `experiment.csv`
//! beside the subject's session folders holds `key,value,...` rows (sex, age, circumference,
//! ...), copied into [`wristemg_core::Meta::extra`] with lower-case keys; the non-empty values
//! of a row are joined with `,`.

use crate::{IoError, ReadOptions};
use std::path::Path;
use wristemg_core::{EmgUnit, Gesture, Hand, LabelSource, Meta, Quirk, Recording, Signals};

/// The data set's sampling rate (Hz).
pub const RATE_HZ: f64 = 200.0;
/// Channels per sample.
pub const CHANNELS: usize = 8;

/// The file index of a `classe_<i>.dat` name.
///
/// ```
/// assert_eq!(wristemg_io::myo::class_index("classe_23.dat"), Some(23));
/// assert_eq!(wristemg_io::myo::class_index("class_2.dat"), None);
/// ```
pub fn class_index(file_name: &str) -> Option<u32> {
    file_name
        .strip_prefix("classe_")?
        .strip_suffix(".dat")?
        .parse()
        .ok()
}

/// Parses an `experiment.csv` text into key/value pairs, and reports rows it could not use.
pub fn parse_experiment(text: &str) -> (Vec<(String, String)>, Vec<String>) {
    let mut kv = Vec::new();
    let mut odd = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() {
            continue;
        }
        let mut fields = line.split(',').map(str::trim);
        let key = fields.next().unwrap_or("").to_ascii_lowercase();
        let values: Vec<&str> = fields.filter(|f| !f.is_empty()).collect();
        if key.is_empty() || values.is_empty() {
            odd.push(format!("line {}: '{}'", i + 1, crate::limits::clip(line)));
            continue;
        }
        kv.push((key, values.join(",")));
    }
    (kv, odd)
}

/// Reads one `classe_<i>.dat` file.
pub fn read(path: &Path, opts: &ReadOptions) -> Result<Recording, IoError> {
    let _ = opts;
    let bytes = crate::csv_input::read_bytes(path)?;
    parse(path, &bytes)
}

/// Parses the bytes of one `classe_<i>.dat` file; `path` gives the class, subject, session and
/// the place of `experiment.csv`.
pub fn parse(path: &Path, bytes: &[u8]) -> Result<Recording, IoError> {
    let name = path
        .file_name()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    let index = class_index(&name).ok_or_else(|| {
        IoError::invalid(
            path,
            format!(
                "file name '{name}' is not classe_<i>.dat (expected the class index in the name)"
            ),
        )
    })?;
    if bytes.is_empty() {
        return Err(IoError::Empty {
            path: path.to_path_buf(),
            expected: "raw little-endian int16 samples, 8 channels interleaved",
        });
    }
    let frame = 2 * CHANNELS;
    if bytes.len() % frame != 0 {
        return Err(IoError::RaggedBinary {
            path: path.to_path_buf(),
            bytes: bytes.len() as u64,
            frame_bytes: frame,
            expected: "8 channels of little-endian int16",
        });
    }
    let samples = bytes.len() / frame;
    crate::limits::check_count(path, "samples", samples, crate::limits::MAX_SAMPLES)?;
    let mut data = crate::limits::try_vec(bytes.len() / 2, path, "the EMG samples")?;
    data.extend(
        bytes
            .chunks_exact(2)
            .map(|b| f64::from(i16::from_le_bytes([b[0], b[1]]))),
    );
    // Gesture::from_code cannot fail for a value below 7.
    let gesture = Gesture::from_code((index % 7) as u8).unwrap_or(Gesture::Neutral);
    let session_dir = path.parent();
    let session = session_dir
        .and_then(|p| p.file_name())
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    let subject_dir = session_dir.and_then(|p| p.parent());
    let subject = subject_dir
        .and_then(|p| p.file_name())
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    let mut meta = Meta {
        subject,
        hand: Hand::Unknown,
        session,
        task: gesture.name().into(),
        cycle: Some(index / 7),
        source: path.to_path_buf(),
        format: crate::Format::MyoDat.name().into(),
        ..Meta::default()
    };
    crate::set_emg_unit(
        &mut meta,
        EmgUnit::MyoCounts,
        "Myo counts (int8 range, stored as little-endian int16)",
        "none",
    );
    meta.extra.insert("class_index".into(), index.to_string());
    let mut quirks = Vec::new();
    if let Some(dir) = subject_dir {
        let exp = dir.join("experiment.csv");
        match crate::csv_input::read_bytes(&exp) {
            Ok(b) => {
                let (kv, odd) = parse_experiment(&String::from_utf8_lossy(&b));
                for (k, v) in kv {
                    meta.extra.insert(k, v);
                }
                if !odd.is_empty() {
                    let shown = odd.len().min(crate::limits::QUIRK_EXAMPLES);
                    quirks.push(Quirk {
                        kind: "odd_metadata_row".into(),
                        detail: format!(
                            "{}: skipped {} rows: {}{}",
                            exp.display(),
                            odd.len(),
                            odd[..shown].join("; "),
                            if odd.len() > shown { "; ..." } else { "" }
                        ),
                    });
                }
            }
            Err(e) => quirks.push(Quirk {
                kind: "no_metadata".into(),
                detail: format!(
                    "{} not read: {}",
                    exp.display(),
                    crate::limits::clip(&e.to_string())
                ),
            }),
        }
    }
    let emg = Signals::new(CHANNELS, data).map_err(|e| IoError::invalid(path, e.to_string()))?;
    let mut rec = Recording::new(meta, RATE_HZ, emg);
    rec.label_all(gesture, LabelSource::FileName);
    rec.quirks = quirks;
    Ok(rec)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn experiment_rows() {
        let (kv, odd) =
            parse_experiment("Sex,M,,\nAge,23,,\nTimeMyo,,29.39,40.37\n,,,\nLonely,,,\n");
        assert_eq!(kv[0], ("sex".into(), "M".into()));
        assert_eq!(kv[2], ("timemyo".into(), "29.39,40.37".into()));
        assert_eq!(odd.len(), 2);
    }
}
