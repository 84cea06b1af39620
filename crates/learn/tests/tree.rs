//! Regression tree: hand-checked splits, leaf means, perfect fit, tie rule, speed.

mod common;
use common::*;
use rand::RngExt;
use wristemg_learn::{Matrix, RegressionTree, TreeParams};

fn leaf(n: usize) -> TreeParams {
    TreeParams {
        min_samples_leaf: n,
        ..TreeParams::default()
    }
}

#[test]
fn step_function_splits_at_the_midpoint() {
    // y = 0 for x < 4.5, 10 above: one split at the midpoint 4.5 between 4 and 5.
    let x = Matrix::new(10, 1, (0..10).map(|v| v as f64).collect()).unwrap();
    let y: Vec<f64> = (0..10).map(|v| if v < 5 { 0.0 } else { 10.0 }).collect();
    let t = RegressionTree::fit(&x, &y, leaf(2)).unwrap();
    assert_eq!(t.n_leaves(), 2);
    assert_eq!(t.depth(), 1);
    assert_eq!(t.predict_one(&[4.5]), 0.0); // x <= threshold goes left
    assert_eq!(t.predict_one(&[4.5000001]), 10.0);
    assert_eq!(t.predict_one(&[-100.0]), 0.0);
    assert_eq!(t.predict_one(&[100.0]), 10.0);
}

#[test]
fn min_leaf_forbids_the_best_split() {
    // The jump is after the 2nd sample; with min leaf 3 the best allowed split puts the two
    // high values with one low value: left = {0, 1, 2}? No: the high values are first.
    // x = 0..8, y = [9, 9, 0, 0, 0, 0, 0, 0]. Allowed splits leave >= 3 on each side:
    // after 3 (left mean 6, right 0) up to after 5. Best = after 3 (SSE 18 vs more).
    let x = Matrix::new(8, 1, (0..8).map(|v| v as f64).collect()).unwrap();
    let y = [9.0, 9.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0];
    let t = RegressionTree::fit(&x, &y, leaf(3)).unwrap();
    assert_eq!(t.predict_one(&[0.0]), 6.0);
    assert_eq!(t.predict_one(&[2.0]), 6.0);
    assert_eq!(t.predict_one(&[3.0]), 0.0);
    // Left {9, 9, 0} (3 samples) cannot split again with min leaf 3: 2 leaves... the right
    // has 5 samples, all zero: a leaf too.
    assert_eq!(t.n_leaves(), 2);
    assert_eq!(t.leaf_samples(&[0.0]), 3);
    // With min leaf 4 only the middle split is allowed.
    let t4 = RegressionTree::fit(&x, &y, leaf(4)).unwrap();
    assert_eq!(t4.predict_one(&[0.0]), 4.5);
    assert_eq!(t4.predict_one(&[7.0]), 0.0);
    // With 5 no split keeps 5 on both sides: the root is a leaf at the mean.
    let t5 = RegressionTree::fit(&x, &y, leaf(5)).unwrap();
    assert_eq!(t5.n_leaves(), 1);
    assert_eq!(t5.predict_one(&[0.0]), 18.0 / 8.0);
}

#[test]
fn predictions_are_leaf_means_and_leaves_respect_min_size() {
    let mut r = rng(seed());
    let (n, d) = (2000, 5);
    let x = Matrix::new(n, d, (0..n * d).map(|_| r.random_range(0.0..1.0)).collect()).unwrap();
    let y: Vec<f64> = x
        .iter_rows()
        .map(|row| (row[0] * 6.0).sin() + row[1] * row[2] + 0.1 * normal(&mut r))
        .collect();
    let t = RegressionTree::fit(&x, &y, TreeParams::default()).unwrap();
    // Group training rows by their leaf (identified by the prediction and leaf size; a
    // collision of two leaves' means is practically impossible with noisy targets).
    let mut groups: std::collections::BTreeMap<u64, Vec<usize>> = Default::default();
    for (i, row) in x.iter_rows().enumerate() {
        groups
            .entry(t.predict_one(row).to_bits())
            .or_default()
            .push(i);
    }
    assert_eq!(groups.len(), t.n_leaves());
    for (bits, rows) in &groups {
        let mean = rows.iter().map(|&i| y[i]).sum::<f64>() / rows.len() as f64;
        assert!(isclose(f64::from_bits(*bits), mean, 1e-12, 1e-12));
        assert!(rows.len() >= 10, "leaf with {} samples", rows.len());
        assert_eq!(t.leaf_samples(x.row(rows[0])), rows.len());
    }
    assert_eq!(t.predict(&x).len(), n);
}

#[test]
fn perfect_fit_with_min_leaf_one_and_distinct_x() {
    let mut r = rng(seed() + 3);
    let n = 500;
    let mut xs: Vec<f64> = (0..n).map(|i| i as f64 * 0.37).collect();
    // Shuffle so that sorting is exercised.
    for i in (1..n).rev() {
        let j = r.random_range(0..=i);
        xs.swap(i, j);
    }
    let x = Matrix::new(n, 1, xs.clone()).unwrap();
    let y: Vec<f64> = (0..n).map(|_| normal(&mut r)).collect();
    let t = RegressionTree::fit(&x, &y, leaf(1)).unwrap();
    for (row, want) in x.iter_rows().zip(&y) {
        assert_eq!(t.predict_one(row), *want);
    }
    assert_eq!(t.n_leaves(), n);
}

#[test]
fn ties_go_to_the_lowest_feature_then_threshold() {
    // Features 0 and 1 are identical: the split must use feature 0.
    let x = Matrix::from_rows(&[[0.0, 0.0], [1.0, 1.0], [2.0, 2.0], [3.0, 3.0]]).unwrap();
    let y = [0.0, 0.0, 1.0, 1.0];
    let t = RegressionTree::fit(&x, &y, leaf(1)).unwrap();
    assert_eq!(t.predict_one(&[0.0, 3.0]), 0.0);
    assert_eq!(t.predict_one(&[3.0, 0.0]), 1.0);
    // y symmetric: splits after 1 and after 3 tie (SSE equal); the lower threshold wins.
    let x = Matrix::new(4, 1, vec![0.0, 1.0, 2.0, 3.0]).unwrap();
    let y = [0.0, 1.0, 1.0, 0.0];
    let t = RegressionTree::fit(
        &x,
        &y,
        TreeParams {
            max_depth: Some(1),
            ..leaf(1)
        },
    )
    .unwrap();
    // Split after x = 0 (threshold 0.5) or after x = 2 (2.5) give the same decrease.
    assert_eq!(t.predict_one(&[0.0]), 0.0);
    assert!(isclose(t.predict_one(&[1.0]), 2.0 / 3.0, 1e-15, 0.0));
}

#[test]
fn max_depth_and_constant_targets_stop_growth() {
    let x = Matrix::new(100, 1, (0..100).map(|v| v as f64).collect()).unwrap();
    let y: Vec<f64> = (0..100).map(|v| v as f64).collect();
    let t = RegressionTree::fit(
        &x,
        &y,
        TreeParams {
            max_depth: Some(3),
            ..leaf(1)
        },
    )
    .unwrap();
    assert_eq!(t.depth(), 3);
    assert_eq!(t.n_leaves(), 8);
    let t = RegressionTree::fit(&x, &[2.5; 100], leaf(1)).unwrap();
    assert_eq!(t.n_leaves(), 1);
    // Repeated x values never get separated.
    let x = Matrix::new(6, 1, vec![1.0, 1.0, 1.0, 2.0, 2.0, 2.0]).unwrap();
    let t = RegressionTree::fit(&x, &[0.0, 1.0, 2.0, 3.0, 4.0, 5.0], leaf(1)).unwrap();
    assert_eq!(t.n_leaves(), 2);
    assert_eq!(t.predict_one(&[1.0]), 1.0);
}

#[test]
fn serde_round_trip_and_errors() {
    let x = Matrix::new(30, 1, (0..30).map(|v| v as f64).collect()).unwrap();
    let y: Vec<f64> = (0..30).map(|v| (v as f64).sqrt()).collect();
    let t = RegressionTree::fit(&x, &y, leaf(2)).unwrap();
    let back: RegressionTree = serde_json::from_str(&serde_json::to_string(&t).unwrap()).unwrap();
    // serde_json without its `float_roundtrip` feature may change the last bit of a float.
    assert_eq!(back.n_leaves(), t.n_leaves());
    for q in 0..60 {
        let q = [q as f64 * 0.5];
        assert!(isclose(back.predict_one(&q), t.predict_one(&q), 1e-15, 0.0));
    }
    assert!(RegressionTree::fit(&x, &y[..29], leaf(2)).is_err());
    assert!(RegressionTree::fit(&x, &y, leaf(0)).is_err());
    let mut bad = y.clone();
    bad[3] = f64::NAN;
    assert!(RegressionTree::fit(&x, &bad, leaf(2)).is_err());
}
