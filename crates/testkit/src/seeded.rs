//! Reproducible randomness for tests and benches.

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// The test seed: `WRISTEMG_TEST_SEED` or 42, printed to stderr so that a failure can be
/// reproduced.
pub fn seed() -> u64 {
    let s = std::env::var("WRISTEMG_TEST_SEED")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(42);
    eprintln!("seed = {s}");
    s
}

/// A ChaCha8 generator from `seed`.
pub fn rng(seed: u64) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(seed)
}

/// A standard normal by Box-Muller.
pub fn normal(r: &mut ChaCha8Rng) -> f64 {
    let u1: f64 = r.random_range(f64::EPSILON..1.0);
    let u2: f64 = r.random_range(0.0..1.0);
    (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
}
