//! Tolerances.

/// numpy-style `isclose`: `|a - b| <= atol + rtol * |b|` (`b` is the reference value).
/// ```
/// use wristemg_testkit::isclose;
/// assert!(isclose(1.0 + 1e-10, 1.0, 1e-9, 0.0));
/// assert!(!isclose(1.1, 1.0, 1e-9, 1e-9));
/// ```
pub fn isclose(a: f64, b: f64, rtol: f64, atol: f64) -> bool {
    (a - b).abs() <= atol + rtol * b.abs()
}

/// Symmetric relative closeness: equal, or `|a - b| <= rtol * max(|a|, |b|)` (with a floor of
/// 1e-300 so that two zeros of opposite sign compare equal and tiny values do not divide
/// anything).
/// ```
/// use wristemg_testkit::close_rel;
/// assert!(close_rel(100.0, 100.0 + 1e-8, 1e-9));
/// assert!(!close_rel(0.0, 1e-12, 1e-9));
/// ```
pub fn close_rel(a: f64, b: f64, rtol: f64) -> bool {
    a == b || (a - b).abs() <= rtol * a.abs().max(b.abs()).max(1e-300)
}

/// Asserts that `got` and `want` have the same length and every pair passes
/// [`isclose`]`(got, want, rtol, atol)`. The values are read as rows of `width` columns, and the
/// first offender is reported by row and column (`width = 1`: by index). Prints the worst
/// relative difference of a passing comparison to stderr (seen with `--nocapture`).
///
/// # Panics
/// On a length mismatch, a value outside the tolerance, or `width == 0`.
pub fn assert_all_close(what: &str, got: &[f64], want: &[f64], width: usize, rtol: f64, atol: f64) {
    assert!(width > 0, "{what}: width 0");
    assert_eq!(
        got.len(),
        want.len(),
        "{what}: lengths differ (got {}, want {})",
        got.len(),
        want.len()
    );
    let mut worst = 0.0f64;
    for (i, (&g, &w)) in got.iter().zip(want).enumerate() {
        assert!(
            isclose(g, w, rtol, atol),
            "{what}: row {} column {}: got {g:.12e}, want {w:.12e} (diff {:.3e}, tolerance {:.3e})",
            i / width,
            i % width,
            (g - w).abs(),
            atol + rtol * w.abs()
        );
        if w != 0.0 {
            worst = worst.max(((g - w) / w).abs());
        }
    }
    eprintln!(
        "{what}: {} values, worst relative diff {worst:.2e}",
        got.len()
    );
}

/// [`assert_all_close`] on a flat sequence: the first offender is reported by index.
pub fn assert_close(what: &str, got: &[f64], want: &[f64], rtol: f64, atol: f64) {
    assert_all_close(what, got, want, 1, rtol, atol);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn isclose_is_relative_to_the_reference() {
        assert!(isclose(0.0, 0.0, 0.0, 0.0));
        assert!(isclose(1.5, 1.0, 0.5, 0.0));
        assert!(!isclose(1.0, 1.5, 0.3, 0.0)); // 0.5 > 0.3 * 1.5
        assert!(isclose(1e-13, 0.0, 0.0, 1e-12));
        assert!(!isclose(f64::NAN, 1.0, 1.0, 1.0));
    }

    #[test]
    fn close_rel_is_symmetric() {
        for (a, b) in [(1.0, 1.0 + 1e-10), (-3.0, -3.0 - 3e-10), (0.0, -0.0)] {
            assert!(close_rel(a, b, 1e-9) && close_rel(b, a, 1e-9));
        }
        assert!(!close_rel(1.0, 1.01, 1e-3));
        assert!(!close_rel(f64::NAN, f64::NAN, 1.0));
    }

    #[test]
    fn assert_all_close_passes_within_tolerance() {
        assert_all_close("ok", &[1.0, 2.0 + 1e-12], &[1.0, 2.0], 2, 1e-9, 0.0);
    }

    #[test]
    #[should_panic(expected = "row 1 column 0")]
    fn assert_all_close_names_the_offender() {
        assert_all_close("bad", &[1.0, 2.0, 3.0], &[1.0, 2.0, 3.5], 2, 1e-9, 0.0);
    }

    #[test]
    #[should_panic(expected = "lengths differ")]
    fn assert_all_close_checks_lengths() {
        assert_all_close("short", &[1.0], &[1.0, 2.0], 1, 0.0, 0.0);
    }
}
