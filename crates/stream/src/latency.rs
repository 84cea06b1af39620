//! Per-sample latency statistics in a histogram allocated once.

use serde::Serialize;

/// A fixed-resolution latency histogram: `record` is O(1) and never allocates.
///
/// Quantiles are the upper edge of the bin they fall in (so they over- rather than
/// under-state latency by at most one resolution step); values beyond the range go to an
/// overflow count and quantiles landing there report the exact maximum.
#[derive(Debug, Clone)]
pub struct LatencyStats {
    bins: Vec<u64>,
    resolution_ns: u64,
    overflow: u64,
    count: u64,
    max_ns: u64,
    sum_ns: u128,
}

/// A snapshot of [`LatencyStats`], in microseconds.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Default)]
pub struct LatencySummary {
    /// Number of samples.
    pub count: u64,
    /// Median, µs.
    pub p50_us: f64,
    /// 99th percentile, µs.
    pub p99_us: f64,
    /// Maximum, µs.
    pub max_us: f64,
    /// Mean, µs.
    pub mean_us: f64,
}

impl Default for LatencyStats {
    /// 50 ns resolution up to 20 ms (400 000 bins, 3.2 MB).
    fn default() -> Self {
        Self::new(50, 20_000_000)
    }
}

impl LatencyStats {
    /// A histogram of `range_ns / resolution_ns` bins.
    ///
    /// # Panics
    /// If `resolution_ns` is 0.
    pub fn new(resolution_ns: u64, range_ns: u64) -> Self {
        assert!(resolution_ns > 0, "latency resolution must be > 0 ns");
        let n = range_ns.div_ceil(resolution_ns).max(1) as usize;
        Self {
            bins: vec![0; n],
            resolution_ns,
            overflow: 0,
            count: 0,
            max_ns: 0,
            sum_ns: 0,
        }
    }

    /// Records one latency.
    pub fn record(&mut self, ns: u64) {
        let i = (ns / self.resolution_ns) as usize;
        match self.bins.get_mut(i) {
            Some(b) => *b += 1,
            None => self.overflow += 1,
        }
        self.count += 1;
        self.max_ns = self.max_ns.max(ns);
        self.sum_ns += ns as u128;
    }

    /// Number of recorded values.
    pub fn count(&self) -> u64 {
        self.count
    }

    /// Forgets everything (keeps the allocation).
    pub fn clear(&mut self) {
        self.bins.fill(0);
        self.overflow = 0;
        self.count = 0;
        self.max_ns = 0;
        self.sum_ns = 0;
    }

    /// The `q` quantile (`0..=1`), ns; 0 when empty.
    pub fn quantile_ns(&self, q: f64) -> u64 {
        if self.count == 0 {
            return 0;
        }
        let rank = ((q.clamp(0.0, 1.0) * self.count as f64).ceil() as u64).max(1);
        let mut seen = 0;
        for (i, &b) in self.bins.iter().enumerate() {
            seen += b;
            if seen >= rank {
                return ((i as u64 + 1) * self.resolution_ns).min(self.max_ns);
            }
        }
        self.max_ns
    }

    /// The maximum, ns.
    pub fn max_ns(&self) -> u64 {
        self.max_ns
    }

    /// p50, p99, max and mean in µs.
    pub fn summary(&self) -> LatencySummary {
        let us = |ns: u64| ns as f64 / 1000.0;
        LatencySummary {
            count: self.count,
            p50_us: us(self.quantile_ns(0.5)),
            p99_us: us(self.quantile_ns(0.99)),
            max_us: us(self.max_ns),
            mean_us: if self.count == 0 {
                0.0
            } else {
                self.sum_ns as f64 / self.count as f64 / 1000.0
            },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_against_sorted_oracle() {
        let mut h = LatencyStats::new(10, 100_000);
        let mut v: Vec<u64> = (0..1000u64).map(|i| (i * 7919) % 50_000).collect();
        for &x in &v {
            h.record(x);
        }
        v.sort();
        for q in [0.5, 0.9, 0.99] {
            let exact = v[((q * 1000.0) as usize).saturating_sub(1)];
            let got = h.quantile_ns(q);
            assert!(got >= exact && got <= exact + 10, "q{q}: {got} vs {exact}");
        }
        assert_eq!(h.max_ns(), *v.last().unwrap());
        let s = h.summary();
        assert_eq!(s.count, 1000);
        assert!((s.max_us - *v.last().unwrap() as f64 / 1000.0).abs() < 1e-12);
    }

    #[test]
    fn overflow_reports_the_maximum() {
        let mut h = LatencyStats::new(100, 1000);
        h.record(50);
        h.record(5_000_000);
        assert_eq!(h.quantile_ns(1.0), 5_000_000);
        assert_eq!(h.quantile_ns(0.5), 100, "upper edge of the first bin");
        h.clear();
        assert_eq!(h.summary(), LatencySummary::default());
    }
}
