//! Seeded clustered data for the learn tests and benches; tolerances and the seed come from
//! `wristemg-testkit` (re-exported here).
#![allow(dead_code)]

use rand::RngExt;
use rand_chacha::ChaCha8Rng;
use wristemg_learn::Matrix;
// Each test binary uses its own subset of these.
#[allow(unused_imports)]
pub use wristemg_testkit::{
    isclose,
    seeded::{normal, rng, seed},
};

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
