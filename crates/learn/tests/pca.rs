//! PCA against closed forms and hand-computed cases.
// Index loops mirror the matrix formulas being checked.
#![allow(clippy::needless_range_loop)]

mod common;
use common::*;
use nalgebra::{DMatrix, SymmetricEigen};
use wristemg_learn::{Matrix, Pca, RowBlocks, Standardised, Standardiser};

/// Axis points (±a, 0, 0), (0, ±b, 0), (0, 0, ±c), rotated by `rot` (rows = new axes).
fn axis_points(a: f64, b: f64, c: f64, rot: &[[f64; 3]; 3]) -> Matrix {
    let base = [
        [a, 0.0, 0.0],
        [-a, 0.0, 0.0],
        [0.0, b, 0.0],
        [0.0, -b, 0.0],
        [0.0, 0.0, c],
        [0.0, 0.0, -c],
    ];
    let rows: Vec<[f64; 3]> = base
        .iter()
        .map(|p| {
            let mut q = [0.0; 3];
            for (i, qi) in q.iter_mut().enumerate() {
                // x' = sum_k p_k * axis_k (axis_k = rot[k]) + an offset.
                *qi = (0..3).map(|k| p[k] * rot[k][i]).sum::<f64>() + 10.0 * (i as f64 + 1.0);
            }
            q
        })
        .collect();
    Matrix::from_rows(&rows).unwrap()
}

fn rotation() -> [[f64; 3]; 3] {
    // Orthonormal rows: a rotation about z by 30 degrees, then about x by 45 degrees.
    let (c3, s3) = (30f64.to_radians().cos(), 30f64.to_radians().sin());
    let (c4, s4) = (45f64.to_radians().cos(), 45f64.to_radians().sin());
    let rz = [[c3, -s3, 0.0], [s3, c3, 0.0], [0.0, 0.0, 1.0]];
    let rx = [[1.0, 0.0, 0.0], [0.0, c4, -s4], [0.0, s4, c4]];
    let mut r = [[0.0; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            r[i][j] = (0..3).map(|k| rx[i][k] * rz[k][j]).sum();
        }
    }
    r
}

#[test]
fn hand_computed_variances_and_retained_counts() {
    // Variances along the axes (n - 1 = 5): 2a²/5 = 6, 2b²/5 = 3, 2c²/5 = 1 -> ratios
    // 0.6, 0.3, 0.1. Cumulative 0.6, 0.9, 1.0.
    let rot = rotation();
    let x = axis_points(15f64.sqrt(), 7.5f64.sqrt(), 2.5f64.sqrt(), &rot);
    let p = Pca::fit(&x, 0.95).unwrap();
    assert_eq!(p.n_components(), 3);
    let want = [6.0, 3.0, 1.0];
    for (k, w) in want.iter().enumerate() {
        assert!(
            isclose(p.explained_variance()[k], *w, 1e-12, 1e-12),
            "{:?}",
            p.explained_variance()
        );
        assert!(isclose(
            p.explained_variance_ratio()[k],
            w / 10.0,
            1e-12,
            1e-12
        ));
        // Component k is the rotated axis k, up to sign.
        let dot: f64 = (0..3)
            .map(|i| p.components().data[i * 3 + k] * rot[k][i])
            .sum();
        assert!(
            isclose(dot.abs(), 1.0, 1e-10, 0.0),
            "component {k}: |dot| = {}",
            dot.abs()
        );
    }
    assert_eq!(Pca::fit(&x, 0.85).unwrap().n_components(), 2);
    assert_eq!(Pca::fit(&x, 0.5).unwrap().n_components(), 1);
    assert_eq!(Pca::fit(&x, 1.0).unwrap().n_components(), 3);
    assert!(isclose(p.mean()[0], 10.0, 1e-12, 1e-12));
}

#[test]
fn two_d_matches_closed_form_eigenvalues() {
    let mut r = rng(seed());
    for _ in 0..20 {
        let n = 50;
        let mut rows = Vec::new();
        for _ in 0..n {
            let u = normal(&mut r);
            let v = normal(&mut r);
            rows.push([2.0 * u + 0.3, 0.7 * u + 0.5 * v - 1.0]);
        }
        let x = Matrix::from_rows(&rows).unwrap();
        let mx = rows.iter().map(|p| p[0]).sum::<f64>() / n as f64;
        let my = rows.iter().map(|p| p[1]).sum::<f64>() / n as f64;
        let (mut a, mut b, mut c) = (0.0, 0.0, 0.0);
        for p in &rows {
            a += (p[0] - mx) * (p[0] - mx);
            b += (p[0] - mx) * (p[1] - my);
            c += (p[1] - my) * (p[1] - my);
        }
        let (a, b, c) = (a / (n - 1) as f64, b / (n - 1) as f64, c / (n - 1) as f64);
        let disc = (((a - c) / 2.0).powi(2) + b * b).sqrt();
        let (l1, l2) = ((a + c) / 2.0 + disc, (a + c) / 2.0 - disc);
        let p = Pca::fit(&x, 1.0).unwrap();
        assert!(isclose(p.explained_variance()[0], l1, 1e-10, 1e-12));
        assert!(isclose(p.explained_variance()[1], l2, 1e-10, 1e-12));
        // The first component solves (C - l1 I) v = 0.
        let (v0, v1) = (p.components().data[0], p.components().data[2]);
        assert!((a - l1) * v0 + b * v1 < 1e-9 && ((a - l1) * v0 + b * v1) > -1e-9);
        // Largest loading positive.
        assert!(if v0.abs() >= v1.abs() {
            v0 > 0.0
        } else {
            v1 > 0.0
        });
    }
}

#[test]
fn matches_direct_eigen_decomposition_and_reconstructs() {
    let mut r = rng(seed() + 1);
    let (n, d) = (200, 6);
    let mut x = Matrix::zeros(n, d);
    for i in 0..n {
        let f = [normal(&mut r), normal(&mut r), normal(&mut r)];
        for j in 0..d {
            x.data[i * d + j] = f[j % 3] * (j as f64 + 1.0) + 0.1 * normal(&mut r);
        }
    }
    Standardiser::fit(&x).unwrap().transform(&mut x);
    // Direct: nalgebra on the centred data matrix, Xᵀ X / (n - 1).
    let xm = DMatrix::from_row_slice(n, d, &x.data);
    let mean = xm.row_mean();
    let xc = DMatrix::from_fn(n, d, |i, j| xm[(i, j)] - mean[j]);
    let cov = xc.transpose() * &xc / (n as f64 - 1.0);
    let mut direct: Vec<f64> = SymmetricEigen::new(cov)
        .eigenvalues
        .iter()
        .copied()
        .collect();
    direct.sort_by(|a, b| b.total_cmp(a));
    let p = Pca::fit(&x, 1.0).unwrap();
    assert_eq!(p.n_components(), d);
    for k in 0..d {
        assert!(isclose(
            p.explained_variance()[k],
            direct[k].max(0.0),
            1e-9,
            1e-12
        ));
    }
    // Orthonormal components.
    let c = p.components();
    for a in 0..d {
        for b in 0..d {
            let dot: f64 = (0..d).map(|i| c.data[i * d + a] * c.data[i * d + b]).sum();
            assert!(isclose(dot, if a == b { 1.0 } else { 0.0 }, 0.0, 1e-10));
        }
    }
    // Full reconstruction: x = mean + z Cᵀ.
    let z = p.transform(&x);
    for i in 0..n {
        for j in 0..d {
            let rec: f64 = p.mean()[j]
                + (0..d)
                    .map(|k| z.data[i * d + k] * c.data[j * d + k])
                    .sum::<f64>();
            assert!(isclose(rec, x.data[i * d + j], 1e-9, 1e-9));
        }
    }
    // Projections are uncorrelated with variance = eigenvalue.
    let zm = DMatrix::from_row_slice(n, d, &z.data);
    let zc = zm.transpose() * &zm / (n as f64 - 1.0);
    for a in 0..d {
        for b in 0..d {
            let want = if a == b {
                p.explained_variance()[a]
            } else {
                0.0
            };
            assert!(isclose(zc[(a, b)], want, 1e-8, 1e-9));
        }
    }
    // Three latent factors: 95 % is reached with 3 components.
    assert_eq!(Pca::fit(&x, 0.95).unwrap().n_components(), 3);
    // Row path = batch path.
    let p3 = Pca::fit(&x, 0.95).unwrap();
    let zb = p3.transform(&x);
    let mut out = vec![0.0; 3];
    p3.transform_row_into(x.row(7), &mut out);
    assert_eq!(out, zb.row(7));
}

#[test]
fn serde_round_trip_and_errors() {
    let x = axis_points(1.0, 2.0, 3.0, &rotation());
    let p = Pca::fit(&x, 0.9).unwrap();
    let back: Pca = serde_json::from_str(&serde_json::to_string(&p).unwrap()).unwrap();
    assert_eq!(back, p);
    let bad = Matrix::new(2, 1, vec![1.0, f64::INFINITY]).unwrap();
    assert!(Pca::fit(&bad, 0.9).is_err());
    assert!(Pca::fit(&x, 1.5).is_err());
}

#[test]
fn standardiser_population_std_and_constant_column() {
    let mut x = Matrix::from_rows(&[[1.0, 7.0, 0.0], [2.0, 7.0, 4.0], [3.0, 7.0, 8.0]]).unwrap();
    let s = Standardiser::fit(&x).unwrap();
    assert!(isclose(s.scale()[0], (2.0f64 / 3.0).sqrt(), 1e-15, 0.0));
    assert_eq!(s.scale()[1], 1.0);
    s.transform(&mut x);
    assert_eq!(x.column(1), vec![0.0, 0.0, 0.0]);
    let col2 = x.column(2);
    let var: f64 = col2.iter().map(|v| v * v).sum::<f64>() / 3.0;
    assert!(isclose(var, 1.0, 1e-12, 0.0));
    let back: Standardiser = serde_json::from_str(&serde_json::to_string(&s).unwrap()).unwrap();
    assert_eq!(back, s);
}

#[test]
fn a_projection_in_the_inputs_own_buffer_equals_the_copying_one_bit_for_bit() {
    // More rows than one chunk of the in-place projection (4096), a partial last chunk,
    // correlated columns so that several components are kept; and a single-row input.
    let mut r = rng(41);
    for (n, d) in [(9000usize, 37usize), (4096, 12), (5, 3)] {
        let data: Vec<f64> = (0..n)
            .flat_map(|_| {
                let z: Vec<f64> = (0..3).map(|_| normal(&mut r)).collect();
                (0..d)
                    .map(|j| z[j % 3] * (1.0 + j as f64) + 0.1 * normal(&mut r))
                    .collect::<Vec<_>>()
            })
            .collect();
        let x = Matrix::new(n, d, data).unwrap();
        let p = Pca::fit(&x, 0.99).unwrap();
        // Fewer scores than columns where there are more columns than factors.
        assert!(p.n_components() >= 2, "n {n} d {d}");
        assert!(d == 3 || p.n_components() < d, "n {n} d {d}");
        let want = p.transform(&x);
        let got = p.transform_owned(x.clone(), || "x".into()).unwrap();
        assert_eq!((got.rows, got.cols), (n, p.n_components()));
        let bits = |m: &Matrix| m.data.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&got), bits(&want), "n {n} d {d}");
        let one = Matrix::new(1, d, x.data[..d].to_vec()).unwrap();
        assert_eq!(
            bits(&p.transform_owned(one.clone(), || "one".into()).unwrap()),
            bits(&p.transform(&one))
        );
    }
    let p = Pca::fit(&Matrix::from_rows(&[[0.0, 1.0], [1.0, 0.0]]).unwrap(), 1.0).unwrap();
    assert!(
        p.transform_owned(Matrix::zeros(2, 3), || "wide".into())
            .is_err()
    );
    // Large enough to be cut down in place (more than `SHRINK_IN_PLACE` freed): 130 000 rows
    // of 37 columns projected on the components of a fit on their first 2000.
    let (n, d) = (130_000usize, 37usize);
    let data: Vec<f64> = (0..n * d)
        .map(|i| ((i % d) as f64 + 1.0) * (((i / d) as f64) * 0.37).sin() + 1e-3 * (i % 7) as f64)
        .collect();
    let x = Matrix::new(n, d, data).unwrap();
    let head = Matrix::new(2000, d, x.data[..2000 * d].to_vec()).unwrap();
    let p = Pca::fit(&head, 0.9).unwrap();
    let k = p.n_components();
    assert!(n * (d - k) * 8 >= wristemg_learn::SHRINK_IN_PLACE, "k {k}");
    let want = p.transform(&x);
    let got = p.transform_owned(x, || "big".into()).unwrap();
    let bits = |m: &Matrix| m.data.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
    assert_eq!(bits(&got), bits(&want));
    assert_eq!(
        got.data.capacity(),
        n * k,
        "the buffer is cut to the scores"
    );
}

/// The rows of a matrix handed out `step` at a time, each block copied into the source's
/// own buffer (as a study's feature cache hands them out).
struct Chunked<'a> {
    x: &'a Matrix,
    step: usize,
    buf: Vec<f64>,
}

impl RowBlocks for Chunked<'_> {
    fn rows(&self) -> usize {
        self.x.rows
    }

    fn cols(&self) -> usize {
        self.x.cols
    }

    fn block(&mut self, start: usize) -> &[f64] {
        let n = self.step.min(self.x.rows - start);
        self.buf.clear();
        self.buf
            .extend_from_slice(&self.x.data[start * self.x.cols..(start + n) * self.x.cols]);
        &self.buf
    }
}

fn chunked(x: &Matrix, step: usize) -> Chunked<'_> {
    Chunked {
        x,
        step,
        buf: Vec::new(),
    }
}

#[test]
fn fits_on_row_blocks_equal_the_matrix_fits_bit_for_bit() {
    // Blocks of one row, of sizes that straddle the scatter's 512-row blocks and the
    // standardised source's 256, and of the whole matrix; offsets far from zero so that
    // the standardiser's two passes matter.
    let mut r = rng(43);
    let bits = |m: &Matrix| m.data.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
    for (n, d) in [(3000usize, 37usize), (1100, 12), (5, 3), (2, 1)] {
        let data: Vec<f64> = (0..n)
            .flat_map(|_| {
                let z: Vec<f64> = (0..3).map(|_| normal(&mut r)).collect();
                (0..d)
                    .map(|j| 1e3 * j as f64 + z[j % 3] * (1.0 + j as f64) + 0.1 * normal(&mut r))
                    .collect::<Vec<_>>()
            })
            .collect();
        let x = Matrix::new(n, d, data).unwrap();
        let st = Standardiser::fit(&x).unwrap();
        let mut z = x.clone();
        st.transform(&mut z);
        let p = Pca::fit(&z, 0.95).unwrap();
        let scores = p.transform(&z);
        for step in [1, 7, 255, 256, 257, 511, 512, 513, n] {
            let what = format!("n {n} d {d} step {step}");
            let mut src = chunked(&x, step);
            let st_b = Standardiser::fit_blocks(&mut src).unwrap();
            assert_eq!(format!("{st_b:?}"), format!("{st:?}"), "{what}");
            let mut zs = Standardised::new(&mut src, &st_b).unwrap();
            let p_b = Pca::fit_blocks(&mut zs, 0.95).unwrap();
            assert_eq!(format!("{p_b:?}"), format!("{p:?}"), "{what}");
            let s_b = p_b.transform_blocks(&mut zs, || "scores".into()).unwrap();
            assert_eq!((s_b.rows, s_b.cols), (n, p.n_components()), "{what}");
            assert_eq!(bits(&s_b), bits(&scores), "{what}");
        }
    }
}

#[test]
fn row_blocks_report_bad_input_as_the_matrix_fits_do() {
    // A NaN in a later block: the same error, naming the same row and column.
    let mut x = Matrix::new(
        1000,
        4,
        (0..4000).map(|i| ((i * 37) % 101) as f64).collect(),
    )
    .unwrap();
    x.data[701 * 4 + 2] = f64::NAN;
    let want = Standardiser::fit(&x).unwrap_err().to_string();
    assert!(want.contains("701"), "{want}");
    let got = Standardiser::fit_blocks(&mut chunked(&x, 64)).unwrap_err();
    assert_eq!(got.to_string(), want);
    let want = Pca::fit(&x, 0.9).unwrap_err().to_string();
    let got = Pca::fit_blocks(&mut chunked(&x, 64), 0.9).unwrap_err();
    assert_eq!(got.to_string(), want);
    // Too few rows and a standardiser of another width.
    let one = Matrix::zeros(1, 4);
    assert!(Pca::fit_blocks(&mut chunked(&one, 1), 0.9).is_err());
    assert!(Standardiser::fit_blocks(&mut chunked(&Matrix::zeros(0, 4), 1)).is_err());
    let st3 = Standardiser::fit(&Matrix::zeros(2, 3)).unwrap();
    assert!(Standardised::new(&mut chunked(&x, 8), &st3).is_err());
    // A source that hands out nothing before its end is an error, not a loop.
    let p = Pca::fit(&Matrix::from_rows(&[[0.0, 1.0], [1.0, 0.0]]).unwrap(), 1.0).unwrap();
    let two = Matrix::zeros(5, 2);
    let err = p.transform_blocks(&mut chunked(&two, 0), || "x".into());
    assert!(err.is_err());
    assert!(Standardiser::fit_blocks(&mut chunked(&two, 0)).is_err());
    // A projection of the wrong width.
    assert!(
        p.transform_blocks(&mut chunked(&x, 8), || "x".into())
            .is_err()
    );
}
