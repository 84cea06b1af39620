//! Exact compact text for rows of `f64`: the little-endian bytes of each value, in base64
//! (RFC 4648 section 4, the standard alphabet, with `=` padding).
//!
//! A KNN's training set is most of a model file. Written as shortest round-trip decimals it
//! takes about 19 characters per value and its formatting and parsing dominated saving and
//! loading; as base64 it takes 10 2/3 characters per value, and encoding and decoding are
//! table look-ups. Every `f64` bit pattern survives (the bytes are the value), so a decoded
//! row is bit for bit the encoded one.
//!
//! Decoding is strict, so that one row has one spelling: the length must be a multiple of
//! 4, `=` may only end the text (at most two), the bits a padded group leaves unused must be
//! zero, and the bytes must be a whole number of values.
//!
//! ```
//! use wristemg_learn::packed::{decode_row, encode_row};
//! let row = [1.5, -0.0, f64::MIN_POSITIVE, 1e300];
//! let mut text = String::new();
//! encode_row(&row, &mut text);
//! let mut back = Vec::new();
//! assert_eq!(decode_row(&text, &mut back), Ok(4));
//! assert!(back.iter().zip(&row).all(|(a, b)| a.to_bits() == b.to_bits()));
//! assert!(decode_row("AAAA", &mut back).is_err()); // 3 bytes: not a whole value
//! ```

use crate::{Matrix, TrainForm, matrix::MatrixParts};
use serde::de::{self, DeserializeSeed, Deserializer, SeqAccess, Visitor};
use serde::{Deserialize, Serialize, Serializer};

// The codec itself is the `base64` crate's standard engine (RFC 4648 alphabet, canonical `=`
// padding required, non-zero unused bits refused), already in the workspace for the report's
// embedded images; this module adds the row layout, the length checks that bound the
// allocation and the error messages.
use base64::engine::general_purpose::STANDARD;
use base64::{DecodeError, Engine as _};

/// Characters [`encode_row`] writes for `n` values.
pub fn encoded_len(n: usize) -> usize {
    (n * 8).div_ceil(3) * 4
}

/// Appends the base64 of `row`'s little-endian bytes to `out`.
pub fn encode_row(row: &[f64], out: &mut String) {
    let mut bytes = Vec::with_capacity(row.len() * 8);
    for v in row {
        bytes.extend_from_slice(&v.to_le_bytes());
    }
    STANDARD.encode_string(&bytes, out);
}

/// Decodes `text` (see the module docs for what is accepted) and appends its values to
/// `out`; the number of values, or what is wrong. `out` grows by at most
/// `text.len() * 3 / 32` values, so the allocation is bounded by the text already read.
pub fn decode_row(text: &str, out: &mut Vec<f64>) -> Result<usize, String> {
    let t = text.as_bytes();
    if t.len() % 4 != 0 {
        return Err(format!(
            "{} base64 characters, not a multiple of 4",
            t.len()
        ));
    }
    let pad = t.iter().rev().take_while(|&&c| c == b'=').count();
    if pad > 2 {
        return Err(format!("{pad} '=' at the end (at most 2)"));
    }
    let n_bytes = t.len() / 4 * 3 - pad;
    if n_bytes % 8 != 0 {
        return Err(format!(
            "{n_bytes} bytes, not a whole number of 8-byte values"
        ));
    }
    let bytes = STANDARD.decode(t).map_err(|e| match e {
        DecodeError::InvalidByte(i, c) => format!(
            "character {i} ('{}') is not base64",
            (c as char).escape_default()
        ),
        DecodeError::InvalidLastSymbol { .. } => {
            "the unused bits of the last group are not zero".to_string()
        }
        other => format!("not canonical base64 ({other})"),
    })?;
    if bytes.len() != n_bytes {
        return Err(format!(
            "{} bytes decoded, {n_bytes} expected from the length",
            bytes.len()
        ));
    }
    let values = n_bytes / 8;
    out.reserve(values);
    for c in bytes.chunks_exact(8) {
        let mut a = [0u8; 8];
        a.copy_from_slice(c);
        out.push(f64::from_le_bytes(a));
    }
    Ok(values)
}

/// A matrix written with [`TrainForm::Packed`] data: `{"rows": R, "cols": C, "data":
/// ["<row 0>", ...]}`, one [`encode_row`] string per row.
pub(crate) struct PackedMatrix<'a>(pub(crate) &'a Matrix);

impl Serialize for PackedMatrix<'_> {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        use serde::ser::SerializeStruct;
        struct Rows<'a>(&'a Matrix);
        impl Serialize for Rows<'_> {
            fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
                use serde::ser::SerializeSeq;
                let m = self.0;
                let mut seq = s.serialize_seq(Some(m.rows))?;
                let mut text = String::with_capacity(encoded_len(m.cols));
                for r in 0..m.rows {
                    text.clear();
                    encode_row(m.row(r), &mut text);
                    seq.serialize_element(text.as_str())?;
                }
                seq.end()
            }
        }
        let m = self.0;
        let mut st = s.serialize_struct("Matrix", 3)?;
        st.serialize_field("rows", &m.rows)?;
        st.serialize_field("cols", &m.cols)?;
        st.serialize_field("data", &Rows(m))?;
        st.end()
    }
}

/// A matrix as read, in either form, with the form it was read in. Its shape is checked as
/// [`Matrix`]'s is (`data` holds exactly `rows x cols` values), and packed data must hold
/// `rows` strings of `cols` values each.
#[derive(Debug, Deserialize)]
#[serde(try_from = "StoredMatrixFile")]
pub(crate) struct StoredMatrix {
    pub(crate) matrix: Matrix,
    pub(crate) form: TrainForm,
}

#[derive(Deserialize)]
struct StoredMatrixFile {
    rows: usize,
    cols: usize,
    data: StoredData,
}

/// `data` as read: the values, the form, and for packed data the strings and the values
/// each held (all the same, checked while reading).
struct StoredData {
    values: Vec<f64>,
    form: Option<TrainForm>,
    strings: usize,
    per_string: usize,
}

impl TryFrom<StoredMatrixFile> for StoredMatrix {
    type Error = String;
    fn try_from(f: StoredMatrixFile) -> Result<Self, String> {
        let d = f.data;
        let form = d.form.unwrap_or(TrainForm::Decimal);
        if form == TrainForm::Packed && (d.strings != f.rows || d.per_string != f.cols) {
            return Err(format!(
                "matrix of {} rows x {} columns holds {} rows of {} values (data is not rows x \
                 cols long)",
                f.rows, f.cols, d.strings, d.per_string
            ));
        }
        let matrix = Matrix::try_from(MatrixParts {
            rows: f.rows,
            cols: f.cols,
            data: d.values,
        })?;
        Ok(Self { matrix, form })
    }
}

impl<'de> Deserialize<'de> for StoredData {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        d.deserialize_seq(DataVisitor)
    }
}

struct DataVisitor;

impl<'de> Visitor<'de> for DataVisitor {
    type Value = StoredData;
    fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        f.write_str("an array of numbers, or of base64 rows")
    }
    fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<StoredData, A::Error> {
        let mut out = StoredData {
            values: Vec::new(),
            form: None,
            strings: 0,
            per_string: 0,
        };
        while seq.next_element_seed(ElementSeed(&mut out))?.is_some() {}
        Ok(out)
    }
}

/// One element of `data`: a number (appended) or a base64 row (decoded and appended).
struct ElementSeed<'a>(&'a mut StoredData);

impl<'de> DeserializeSeed<'de> for ElementSeed<'_> {
    type Value = ();
    fn deserialize<D: Deserializer<'de>>(self, d: D) -> Result<(), D::Error> {
        d.deserialize_any(self)
    }
}

impl ElementSeed<'_> {
    fn number<E: de::Error>(self, v: f64) -> Result<(), E> {
        match self.0.form.get_or_insert(TrainForm::Decimal) {
            TrainForm::Decimal => {
                self.0.values.push(v);
                Ok(())
            }
            TrainForm::Packed => Err(E::custom(
                "a number among base64 rows (data holds one form or the other)",
            )),
        }
    }
}

impl<'de> Visitor<'de> for ElementSeed<'_> {
    type Value = ();
    fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        f.write_str("a number or a base64 row")
    }
    fn visit_f64<E: de::Error>(self, v: f64) -> Result<(), E> {
        self.number(v)
    }
    // As serde reads an integer into an f64 (`as`), which the decimal form has always done.
    #[allow(clippy::cast_precision_loss)]
    fn visit_u64<E: de::Error>(self, v: u64) -> Result<(), E> {
        self.number(v as f64)
    }
    #[allow(clippy::cast_precision_loss)]
    fn visit_i64<E: de::Error>(self, v: i64) -> Result<(), E> {
        self.number(v as f64)
    }
    fn visit_str<E: de::Error>(self, v: &str) -> Result<(), E> {
        let d = self.0;
        match d.form.get_or_insert(TrainForm::Packed) {
            TrainForm::Packed => {}
            TrainForm::Decimal => {
                return Err(E::custom(
                    "a base64 row among numbers (data holds one form or the other)",
                ));
            }
        }
        let n = decode_row(v, &mut d.values).map_err(|e| E::custom(format!("base64 row: {e}")))?;
        if d.strings == 0 {
            d.per_string = n;
        } else if n != d.per_string {
            return Err(E::custom(format!(
                "base64 row of {n} values, the first row has {}",
                d.per_string
            )));
        }
        d.strings += 1;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn bits(v: &[f64]) -> Vec<u64> {
        v.iter().map(|x| x.to_bits()).collect()
    }

    #[test]
    fn every_length_and_bit_pattern_round_trips() {
        let specials = [
            0.0,
            -0.0,
            1.0,
            -1.5,
            f64::MIN_POSITIVE,
            f64::from_bits(1),
            f64::MAX,
            f64::MIN,
            f64::INFINITY,
            f64::from_bits(0x7ff8_0000_0000_0001),
            0.1 + 0.2,
        ];
        let mut seed = 0x9e37_79b9_7f4a_7c15u64;
        for n in 0..40 {
            let row: Vec<f64> = (0..n)
                .map(|i| {
                    seed = seed
                        .wrapping_mul(6364136223846793005)
                        .wrapping_add(1442695040888963407);
                    if i % 3 == 0 {
                        specials[(seed >> 60) as usize % specials.len()]
                    } else {
                        f64::from_bits(seed)
                    }
                })
                .collect();
            let mut text = String::new();
            encode_row(&row, &mut text);
            assert_eq!(text.len(), encoded_len(n));
            let mut back = vec![7.0];
            assert_eq!(decode_row(&text, &mut back), Ok(n));
            assert_eq!(back[0], 7.0, "appends");
            assert_eq!(bits(&back[1..]), bits(&row), "n = {n}");
        }
    }

    #[test]
    fn matches_the_standard_alphabet() {
        // 1.0 is 00 00 00 00 00 00 f0 3f little-endian.
        let mut text = String::new();
        encode_row(&[1.0], &mut text);
        assert_eq!(text, "AAAAAAAA8D8=");
        text.clear();
        encode_row(&[f64::from_bits(0xfbff_bfff_ffff_ffff); 3], &mut text);
        assert!(text.contains('+') && text.contains('/'), "{text}");
    }

    #[test]
    fn malformed_text_is_refused_saying_what_is_wrong() {
        let mut out = Vec::new();
        let cases = [
            ("AAAAAAAA8D8", "multiple of 4"),
            ("AAAAAAAA8D8A", "not a whole number"),
            ("AAAAAA=A8D8=", "not base64"),
            ("AAAAAAAA8D.=", "'.'"),
            ("AAAAAAAA8===", "at most 2"),
            ("AAAAAAAA8D9=", "not zero"),
            ("AAAA", "3 bytes"),
        ];
        for (text, want) in cases {
            let err = decode_row(text, &mut out).unwrap_err();
            assert!(err.contains(want), "{text}: expected '{want}' in {err}");
        }
        // Two values: 16 bytes, so the last group holds one byte and ends in "==". Its second
        // character carries 2 of the byte's bits and 4 unused bits, which must be zero.
        let mut text = String::new();
        encode_row(&[1.0, 1.0], &mut text);
        assert!(text.ends_with("Pw=="), "{text}");
        text.replace_range(text.len() - 3..text.len() - 2, "x");
        let err = decode_row(&text, &mut out).unwrap_err();
        assert!(err.contains("not zero"), "{err}");
        assert!(out.is_empty(), "nothing appended on error");
        assert_eq!(decode_row("", &mut out), Ok(0));
    }
}
