//! KNN: the fast searches against the exhaustive oracle, tie rules, batch = single.
// Index loops mirror the matrix formulas being checked.
#![allow(clippy::needless_range_loop)]

mod common;
use common::*;
use proptest::prelude::*;
use wristemg_learn::{DOT_MAX_DIMS, Knn, KnnAlgorithm, KnnParams, Matrix, ScreenKernel};

fn check_same(knn: &Knn, queries: &Matrix) {
    let mut s = knn.scratch();
    for q in queries.iter_rows() {
        let fast = knn.neighbours_into(q, &mut s).to_vec();
        let oracle = knn.neighbours_exhaustive(q);
        assert_eq!(fast, oracle, "query {q:?}");
        assert_eq!(knn.predict_into(q, &mut s), knn.predict_exhaustive(q));
    }
}

/// Every search: the scan, the kd-tree and the screen with each kernel this CPU runs (the
/// default one, and the portable one forced when the default differs).
fn all_searches(x: &Matrix, y: &[u8], k: usize) -> Vec<Knn> {
    let mut all: Vec<Knn> = [
        KnnAlgorithm::Brute,
        KnnAlgorithm::KdTree,
        KnnAlgorithm::Screen,
    ]
    .map(|algorithm| Knn::fit(x, y, KnnParams { k, algorithm }).unwrap())
    .into();
    all.extend(screen_kernels(x, y, k).into_iter().skip(1));
    all
}

/// The screen once per kernel this CPU runs, the default kernel first.
fn screen_kernels(x: &Matrix, y: &[u8], k: usize) -> Vec<Knn> {
    let p = KnnParams {
        k,
        algorithm: KnnAlgorithm::Screen,
    };
    let default = Knn::fit(x, y, p).unwrap();
    let mut all = vec![default.clone()];
    for kernel in ScreenKernel::ALL {
        let mut knn = default.clone();
        if Some(kernel) != default.screen_kernel() && knn.set_screen_kernel(kernel) {
            all.push(knn);
        }
    }
    all
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 48, ..ProptestConfig::default() })]

    /// Small integer grids: many exact duplicates and distance ties.
    #[test]
    fn fast_equals_oracle_on_grids(
        d in 1usize..6,
        n in 20usize..400,
        k in 1usize..16,
        levels in 2i32..5,
        seed in any::<u64>(),
    ) {
        let mut r = rng(seed);
        use rand::RngExt;
        let x = Matrix::new(n, d, (0..n * d).map(|_| r.random_range(0..levels) as f64).collect()).unwrap();
        let y: Vec<u8> = (0..n).map(|_| r.random_range(0..4u8)).collect();
        let q = Matrix::new(30, d, (0..30 * d).map(|_| r.random_range(-1..levels + 1) as f64 * 0.5).collect()).unwrap();
        for knn in all_searches(&x, &y, k.min(n)) {
            check_same(&knn, &q);
            check_same(&knn, &x);
        }
    }

    /// The screen in the dimensions it is chosen for (up to 40), on data where single
    /// precision cannot tell neighbours apart: clusters far from the origin (offset 1e4,
    /// where an f32 step is 1e-3) whose points differ by about one f32 step or less, plus
    /// exact duplicates. The exact distances must still decide, so the screen's answers
    /// equal the oracle's (without the error bound in the threshold, this fails).
    #[test]
    fn screen_is_exact_below_f32_resolution(
        d in 1usize..41,
        n in 20usize..400,
        offset in prop_oneof![Just(0.0), Just(1e4)],
        spread in prop_oneof![Just(1.0), Just(1e-3), Just(3e-4), Just(1e-6)],
        seed in any::<u64>(),
    ) {
        let mut r = rng(seed);
        let (mut x, y) = clusters(&mut r, n, d, 4, 0.7);
        for v in x.data.iter_mut() {
            *v = offset + *v * spread;
        }
        for i in (0..n).step_by(5) {
            let src = x.row((i * 17) % n).to_vec();
            x.row_mut(i).copy_from_slice(&src);
        }
        let (mut q, _) = clusters(&mut r, 30, d, 4, 1.0);
        for v in q.data.iter_mut() {
            *v = offset + *v * spread;
        }
        for knn in screen_kernels(&x, &y, 10.min(n)) {
            prop_assert_eq!(knn.search_used(), KnnAlgorithm::Screen);
            check_same(&knn, &q);
            check_same(&knn, &x);
        }
    }

    /// Continuous clustered data, with some rows duplicated.
    #[test]
    fn fast_equals_oracle_on_clusters(
        d in 1usize..16,
        n in 50usize..600,
        seed in any::<u64>(),
    ) {
        let mut r = rng(seed);
        let (mut x, y) = clusters(&mut r, n, d, 6, 0.7);
        for i in (0..n).step_by(7) {
            let src = x.row((i * 31) % n).to_vec();
            x.row_mut(i).copy_from_slice(&src);
        }
        let (q, _) = clusters(&mut r, 40, d, 6, 1.5);
        for knn in all_searches(&x, &y, 10) {
            check_same(&knn, &q);
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 32, ..ProptestConfig::default() })]

    /// Streams of consecutive queries (a random walk through the training clusters, as the
    /// per-sample chain and a study's time-ordered test rows give), with jumps (a large step
    /// between two queries), optionally on a half-unit grid (exact duplicates and distance
    /// ties), and one NaN query in the middle: every search, with one scratch for the whole
    /// stream, equals the exhaustive search on every query; the NaN query finds nothing and
    /// the next one is exact again.
    #[test]
    fn streams_of_consecutive_queries_equal_the_oracle(
        d in 1usize..40,
        n in 20usize..500,
        k in 1usize..16,
        step in prop_oneof![Just(1e-3), Just(0.05), Just(0.5)],
        jump_every in prop_oneof![Just(0usize), Just(7), Just(40)],
        grid in any::<bool>(),
        nan_at in 1usize..60,
        seed in any::<u64>(),
    ) {
        let mut r = rng(seed);
        let (mut x, y) = clusters(&mut r, n, d, 5, 0.7);
        let mut q = walk(&mut r, &x, 60, step, jump_every);
        if grid {
            for v in x.data.iter_mut().chain(q.data.iter_mut()) {
                *v = (*v * 2.0).round() / 2.0;
            }
        }
        for knn in all_searches(&x, &y, k.min(n)) {
            let mut s = knn.scratch();
            for (t, row) in q.iter_rows().enumerate() {
                if t == nan_at {
                    let mut bad = row.to_vec();
                    bad[t % d] = f64::NAN;
                    let none = knn.neighbours_into(&bad, &mut s).to_vec();
                    prop_assert!(none.iter().all(|&(dd, i)| dd.is_infinite() && i == u32::MAX));
                    prop_assert!(!knn.predict_into(&bad, &mut s).is_answer());
                }
                let fast = knn.neighbours_into(row, &mut s).to_vec();
                prop_assert_eq!(&fast, &knn.neighbours_exhaustive(row), "query {} of the stream", t);
                prop_assert_eq!(knn.predict_into(row, &mut s), knn.predict_exhaustive(row));
            }
        }
        // The batch (rayon chunks, each worker's scratch carried across its chunks) agrees.
        let knn = Knn::fit(&x, &y, KnnParams { k: k.min(n), ..KnnParams::default() }).unwrap();
        let oracle: Vec<_> = q.iter_rows().map(|row| knn.predict_exhaustive(row)).collect();
        prop_assert_eq!(knn.predict_batch(&q), oracle);
    }
}

#[test]
fn a_same_shaped_scratch_of_another_model_still_gives_exact_answers() {
    // Two training sets of the same shape: a scratch made by one and carried through a
    // stream of the other's queries (its warm-start neighbours then name the other set's
    // points) must not change any answer.
    let mut r = rng(41);
    for d in [3usize, 14, 35] {
        let (xa, ya) = clusters(&mut r, 600, d, 6, 0.7);
        let (xb, yb) = clusters(&mut r, 600, d, 6, 0.7);
        let qa = walk(&mut r, &xa, 50, 0.05, 20);
        let qb = walk(&mut r, &xb, 50, 0.05, 20);
        for (a, b) in all_searches(&xa, &ya, 10)
            .into_iter()
            .zip(all_searches(&xb, &yb, 10))
        {
            let mut s = b.scratch();
            for (ra, rb) in qa.iter_rows().zip(qb.iter_rows()) {
                assert_eq!(
                    b.neighbours_into(rb, &mut s).to_vec(),
                    b.neighbours_exhaustive(rb)
                );
                assert_eq!(
                    a.neighbours_into(ra, &mut s).to_vec(),
                    a.neighbours_exhaustive(ra),
                    "{:?}, d = {d}",
                    a.search_used()
                );
            }
        }
    }
}

#[test]
fn distance_ties_take_the_smaller_index() {
    // Four training points at distance 1 from the query; k = 2 takes indices 0 and 1
    // whatever their classes.
    let x =
        Matrix::from_rows(&[[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0], [9.0, 9.0]]).unwrap();
    let y = [5, 3, 1, 1, 1];
    for knn in all_searches(&x, &y, 2) {
        let mut s = knn.scratch();
        let nb: Vec<u32> = knn
            .neighbours_into(&[0.0, 0.0], &mut s)
            .iter()
            .map(|p| p.1)
            .collect();
        assert_eq!(nb, vec![0, 1]);
        // 1-1 vote between codes 5 and 3 -> the smaller code.
        let p = knn.predict_into(&[0.0, 0.0], &mut s);
        assert_eq!((p.class, p.share), (3, 0.5));
    }
}

#[test]
fn vote_tie_goes_to_smallest_code_and_share_is_votes_over_k() {
    let x = Matrix::from_rows(&[[0.0], [0.1], [0.2], [0.3], [0.4], [0.5], [10.0]]).unwrap();
    let y = [4, 2, 4, 2, 0, 0, 1];
    for knn in all_searches(&x, &y, 6) {
        let mut s = knn.scratch();
        let p = knn.predict_into(&[0.25], &mut s);
        // Votes: 4 -> 2, 2 -> 2, 0 -> 2: smallest code wins.
        assert_eq!((p.class, p.share), (0, 2.0 / 6.0));
    }
    let knn = Knn::fit(
        &x,
        &y,
        KnnParams {
            k: 3,
            ..KnnParams::default()
        },
    )
    .unwrap();
    let p = knn.predict_exhaustive(&[0.0]);
    assert_eq!((p.class, p.share), (4, 2.0 / 3.0));
}

#[test]
fn batch_equals_single_and_serde_round_trips() {
    let mut r = rng(seed());
    let (x, y) = clusters(&mut r, 3000, 4, 6, 1.0);
    let (q, _) = clusters(&mut r, 1000, 4, 6, 1.0);
    let knn = Knn::fit(&x, &y, KnnParams::default()).unwrap();
    assert!(knn.uses_kdtree());
    let batch = knn.predict_batch(&q);
    let mut s = knn.scratch();
    for (i, b) in batch.iter().enumerate() {
        assert_eq!(*b, knn.predict_into(q.row(i), &mut s));
    }
    let back: Knn = serde_json::from_str(&serde_json::to_string(&knn).unwrap()).unwrap();
    assert_eq!(back.predict_batch(&q), batch);
}

#[test]
fn auto_picks_by_dimension() {
    let mut r = rng(7);
    let (x, y) = clusters(&mut r, 500, wristemg_learn::KDTREE_MAX_DIMS, 3, 1.0);
    assert!(
        Knn::fit(&x, &y, KnnParams::default())
            .unwrap()
            .uses_kdtree()
    );
    let (x, y) = clusters(&mut r, 500, wristemg_learn::KDTREE_MAX_DIMS + 1, 3, 1.0);
    assert!(
        !Knn::fit(&x, &y, KnnParams::default())
            .unwrap()
            .uses_kdtree()
    );
}

#[test]
fn fit_rejects_bad_input() {
    let x = Matrix::from_rows(&[[0.0], [1.0], [2.0]]).unwrap();
    assert!(
        Knn::fit(
            &x,
            &[0, 1],
            KnnParams {
                k: 1,
                ..KnnParams::default()
            }
        )
        .is_err()
    );
    assert!(
        Knn::fit(
            &x,
            &[0, 1, 1],
            KnnParams {
                k: 0,
                ..KnnParams::default()
            }
        )
        .is_err()
    );
    let nan = Matrix::from_rows(&[[0.0], [f64::NAN]]).unwrap();
    assert!(
        Knn::fit(
            &nan,
            &[0, 1],
            KnnParams {
                k: 1,
                ..KnnParams::default()
            }
        )
        .is_err()
    );
}

/// Every screen kernel against the exhaustive search where their lanes and head split
/// matter: training sizes around multiples of 8 (padding lanes in the last block), 1 to 3
/// dimensions (a head shorter than four, no tail), exactly 4 (no tail), 5 and 35 (a tail
/// of 1 and of 31, not a multiple of the AVX2 kernel's four accumulators), on a half-unit
/// grid (exact duplicates and distance ties, which must go to the lower index), with a NaN
/// query in the stream (no answer, then exact again).
#[test]
fn each_screen_kernel_equals_the_exhaustive_search_at_the_edges() {
    let mut r = rng(97);
    let mut kernels_seen = std::collections::BTreeSet::new();
    for d in [1usize, 2, 3, 4, 5, 9, 35] {
        for n in [1usize, 7, 8, 9, 15, 16, 17, 63, 65, 200] {
            let (mut x, y) = clusters(&mut r, n, d, 3, 0.8);
            let mut q = walk(&mut r, &x, 25, 0.3, 6);
            for v in x.data.iter_mut().chain(q.data.iter_mut()) {
                *v = (*v * 2.0).round() / 2.0;
            }
            for k in [1usize, 3, 10] {
                let k = k.min(n);
                for knn in screen_kernels(&x, &y, k) {
                    assert_eq!(knn.search_used(), KnnAlgorithm::Screen);
                    kernels_seen.insert(format!("{:?}", knn.screen_kernel()));
                    let mut s = knn.scratch();
                    for (t, row) in q.iter_rows().enumerate() {
                        if t == 11 {
                            let mut bad = row.to_vec();
                            bad[0] = f64::NAN;
                            let none = knn.neighbours_into(&bad, &mut s).to_vec();
                            assert!(
                                none.iter()
                                    .all(|&(dd, i)| dd.is_infinite() && i == u32::MAX)
                            );
                        }
                        assert_eq!(
                            knn.neighbours_into(row, &mut s).to_vec(),
                            knn.neighbours_exhaustive(row),
                            "{:?}, n = {n}, d = {d}, k = {k}, query {t}",
                            knn.screen_kernel()
                        );
                        assert_eq!(knn.predict_into(row, &mut s), knn.predict_exhaustive(row));
                    }
                    // Every training point as a query: distance 0 to itself and to its
                    // duplicates, the ties taken in index order.
                    check_same(&knn, &x);
                }
            }
        }
    }
    // The three portable kernels ran everywhere, and on a CPU with AVX2 and FMA the three
    // AVX2 ones.
    let expected = if ScreenKernel::Avx2Fma.is_available() {
        6
    } else {
        3
    };
    assert_eq!(kernels_seen.len(), expected, "{kernels_seen:?}");
}

#[test]
fn the_default_screen_kernel_is_the_fastest_this_cpu_runs() {
    let mut r = rng(5);
    for d in [DOT_MAX_DIMS, DOT_MAX_DIMS + 1] {
        let (x, y) = clusters(&mut r, 100, d, 3, 1.0);
        let knn = Knn::fit(&x, &y, KnnParams::default()).unwrap();
        assert_eq!(knn.screen_kernel(), Some(ScreenKernel::best_available(d)));
    }
    if ScreenKernel::Avx2Fma.is_available() {
        assert_eq!(ScreenKernel::best_available(14), ScreenKernel::Avx2Dot16);
        assert_eq!(ScreenKernel::best_available(35), ScreenKernel::Avx2FmaI16);
    }
    let (x, y) = clusters(&mut r, 100, 12, 3, 1.0);
    let mut knn = Knn::fit(&x, &y, KnnParams::default()).unwrap();
    assert!(knn.set_screen_kernel(ScreenKernel::Portable));
    assert_eq!(knn.screen_kernel(), Some(ScreenKernel::Portable));
    // A kernel this CPU lacks is refused and the choice stays.
    if !ScreenKernel::Avx2Fma.is_available() {
        assert!(!knn.set_screen_kernel(ScreenKernel::Avx2Fma));
        assert_eq!(knn.screen_kernel(), Some(ScreenKernel::Portable));
    }
    // Not a screen: nothing to set.
    let (x3, y3) = clusters(&mut r, 100, 3, 3, 1.0);
    let mut tree = Knn::fit(&x3, &y3, KnnParams::default()).unwrap();
    assert_eq!(tree.screen_kernel(), None);
    assert!(!tree.set_screen_kernel(ScreenKernel::Portable));
}

/// The 16-bit integer tail where its quantisation step is far larger than the neighbour
/// distances: coordinates near 1000 (one step is 1000 / 4095, about 0.24, for 31 tail
/// dimensions) that differ by hundredths; the same for the dot-product kernels, whose copy
/// holds every coordinate on that one scale. The threshold must carry the quantisation error,
/// or the screen drops true neighbours. Queries past the copy's range (clamped) and a single
/// far outlier in the training set (which coarsens the scale) stay exact too.
#[test]
fn the_integer_tail_stays_exact_when_its_step_dwarfs_the_distances() {
    let mut r = rng(31);
    let (d, n) = (35usize, 300usize);
    let (mut x, y) = clusters(&mut r, n, d, 3, 0.05);
    let mut q = walk(&mut r, &x, 60, 0.02, 10);
    for m in [&mut x, &mut q] {
        for row in m.data.chunks_exact_mut(d) {
            for v in &mut row[4..] {
                *v += 1000.0;
            }
        }
    }
    let fit = |x: &Matrix, kernel: ScreenKernel| {
        let mut knn = Knn::fit(
            x,
            &y,
            KnnParams {
                k: 10,
                algorithm: KnnAlgorithm::Screen,
            },
        )
        .unwrap();
        let set = knn.set_screen_kernel(kernel);
        assert_eq!(set, kernel.is_available());
        knn
    };
    let mut far = q.clone();
    for v in far.data.iter_mut().skip(5).step_by(7) {
        *v *= -40.0;
    }
    let mut wide = x.clone();
    wide.data[d - 1] = 1e6;
    for kernel in [
        ScreenKernel::PortableI16,
        ScreenKernel::Avx2FmaI16,
        ScreenKernel::PortableDot16,
        ScreenKernel::Avx2Dot16,
    ] {
        let knn = fit(&x, kernel);
        check_same(&knn, &q);
        check_same(&knn, &x);
        // Queries far past the training range: clamped on the integer scale, still exact.
        check_same(&knn, &far);
        // One outlier at 1e6 makes the step about 244: still exact.
        let knn = fit(&wide, kernel);
        check_same(&knn, &q);
        check_same(&knn, &wide);
    }
}
