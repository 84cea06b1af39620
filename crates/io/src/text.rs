//! Small helpers shared by the CSV-based readers: reading a file, iterating records with their
//! line numbers, parsing numbers with a precise error.

use crate::IoError;
use std::path::Path;

/// Reads a whole file, mapping the error to [`IoError::Io`].
pub(crate) fn read_bytes(path: &Path) -> Result<Vec<u8>, IoError> {
    std::fs::read(path).map_err(|e| IoError::io(path, e))
}

/// A CSV reader that does not interpret a header and accepts rows of any length, so that the
/// readers can check the field count themselves and name the offending line.
pub(crate) fn csv_reader(bytes: &[u8], comment: bool) -> csv::Reader<&[u8]> {
    csv::ReaderBuilder::new()
        .has_headers(false)
        .flexible(true)
        .comment(if comment { Some(b'#') } else { None })
        .from_reader(bytes)
}

/// Reads the next record; returns its 1-based line number with it.
pub(crate) fn next_record(
    rdr: &mut csv::Reader<&[u8]>,
    rec: &mut csv::StringRecord,
    path: &Path,
) -> Result<Option<u64>, IoError> {
    match rdr.read_record(rec) {
        Ok(true) => Ok(Some(rec.position().map(|p| p.line()).unwrap_or(0))),
        Ok(false) => Ok(None),
        Err(e) => {
            let line = e.position().map(|p| p.line()).unwrap_or(0);
            let message = match e.kind() {
                csv::ErrorKind::Utf8 { .. } => {
                    "invalid UTF-8 text (expected a text CSV file)".into()
                }
                _ => format!("unreadable CSV ({e})"),
            };
            Err(IoError::Syntax {
                path: path.to_path_buf(),
                line,
                message,
            })
        }
    }
}

/// Parses one numeric field. `allow_non_finite` keeps NaN/infinity; otherwise they are an
/// error naming line and column. Values are never altered.
pub(crate) fn parse_num(
    field: &str,
    path: &Path,
    line: u64,
    column: &str,
    allow_non_finite: bool,
) -> Result<f64, IoError> {
    let t = field.trim();
    match t.parse::<f64>() {
        Ok(v) if v.is_finite() || allow_non_finite => Ok(v),
        Ok(_) => Err(IoError::NonFinite {
            path: path.to_path_buf(),
            line,
            column: column.to_string(),
            value: t.to_string(),
        }),
        Err(_) => Err(IoError::NotNumeric {
            path: path.to_path_buf(),
            line,
            column: column.to_string(),
            value: t.to_string(),
        }),
    }
}

/// Counts non-finite values.
pub(crate) fn count_non_finite(xs: &[f64]) -> usize {
    xs.iter().filter(|v| !v.is_finite()).count()
}

/// Decodes `%XX` escapes; returns `None` when an escape is not valid hex or the result is not
/// UTF-8.
pub(crate) fn percent_decode(s: &str) -> Option<String> {
    let b = s.as_bytes();
    let mut out = Vec::with_capacity(b.len());
    let mut i = 0;
    while i < b.len() {
        if b[i] == b'%' {
            let hex = s.get(i + 1..i + 3)?;
            out.push(u8::from_str_radix(hex, 16).ok()?);
            i += 3;
        } else {
            out.push(b[i]);
            i += 1;
        }
    }
    String::from_utf8(out).ok()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percent_decoding() {
        assert_eq!(percent_decode("22%3A44%3A18").as_deref(), Some("22:44:18"));
        assert_eq!(percent_decode("a%zz"), None);
        assert_eq!(percent_decode("a%4"), None);
    }

    #[test]
    fn numbers_keep_their_value_or_fail_precisely() {
        let p = Path::new("x.csv");
        assert_eq!(parse_num(" -8.00000000", p, 3, "c", false).unwrap(), -8.0);
        assert!(matches!(
            parse_num("abc", p, 3, "c", false),
            Err(IoError::NotNumeric { line: 3, .. })
        ));
        assert!(matches!(
            parse_num("NaN", p, 4, "c", false),
            Err(IoError::NonFinite { line: 4, .. })
        ));
        assert!(parse_num("inf", p, 4, "c", true).unwrap().is_infinite());
    }
}
