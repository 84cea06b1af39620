//! Shared test helpers: seeded data and one closeness check.
#![allow(dead_code)]

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use wristemg_learn::Matrix;

/// `|a - b| <= atol + rtol * |b|`.
pub fn isclose(a: f64, b: f64, rtol: f64, atol: f64) -> bool {
    (a - b).abs() <= atol + rtol * b.abs()
}

/// The test seed: `WRISTEMG_TEST_SEED` or a fixed default, printed so failures reproduce.
pub fn seed() -> u64 {
    let s = std::env::var("WRISTEMG_TEST_SEED")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(42);
    eprintln!("seed = {s}");
    s
}

pub fn rng(seed: u64) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(seed)
}

/// A standard normal by Box-Muller.
pub fn normal(r: &mut ChaCha8Rng) -> f64 {
    let u1: f64 = r.random_range(f64::EPSILON..1.0);
    let u2: f64 = r.random_range(0.0..1.0);
    (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
}

/// `n` points in `d` dims around `classes` Gaussian centres, with class labels.
pub fn clusters(
    r: &mut ChaCha8Rng,
    n: usize,
    d: usize,
    classes: u8,
    spread: f64,
) -> (Matrix, Vec<u8>) {
    let centres: Vec<Vec<f64>> = (0..classes)
        .map(|_| (0..d).map(|_| 3.0 * normal(r)).collect())
        .collect();
    let mut data = Vec::with_capacity(n * d);
    let mut y = Vec::with_capacity(n);
    for _ in 0..n {
        let c = r.random_range(0..classes);
        for v in &centres[c as usize] {
            data.push(v + spread * normal(r));
        }
        y.push(c);
    }
    (Matrix::new(n, d, data).unwrap(), y)
}
