//! What every exact neighbour search shares: the squared distance (one summation order) and
//! the rule that keeps the k best with ties broken by the lower training index. The brute
//! scan, the kd-tree ([`crate::knn`]) and the single-precision screen ([`crate::screen`]) all
//! use these, so they return the same neighbours bit for bit.

/// Squared Euclidean distance, summed in dimension order (the one summation order every
/// search path uses, so equal points give bit-identical distances).
#[inline]
pub(crate) fn dist2(a: &[f64], b: &[f64]) -> f64 {
    let mut s = 0.0;
    for (x, y) in a.iter().zip(b) {
        let d = x - y;
        s += d * d;
    }
    s
}

/// Squared distance, or `None` once the partial sum exceeds `limit` (checked every 8
/// dimensions, so short vectors pay no per-term branch). The additions are the same, in the
/// same order, as in [`dist2`], so a returned value is bit-identical to it. Partial sums of
/// non-negative terms only grow (rounding is monotone), so a rejected point's full
/// distance is above `limit` too.
#[inline]
pub(crate) fn dist2_bounded(a: &[f64], b: &[f64], limit: f64) -> Option<f64> {
    let mut s = 0.0;
    for (ca, cb) in a.chunks(8).zip(b.chunks(8)) {
        for (x, y) in ca.iter().zip(cb) {
            let d = x - y;
            s += d * d;
        }
        if s > limit {
            return None;
        }
    }
    Some(s)
}

/// Inserts `(d, i)` into the ascending list `best` if it beats the last entry.
#[inline]
pub(crate) fn offer(best: &mut [(f64, u32)], d: f64, i: u32) {
    let k = best.len();
    let last = best[k - 1];
    if d < last.0 || (d == last.0 && i < last.1) {
        // A warm-started search may meet a point it already holds (same index, same
        // distance): keep one copy.
        if best.iter().any(|&(_, j)| j == i) {
            return;
        }
        let mut p = k - 1;
        while p > 0 {
            let q = best[p - 1];
            if d < q.0 || (d == q.0 && i < q.1) {
                best[p] = q;
                p -= 1;
            } else {
                break;
            }
        }
        best[p] = (d, i);
    }
}
