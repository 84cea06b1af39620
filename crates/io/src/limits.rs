//! The limits every reader enforces, and the helpers that enforce them.
//!
//! A recording file is untrusted input: every size it claims (a MAT element's byte count, a
//! `.wemg` header's sample and channel counts, a MAT array's dimensions) is checked against
//! the file's real size and against the limits below *before* anything is allocated. Large
//! buffers are obtained with `try_reserve`, so that even an allowed size that the machine
//! cannot hold ends in [`IoError::OutOfMemory`] (naming the file and what was being
//! allocated), never in an abort.
//!
//! | limit | value | applies to |
//! | --- | --- | --- |
//! | [`MAX_FILE_BYTES`] | 256 MiB | any file read (the real recordings are under 0.5 MiB) |
//! | [`MAX_SAMPLES`] | 4 194 304 (2^22) | samples of one recording (5.8 h at 200 Hz) |
//! | [`MAX_CHANNELS`] | 1024 | EMG, force or IMU columns of one recording |
//! | [`MAX_VALUES`] | 33 554 432 (2^25) | values of one array (samples x channels, a MAT array) |
//! | [`MAX_ELEMENT_BYTES`] | 256 MiB | one decompressed MAT element |
//! | [`MAX_DEFLATE_RATIO`] | 1032 | decompressed / compressed bytes (zlib's own maximum) |
//! | [`MAX_LINE_BYTES`] | 1 MiB | one CSV line (all fields) |
//! | [`MAX_FIELD_BYTES`] | 1024 | one CSV field (a shortest round-trip `f64` needs < 400) |
//! | [`ECHO_CHARS`] | 80 | characters of file content quoted in an error or quirk |
//! | [`MIN_RATE_HZ`]..=[`MAX_RATE_HZ`] | 1..=100 000 Hz | a recording's nominal sampling rate |
//! | [`MAX_DEPTH`] | 32 | folder levels below the folder given |
//! | [`MAX_XDF_STREAMS`] | 256 | streams of one XDF file |
//! | [`MAX_XML_BYTES`] | 4 MiB | one XML header or footer of an XDF file |
//! | [`QUIRK_EXAMPLES`] | 5 | details kept per quirk kind (the rest are counted) |

use crate::IoError;
use std::path::Path;
use wristemg_core::Quirk;

/// The largest file read, in bytes.
pub const MAX_FILE_BYTES: u64 = 256 << 20;
/// The most samples one recording may hold.
pub const MAX_SAMPLES: usize = 1 << 22;
/// The most EMG (or force, or IMU) columns one recording may hold.
pub const MAX_CHANNELS: usize = 1024;
/// The most values one array may hold (samples x channels; one MAT array).
pub const MAX_VALUES: usize = 1 << 25;
/// The largest decompressed MAT element, in bytes.
pub const MAX_ELEMENT_BYTES: u64 = 256 << 20;
/// The most a zlib stream can expand (deflate's maximum ratio is about 1032:1); a compressed
/// MAT element declaring more than this many bytes per compressed byte is refused.
pub const MAX_DEFLATE_RATIO: u64 = 1032;
/// The longest CSV line (all fields together), in bytes.
pub const MAX_LINE_BYTES: usize = 1 << 20;
/// The longest CSV field, in bytes.
pub const MAX_FIELD_BYTES: usize = 1024;
/// How many characters of file content an error or quirk quotes.
pub const ECHO_CHARS: usize = 80;
/// The lowest nominal sampling rate accepted, Hz.
pub const MIN_RATE_HZ: f64 = 1.0;
/// The highest nominal sampling rate accepted, Hz.
pub const MAX_RATE_HZ: f64 = 100_000.0;
/// Folder levels walked below the folder given; deeper folders are skipped with a warning.
pub const MAX_DEPTH: u32 = 32;
/// The most streams one XDF file may declare.
pub const MAX_XDF_STREAMS: usize = 256;
/// The largest XML header or footer of an XDF chunk, in bytes (LabRecorder's are a few KiB).
pub const MAX_XML_BYTES: usize = 4 << 20;
/// Details kept per quirk kind; further occurrences are only counted.
pub const QUIRK_EXAMPLES: usize = 5;

/// At most [`ECHO_CHARS`] characters of `s`, with the full length when it was cut.
///
/// ```
/// use wristemg_io::limits::clip;
/// assert_eq!(clip("12x"), "12x");
/// let long = "9".repeat(10_000);
/// let c = clip(&long);
/// assert!(c.len() < 120 && c.contains("10000 bytes"));
/// ```
pub fn clip(s: &str) -> String {
    match s.char_indices().nth(ECHO_CHARS) {
        None => s.to_string(),
        Some((cut, _)) => format!("{}... ({} bytes in all)", &s[..cut], s.len()),
    }
}

/// Checks a nominal sampling rate against [`MIN_RATE_HZ`]..=[`MAX_RATE_HZ`]; `origin` says
/// where the rate came from (for the error).
pub fn check_rate(path: &Path, rate_hz: f64, origin: &str) -> Result<f64, IoError> {
    if rate_hz.is_finite() && (MIN_RATE_HZ..=MAX_RATE_HZ).contains(&rate_hz) {
        Ok(rate_hz)
    } else {
        Err(IoError::Rate {
            path: path.to_path_buf(),
            rate_hz,
            origin: origin.to_string(),
        })
    }
}

/// An empty vector with room for `n` values, or [`IoError::OutOfMemory`] naming `what`.
pub(crate) fn try_vec<T>(n: usize, path: &Path, what: &str) -> Result<Vec<T>, IoError> {
    let mut v = Vec::new();
    wristemg_core::alloc::fallible(|| v.try_reserve_exact(n)).map_err(|_| {
        IoError::OutOfMemory {
            path: path.to_path_buf(),
            what: what.to_string(),
            bytes: (n as u64).saturating_mul(std::mem::size_of::<T>() as u64),
        }
    })?;
    Ok(v)
}

/// Refuses a count above a limit, before anything of that size is allocated.
pub(crate) fn check_count(
    path: &Path,
    what: &str,
    count: usize,
    limit: usize,
) -> Result<(), IoError> {
    if count > limit {
        return Err(IoError::TooLarge {
            path: path.to_path_buf(),
            what: format!("{what}: {count}"),
            limit: format!("at most {limit}"),
        });
    }
    Ok(())
}

/// Quirks gathered one kind at a time: each kind is one entry, holding the first
/// [`QUIRK_EXAMPLES`] details and the number of occurrences, so that a file repeating one
/// oddity a million times costs a few hundred bytes, not a million entries.
#[derive(Debug, Default)]
pub(crate) struct QuirkLog {
    kinds: Vec<(String, Vec<String>, usize)>,
}

impl QuirkLog {
    /// Records one occurrence.
    pub(crate) fn push(&mut self, kind: &str, detail: impl Into<String>) {
        let idx = match self.kinds.iter().position(|(k, _, _)| k == kind) {
            Some(i) => i,
            None => {
                self.kinds.push((kind.to_string(), Vec::new(), 0));
                self.kinds.len() - 1
            }
        };
        let (_, examples, count) = &mut self.kinds[idx];
        *count += 1;
        if examples.len() < QUIRK_EXAMPLES {
            let d: String = detail.into();
            // Details quote file content now and then; keep each one short.
            let d = if d.len() > 4 * ECHO_CHARS {
                let cut = d
                    .char_indices()
                    .nth(4 * ECHO_CHARS)
                    .map_or(d.len(), |(i, _)| i);
                format!("{}...", &d[..cut])
            } else {
                d
            };
            examples.push(d);
        }
    }

    /// Records a quirk (merged with those of its kind).
    pub(crate) fn push_quirk(&mut self, q: Quirk) {
        self.push(&q.kind, q.detail);
    }

    /// True when a quirk of that kind was recorded.
    pub(crate) fn has(&self, kind: &str) -> bool {
        self.kinds.iter().any(|(k, _, _)| k == kind)
    }

    /// One quirk per kind, in the order the kinds first occurred.
    pub(crate) fn into_vec(self) -> Vec<Quirk> {
        self.kinds
            .into_iter()
            .map(|(kind, examples, count)| {
                let detail = if count == 1 {
                    examples.into_iter().next().unwrap_or_default()
                } else if count <= examples.len() {
                    format!("{count} occurrences: {}", examples.join("; "))
                } else {
                    format!(
                        "{count} occurrences, the first {}: {}",
                        examples.len(),
                        examples.join("; ")
                    )
                };
                Quirk { kind, detail }
            })
            .collect()
    }
}

/// Merges quirks of the same kind into one entry with a count and the first few details, as
/// the readers log them; a list with one entry per kind is returned unchanged.
pub fn merge_quirks(quirks: Vec<Quirk>) -> Vec<Quirk> {
    let mut seen = std::collections::HashSet::new();
    if quirks.iter().all(|q| seen.insert(q.kind.clone())) {
        return quirks;
    }
    let mut log = QuirkLog::default();
    for q in quirks {
        log.push_quirk(q);
    }
    log.into_vec()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quirks_of_one_kind_are_counted_not_repeated() {
        let mut log = QuirkLog::default();
        for i in 0..1_000_000 {
            log.push("skipped_element", format!("element #{i}"));
        }
        log.push("nan", "3 values");
        let v = log.into_vec();
        assert_eq!(v.len(), 2);
        assert!(
            v[0].detail
                .starts_with("1000000 occurrences, the first 5: element #0;")
        );
        assert_eq!(v[1].detail, "3 values");
    }

    #[test]
    fn rates_outside_the_range_are_refused() {
        let p = Path::new("r.wemg");
        for r in [0.0, -5.0, f64::NAN, f64::INFINITY, 1e300, 0.5, 100_001.0] {
            let e = check_rate(p, r, "the metadata").unwrap_err().to_string();
            assert!(e.contains("r.wemg") && e.contains("the metadata"), "{e}");
        }
        assert_eq!(check_rate(p, 200.0, "x").unwrap(), 200.0);
    }
}
