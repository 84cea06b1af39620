//! Timing of the three KNN searches and of one cross-validation fold at the caller's scale.
//! Run in release: `cargo test -p wristemg-learn --release --test knn_speed -- --ignored --nocapture`.

mod common;
use common::*;
use std::time::Instant;
use wristemg_learn::{Knn, KnnAlgorithm, KnnParams, Pca, Standardiser};

#[test]
#[ignore]
fn searches_side_by_side() {
    let mut r = rng(5);
    for &n in &[3000, 6000, 20_000] {
        for &d in &[3, 5, 8, 10, 12, 15, 20, 30] {
            let (x, y) = clusters(&mut r, n, d, 6, 1.0);
            let (q, _) = clusters(&mut r, 1500, d, 6, 1.2);
            let mut line = format!("n={n:>6} d={d:>2}:");
            for alg in [
                KnnAlgorithm::Brute,
                KnnAlgorithm::KdTree,
                KnnAlgorithm::Screen,
            ] {
                let t0 = Instant::now();
                let knn = Knn::fit(
                    &x,
                    &y,
                    KnnParams {
                        k: 10,
                        algorithm: alg,
                    },
                )
                .unwrap();
                let fit = t0.elapsed().as_secs_f64();
                let mut s = knn.scratch();
                let t0 = Instant::now();
                let mut acc = 0usize;
                for row in q.iter_rows() {
                    acc += knn.predict_into(row, &mut s).class as usize;
                }
                let per = t0.elapsed().as_secs_f64() / q.rows as f64;
                line += &format!(
                    "  {alg:?} fit {:.1} ms, {:.1} us/query",
                    fit * 1e3,
                    per * 1e6
                );
                std::hint::black_box(acc);
            }
            eprintln!("{line}");
        }
    }
}

#[test]
#[ignore]
fn one_fold_at_caller_scale() {
    // ~6000 training / 1500 test instances, 3-30 raw features (channels x 11 + 4 in the
    // paper's expansion would be 15..92; after PCA 3..30).
    let mut r = rng(9);
    for &d in &[3, 10, 20, 30] {
        let (mut x, y) = clusters(&mut r, 6000, d, 6, 1.0);
        let (mut q, _) = clusters(&mut r, 1500, d, 6, 1.0);
        let t0 = Instant::now();
        let s = Standardiser::fit(&x).unwrap();
        s.transform(&mut x);
        s.transform(&mut q);
        let pca = Pca::fit(&x, 0.95).unwrap();
        let z = pca.transform(&x);
        let zq = pca.transform(&q);
        let knn = Knn::fit(&z, &y, KnnParams::default()).unwrap();
        let mut sc = knn.scratch();
        let pred: Vec<u8> = zq
            .iter_rows()
            .map(|row| knn.predict_into(row, &mut sc).class)
            .collect();
        let serial = t0.elapsed().as_secs_f64();
        let t0 = Instant::now();
        let batch = knn.predict_batch(&zq);
        let par = t0.elapsed().as_secs_f64();
        assert_eq!(batch.iter().map(|p| p.class).collect::<Vec<_>>(), pred);
        eprintln!(
            "fold d={d:>2} -> {} PCA dims ({}): whole fold single-threaded {:.1} ms; batch predict (rayon) {:.1} ms",
            pca.n_components(),
            if knn.uses_kdtree() { "kd-tree" } else { "scan" },
            serial * 1e3,
            par * 1e3
        );
    }
}
