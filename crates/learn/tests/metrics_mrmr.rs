//! Metrics and mRMR on hand-computed examples.

use wristemg_learn::*;
use wristemg_testkit::isclose;

/// The tolerance of these hand-computed checks: `|a - b| <= 1e-12 (1 + |b|)`.
const TOL: f64 = 1e-12;

#[test]
fn confusion_matrix_by_hand() {
    let t = [0, 0, 0, 1, 1, 2, 2, 2, 2, 5];
    let p = [0, 1, 0, 1, 1, 2, 0, 2, 5, 5];
    let c = ConfusionMatrix::new(&t, &p).unwrap();
    assert_eq!(c.classes, vec![0, 1, 2, 5]);
    #[rustfmt::skip]
    let want = vec![
        2, 1, 0, 0,
        0, 2, 0, 0,
        1, 0, 2, 1,
        0, 0, 0, 1,
    ];
    assert_eq!(c.counts, want);
    let r: Vec<f64> = c.recall().into_iter().map(|v| v.unwrap()).collect();
    assert_eq!(r, vec![2.0 / 3.0, 1.0, 0.5, 1.0]);
    assert!(isclose(
        c.balanced_accuracy(),
        (2.0 / 3.0 + 1.0 + 0.5 + 1.0) / 4.0,
        TOL,
        TOL
    ));
    assert!(isclose(
        balanced_accuracy(&t, &p).unwrap(),
        c.balanced_accuracy(),
        TOL,
        TOL
    ));
    assert_eq!(accuracy(&t, &p).unwrap(), 0.7);
    assert_eq!(c.accuracy(), 0.7);
    assert!(accuracy(&t, &p[..3]).is_err());
    assert!(accuracy(&[], &[]).is_err());
}

#[test]
fn regression_metrics_by_hand() {
    let t = [1.0, 2.0, 3.0, 4.0];
    let p = [1.5, 2.0, 2.0, 5.0];
    // Squared errors 0.25, 0, 1, 1 -> mean 0.5625.
    assert!(isclose(rmse(&t, &p).unwrap(), 0.5625f64.sqrt(), TOL, TOL));
    // SS_tot = 5, SS_res = 2.25.
    assert!(isclose(r2(&t, &p).unwrap(), 1.0 - 2.25 / 5.0, TOL, TOL));
    // Threshold 1 + 0.05 * 3 = 1.15 drops the 1.0: errors 0 %, 33.3 %, 25 % -> 25 %.
    assert!(isclose(
        mdape(&t, &p, MdapeThreshold::default()).unwrap(),
        25.0,
        TOL,
        TOL
    ));
    // Absolute threshold 0 keeps all: 50, 0, 33.3, 25 -> median (25 + 33.3) / 2.
    let m = mdape(&t, &p, MdapeThreshold::Absolute(0.0)).unwrap();
    assert!(isclose(m, (25.0 + 100.0 / 3.0) / 2.0, TOL, TOL));
    assert!(mdape(&t, &p, MdapeThreshold::Absolute(10.0)).is_err());
}

#[test]
fn mutual_information_by_hand() {
    // Joint of (a, b): (0,0) x2, (0,1) x1, (1,1) x1 over n = 4.
    // p(a) = 3/4, 1/4; p(b) = 1/2, 1/2.
    // I = 2/4 ln((2/4)/(3/4 * 1/2)) + 1/4 ln((1/4)/(3/4 * 1/2)) + 1/4 ln((1/4)/(1/4 * 1/2))
    let a = [0, 0, 0, 1];
    let b = [0, 0, 1, 1];
    let want = 0.5 * (4.0f64 / 3.0).ln() + 0.25 * (2.0f64 / 3.0).ln() + 0.25 * 2f64.ln();
    assert!(isclose(mutual_information(&a, &b), want, TOL, TOL));
    assert!(isclose(mutual_information(&b, &a), want, TOL, TOL));
}

#[test]
fn equal_frequency_bins_follow_numpy_edges() {
    // x = 0..8, 4 bins: edges quantile(0.25, 0.5, 0.75) = 1.75, 3.5, 5.25.
    let x: Vec<f64> = (0..8).map(|v| v as f64).collect();
    assert_eq!(equal_frequency_bins(&x, 4), vec![0, 0, 1, 1, 2, 2, 3, 3]);
    // A value equal to an edge goes up: x = 0..5, 2 bins, edge = 2.0 exactly.
    assert_eq!(
        equal_frequency_bins(&[0.0, 1.0, 2.0, 3.0, 4.0], 2),
        vec![0, 0, 1, 1, 1]
    );
    // Heavy ties: every inner edge is 1.0, so the tied values and the 2.0 all land in the
    // top code (NumPy's digitize does the same); the other codes stay empty.
    let t = [1.0, 1.0, 1.0, 1.0, 1.0, 2.0];
    assert_eq!(equal_frequency_bins(&t, 4), vec![3; 6]);
    let t = [1.0, 1.0, 1.0, 2.0, 2.0, 2.0];
    assert_eq!(equal_frequency_bins(&t, 2), vec![0, 0, 0, 1, 1, 1]);
}

#[test]
fn mrmr_tiny_example_by_hand() {
    // y = [0, 0, 1, 1]. Two bins per channel (edge = the median by linear interpolation).
    // ch0 = [0, 1, 2, 3] -> codes [0, 0, 1, 1] = y: I = ln 2.
    // ch1 = [0, 1, 2, 3] copy of ch0: relevance ln 2, redundancy with ch0 ln 2.
    // ch2 = [0, 1, 0, 1]: codes [0, 1, 0, 1], independent of y: relevance 0, redundancy 0.
    // First pick: ch0 (tie with ch1, lower index). Then MID: ch1 = ln2 - ln2 = 0,
    // ch2 = 0 - 0 = 0 -> tie, ch1 wins (lower index); then ch2: 0 - mean(0, 0) = 0.
    let x = Matrix::from_rows(&[
        [0.0, 0.0, 0.0],
        [1.0, 1.0, 1.0],
        [2.0, 2.0, 0.0],
        [3.0, 3.0, 1.0],
    ])
    .unwrap();
    let y = [0, 0, 1, 1];
    let p = MrmrParams {
        bins: 2,
        criterion: MrmrCriterion::Mid,
    };
    let r = mrmr(&x, MrmrTarget::Classes(&y), &p).unwrap();
    let ln2 = 2f64.ln();
    assert!(isclose(r.relevance[0], ln2, TOL, TOL) && isclose(r.relevance[1], ln2, TOL, TOL));
    assert!(r.relevance[2].abs() < 1e-15);
    assert_eq!(r.order, vec![0, 1, 2]);
    assert!(isclose(r.scores[0], 1.0, TOL, TOL));
    assert!(r.scores[1].abs() < 1e-12 && r.scores[2].abs() < 1e-12);

    // MIQ with a target that ch2 also carries: y2 = [0, 1, 2, 3] (4 classes).
    // Relevance: ch0 = ch1 = ln 2, ch2 = ln 2. First: ch0. Redundancy with ch0:
    // ch1 ln 2 -> MIQ 1; ch2 0 -> floor -> huge: ch2 picked second. Then ch1: relevance
    // ln 2 / mean(ln 2, 0) = 2.
    let y2 = [0, 1, 2, 3];
    let p = MrmrParams {
        bins: 2,
        criterion: MrmrCriterion::Miq,
    };
    let r = mrmr(&x, MrmrTarget::Classes(&y2), &p).unwrap();
    assert_eq!(r.order, vec![0, 2, 1]);
    assert!(isclose(r.criterion_values[0], ln2, TOL, TOL));
    assert!(isclose(r.criterion_values[1], 2.0, TOL, TOL));
    assert!(isclose(
        r.criterion_values[2],
        ln2 / MIQ_REDUNDANCY_FLOOR,
        TOL,
        TOL
    ));
    assert!(isclose(r.scores.iter().sum::<f64>(), 1.0, TOL, TOL));

    // A continuous target is discretised like a channel: y = ch0 gives relevance ln 2.
    let yc = [0.0, 1.0, 2.0, 3.0];
    let r = mrmr(&x, MrmrTarget::Continuous(&yc), &p).unwrap();
    assert!(isclose(r.relevance[0], ln2, TOL, TOL));
    assert!(mrmr(&x, MrmrTarget::Classes(&y[..3]), &p).is_err());
    assert!(mrmr(&x, MrmrTarget::Classes(&y), &MrmrParams { bins: 1, ..p }).is_err());
}

#[test]
fn mrmr_on_columns_equals_mrmr_on_the_matrix_and_names_the_first_bad_value_in_row_order() {
    // Four channels of 500 rows, two of them informative about a three-class target, and a
    // continuous target.
    let (n, d) = (500usize, 4usize);
    let y: Vec<u8> = (0..n).map(|i| (i % 3) as u8).collect();
    let force: Vec<f64> = (0..n).map(|i| (i as f64 * 0.37).sin()).collect();
    let data: Vec<f64> = (0..n)
        .flat_map(|i| {
            let c = (i % 3) as f64;
            let noise = ((i * 7919) % 101) as f64 / 101.0;
            [
                c + 0.3 * noise,
                noise,
                2.0 * c - noise,
                force[i] + 0.1 * noise,
            ]
        })
        .collect();
    let x = Matrix::new(n, d, data).unwrap();
    let by_columns = |x: &Matrix, target: MrmrTarget<'_>, bins: usize| {
        mrmr_columns(
            x.rows,
            x.cols,
            &mut |j, out: &mut [f64]| out.copy_from_slice(&x.column(j)),
            target,
            &MrmrParams {
                bins,
                ..MrmrParams::default()
            },
        )
    };
    for bins in [2, 8, 32, 1024] {
        let params = MrmrParams {
            bins,
            ..MrmrParams::default()
        };
        for (a, b) in [
            (
                mrmr(&x, MrmrTarget::Classes(&y), &params).unwrap(),
                by_columns(&x, MrmrTarget::Classes(&y), bins).unwrap(),
            ),
            (
                mrmr(&x, MrmrTarget::Continuous(&force), &params).unwrap(),
                by_columns(&x, MrmrTarget::Continuous(&force), bins).unwrap(),
            ),
        ] {
            assert_eq!(a.order, b.order, "bins {bins}");
            assert_eq!(format!("{a:?}"), format!("{b:?}"), "bins {bins}");
        }
    }
    let r = mrmr(&x, MrmrTarget::Classes(&y), &MrmrParams::default()).unwrap();
    assert!(r.order[0] == 0 || r.order[0] == 2, "{:?}", r.order);
    // Non-finite values at (row 9, channel 1), (row 3, channel 3) and (row 3, channel 2):
    // the first in row order is (3, 2), though channel 1 is read first.
    let mut bad = x.clone();
    bad.data[9 * d + 1] = f64::NAN;
    bad.data[3 * d + 3] = f64::INFINITY;
    bad.data[3 * d + 2] = f64::NAN;
    let want = bad.check_finite("mrmr channels").unwrap_err().to_string();
    let got = by_columns(&bad, MrmrTarget::Classes(&y), 32)
        .unwrap_err()
        .to_string();
    assert_eq!(got, want);
    assert!(got.contains('3') && got.contains('2'), "{got}");
    // Before the target's length: the matrix form's order of checks.
    let short = by_columns(&bad, MrmrTarget::Classes(&y[..10]), 32).unwrap_err();
    assert_eq!(short.to_string(), want);
    assert!(by_columns(&x, MrmrTarget::Classes(&y[..10]), 32).is_err());
    assert!(by_columns(&Matrix::zeros(0, 2), MrmrTarget::Classes(&[]), 32).is_err());
    // Codes are kept in 16 bits: more bins than that are refused, not wrapped.
    let e = by_columns(&x, MrmrTarget::Classes(&y), 70_000).unwrap_err();
    assert!(e.to_string().contains("65536"), "{e}");
    assert!(by_columns(&x, MrmrTarget::Classes(&y), 1).is_err());
}
