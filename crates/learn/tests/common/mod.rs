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

/// A stream of `len` queries in `d` dims that moves like consecutive EMG windows: each
/// query is the previous one plus Gaussian steps of `step` per coordinate, starting at a
/// row of `x`, and every `jump_every` queries (0: never) it jumps to another row of `x`
/// (a large step between two queries).
pub fn walk(r: &mut ChaCha8Rng, x: &Matrix, len: usize, step: f64, jump_every: usize) -> Matrix {
    let d = x.cols;
    let mut q: Vec<f64> = x.row(r.random_range(0..x.rows)).to_vec();
    let mut data = Vec::with_capacity(len * d);
    for t in 0..len {
        if jump_every > 0 && t > 0 && t % jump_every == 0 {
            q.copy_from_slice(x.row(r.random_range(0..x.rows)));
        }
        for v in q.iter_mut() {
            *v += step * normal(r);
        }
        data.extend_from_slice(&q);
    }
    Matrix::new(len, d, data).unwrap()
}
