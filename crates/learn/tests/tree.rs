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

/// A direct CART written from the documented rules, independent of the fitting code's
/// presorted lists: every node sorts its own samples by each feature afresh (by
/// `total_cmp`, ties by sample index), scans the candidates in feature then position order
/// with the documented proxy, and numbers its children as the fitting code does (both
/// children when the parent splits, the left subtree first). Returned as the model file's
/// JSON (`dims`, `nodes`), so that the fitted tree can be compared field for field.
fn direct_cart(x: &Matrix, y: &[f64], p: TreeParams) -> serde_json::Value {
    struct Node {
        feature: u32,
        threshold: f64,
        left: u32,
        right: u32,
        value: f64,
        samples: u32,
    }
    let d = x.cols;
    let sorted_by = |idx: &[usize], j: usize| -> Vec<usize> {
        let mut v = idx.to_vec();
        v.sort_by(|&a, &b| {
            x.data[a * d + j]
                .total_cmp(&x.data[b * d + j])
                .then(a.cmp(&b))
        });
        v
    };
    // Sums in feature 0's order, as the documented leaf value and node total are.
    let leaf = |idx: &[usize]| -> Node {
        let s: f64 = sorted_by(idx, 0).iter().map(|&i| y[i]).sum();
        Node {
            feature: u32::MAX,
            threshold: 0.0,
            left: 0,
            right: 0,
            value: s / idx.len() as f64,
            samples: idx.len() as u32,
        }
    };
    let all: Vec<usize> = (0..x.rows).collect();
    let mut nodes = vec![leaf(&all)];
    let mut stack = vec![(0usize, all, 0usize)];
    while let Some((id, idx, depth)) = stack.pop() {
        let m = idx.len();
        if p.max_depth.is_some_and(|md| depth >= md)
            || m < p.min_samples_split
            || m < 2 * p.min_samples_leaf
        {
            continue;
        }
        let ys: Vec<f64> = sorted_by(&idx, 0).iter().map(|&i| y[i]).collect();
        let (lo, hi) = ys
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), &v| {
                (l.min(v), h.max(v))
            });
        if lo == hi {
            continue;
        }
        let mean = ys.iter().sum::<f64>() / m as f64;
        let total: f64 = ys.iter().map(|v| v - mean).sum();
        // (proxy, feature, threshold, order of the feature)
        let mut best: Option<(f64, usize, f64, Vec<usize>)> = None;
        for j in 0..d {
            let order = sorted_by(&idx, j);
            let xv = |k: usize| x.data[order[k] * d + j];
            let mut sl = 0.0;
            for pos in 0..m - 1 {
                sl += y[order[pos]] - mean;
                let nl = pos + 1;
                let (a, b) = (xv(pos), xv(pos + 1));
                if nl < p.min_samples_leaf || m - nl < p.min_samples_leaf || b <= a {
                    continue;
                }
                let sr = total - sl;
                let proxy = sl * sl / nl as f64 + sr * sr / (m - nl) as f64;
                if best.as_ref().is_none_or(|bs| proxy > bs.0) {
                    let mut t = a / 2.0 + b / 2.0;
                    if t >= b || !t.is_finite() {
                        t = a;
                    }
                    best = Some((proxy, j, t, order.clone()));
                }
            }
        }
        let Some((_, j, t, order)) = best else {
            continue;
        };
        let (l, r): (Vec<usize>, Vec<usize>) = order.iter().partition(|&&i| x.data[i * d + j] <= t);
        let (mut l, mut r) = (l, r);
        l.sort_unstable();
        r.sort_unstable();
        let (li, ri) = (nodes.len(), nodes.len() + 1);
        nodes.push(leaf(&l));
        nodes.push(leaf(&r));
        let n = &mut nodes[id];
        n.feature = j as u32;
        n.threshold = t;
        n.left = li as u32;
        n.right = ri as u32;
        stack.push((ri, r, depth + 1));
        stack.push((li, l, depth + 1));
    }
    serde_json::json!({
        "dims": d,
        "nodes": nodes.iter().map(|n| serde_json::json!({
            "feature": n.feature,
            "threshold": n.threshold,
            "left": n.left,
            "right": n.right,
            "value": n.value,
            "samples": n.samples,
        })).collect::<Vec<_>>(),
    })
}

#[test]
fn fitted_tree_equals_a_direct_cart_node_for_node() {
    // Continuous features, features with many ties (rounded), negative zeros beside
    // positive ones, and values that differ only in their last mantissa bits (the presort
    // orders them in a second step), under several leaf sizes and depths.
    #[derive(Debug, Clone, Copy, PartialEq)]
    enum Values {
        Continuous,
        Rounded,
        LastBits,
    }
    let mut r = rng(29);
    for (n, d, mode, p) in [
        (400usize, 3usize, Values::Continuous, leaf(10)),
        (300, 4, Values::Rounded, leaf(5)),
        (257, 2, Values::Rounded, leaf(1)),
        (350, 3, Values::LastBits, leaf(4)),
        (
            500,
            5,
            Values::Continuous,
            TreeParams {
                min_samples_leaf: 3,
                min_samples_split: 20,
                max_depth: Some(6),
            },
        ),
    ] {
        let data: Vec<f64> = (0..n * d)
            .map(|k| {
                let v = normal(&mut r);
                match mode {
                    // Few distinct values, and -0.0 from rounding small negatives.
                    Values::Rounded => {
                        (v * 2.0).round() / 2.0 * if k % 3 == 0 { -1.0 } else { 1.0 }
                    }
                    // +-(1 + m 2^-40), m in 0..48: equal upper 32 bits, some values equal.
                    Values::LastBits => {
                        let m = ((v.abs() * 20.0) as u64 % 48) as f64;
                        (1.0 + m * 2f64.powi(-40)).copysign(v)
                    }
                    Values::Continuous => v,
                }
            })
            .collect();
        let x = Matrix::new(n, d, data).unwrap();
        let y: Vec<f64> = x
            .iter_rows()
            .map(|row| 3.0 * row[0].abs() - row[d - 1] + 0.3 * normal(&mut r))
            .collect();
        let t = RegressionTree::fit(&x, &y, p).unwrap();
        let got = serde_json::to_value(&t).unwrap();
        let want = direct_cart(&x, &y, p);
        assert!(t.n_nodes() > 3, "n {n} d {d}: the tree should split");
        // As text, so that a sign of zero or a last bit would show.
        assert_eq!(
            got.to_string(),
            want.to_string(),
            "n {n} d {d} values {mode:?} params {p:?}"
        );
    }
}
