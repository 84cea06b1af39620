//! Butterworth low-pass design as second-order sections.
//!
//! The steps follow `scipy.signal.butter(N, fc, fs=fs, output='sos')` so that the coefficients
//! agree with scipy to rounding: analogue prototype poles on the unit circle, frequency
//! pre-warping `wo = 2 fs' tan(pi Wn / fs')` with scipy's normalised `fs' = 2` and
//! `Wn = 2 fc / fs`, scaling to `wo`, the bilinear transform (all zeros land on `z = -1`),
//! and scipy's `zpk2sos` pairing ("nearest"): the pole closest to the unit circle goes into the
//! last section, the overall gain into the first section's numerator.

use crate::{DspError, Sos};

#[derive(Debug, Clone, Copy, PartialEq)]
struct C {
    re: f64,
    im: f64,
}

impl C {
    fn new(re: f64, im: f64) -> Self {
        Self { re, im }
    }
    fn add(self, o: C) -> C {
        C::new(self.re + o.re, self.im + o.im)
    }
    fn sub(self, o: C) -> C {
        C::new(self.re - o.re, self.im - o.im)
    }
    fn mul(self, o: C) -> C {
        C::new(
            self.re * o.re - self.im * o.im,
            self.re * o.im + self.im * o.re,
        )
    }
    fn div(self, o: C) -> C {
        let d = o.re * o.re + o.im * o.im;
        C::new(
            (self.re * o.re + self.im * o.im) / d,
            (self.im * o.re - self.re * o.im) / d,
        )
    }
    fn scale(self, s: f64) -> C {
        C::new(self.re * s, self.im * s)
    }
    fn abs(self) -> f64 {
        self.re.hypot(self.im)
    }
    fn is_real(self) -> bool {
        self.im == 0.0
    }
}

/// Designs an order-`order` Butterworth low-pass at `cutoff_hz` for sampling rate `fs_hz`,
/// returned as `ceil(order / 2)` second-order sections (scipy's layout and ordering).
///
/// Errors: `order == 0` (or above 64, beyond any sensible EMG use), a non-finite or
/// non-positive `fs_hz`, a cut-off not strictly inside `(0, fs_hz / 2)`.
/// ```
/// use wristemg_dsp::butterworth_lowpass;
/// let sos = butterworth_lowpass(4, 5.0, 100.0).unwrap();
/// assert_eq!(sos.len(), 2);
/// assert!((sos.gain_db(5.0, 100.0) + 3.0103).abs() < 1e-3);
/// assert!(butterworth_lowpass(4, 50.0, 100.0).is_err()); // at Nyquist
/// ```
pub fn butterworth_lowpass(order: usize, cutoff_hz: f64, fs_hz: f64) -> Result<Sos, DspError> {
    if order == 0 || order > 64 {
        return Err(DspError::InvalidParameter {
            name: "order",
            value: order.to_string(),
            expected: "an order in 1..=64",
        });
    }
    if !(fs_hz.is_finite() && fs_hz > 0.0) {
        return Err(DspError::InvalidParameter {
            name: "fs_hz",
            value: fs_hz.to_string(),
            expected: "a positive finite sampling rate",
        });
    }
    if !(cutoff_hz.is_finite() && cutoff_hz > 0.0 && cutoff_hz < fs_hz / 2.0) {
        return Err(DspError::CutoffOutOfRange { cutoff_hz, fs_hz });
    }
    let n = order as i64;
    // Analogue prototype (scipy buttap): p = -exp(j pi m / (2N)), m = -N+1, -N+3, ..., N-1.
    let proto: Vec<C> = (0..n)
        .map(|i| {
            let m = (-n + 1 + 2 * i) as f64;
            let th = std::f64::consts::PI * m / (2.0 * n as f64);
            C::new(-th.cos(), -th.sin())
        })
        .collect();
    // Pre-warp in scipy's normalised frequency (fs' = 2, Wn = 2 fc / fs).
    let fsn = 2.0;
    let wn = 2.0 * cutoff_hz / fs_hz;
    let wo = 2.0 * fsn * (std::f64::consts::PI * wn / fsn).tan();
    // lp2lp: scale poles by wo, gain by wo^N (no finite zeros).
    let p_s: Vec<C> = proto.iter().map(|p| p.scale(wo)).collect();
    let k_s = wo.powi(order as i32);
    // Bilinear transform with fs2 = 2 fs'.
    let fs2 = C::new(2.0 * fsn, 0.0);
    let mut p_z: Vec<C> = p_s.iter().map(|&p| fs2.add(p).div(fs2.sub(p))).collect();
    let den = p_s
        .iter()
        .fold(C::new(1.0, 0.0), |acc, &p| acc.mul(fs2.sub(p)));
    let k_z = k_s * C::new(1.0, 0.0).div(den).re;
    let mut z_z: Vec<C> = vec![C::new(-1.0, 0.0); order];
    // Snap numerically-real poles to the real axis, as scipy's _cplxreal does with a tolerance.
    for p in p_z.iter_mut() {
        if p.im.abs() <= 100.0 * f64::EPSILON * p.abs() {
            p.im = 0.0;
        }
    }
    if order % 2 == 1 {
        // scipy pads an odd filter with a pole and a zero at the origin.
        p_z.push(C::new(0.0, 0.0));
        z_z.push(C::new(0.0, 0.0));
    }
    let rows = zpk2sos(z_z, p_z, k_z);
    Sos::from_rows(&rows)
}

/// Index into `fro` of the element nearest to `to`, restricted to real ones when `real_only`.
fn nearest(fro: &[C], to: C, real_only: bool) -> Option<usize> {
    let mut best: Option<(usize, f64)> = None;
    for (i, z) in fro.iter().enumerate() {
        if real_only && !z.is_real() {
            continue;
        }
        let d = z.sub(to).abs();
        if best.is_none_or(|(_, bd)| d < bd) {
            best = Some((i, d));
        }
    }
    best.map(|(i, _)| i)
}

fn poly2(r1: C, r2: Option<C>) -> [f64; 3] {
    match r2 {
        None => [1.0, -r1.re, 0.0],
        Some(r2) => {
            let s = r1.add(r2);
            let p = r1.mul(r2);
            // `+ 0.0` turns a -0.0 (a root at the origin) into 0.0, as scipy prints it.
            [1.0, -s.re + 0.0, p.re + 0.0]
        }
    }
}

/// scipy's `zpk2sos(..., pairing='nearest')` for an even number of poles and zeros.
fn zpk2sos(z: Vec<C>, p: Vec<C>, k: f64) -> Vec<[f64; 6]> {
    let n_sections = p.len() / 2;
    // Keep one of each conjugate pair (positive imaginary part) and the real values.
    let keep = |v: Vec<C>| -> Vec<C> {
        let mut cplx: Vec<C> = v.iter().copied().filter(|c| c.im > 0.0).collect();
        cplx.sort_by(|a, b| a.re.total_cmp(&b.re));
        let mut real: Vec<C> = v.into_iter().filter(|c| c.is_real()).collect();
        real.sort_by(|a, b| a.re.total_cmp(&b.re));
        cplx.extend(real);
        cplx
    };
    let mut z = keep(z);
    let mut p = keep(p);
    let mut sos = vec![[0.0; 6]; n_sections];
    for row in sos.iter_mut() {
        // The "worst" remaining pole: closest to the unit circle.
        let i1 = (0..p.len())
            .min_by(|&a, &b| {
                (1.0 - p[a].abs())
                    .abs()
                    .total_cmp(&(1.0 - p[b].abs()).abs())
            })
            .expect("a pole remains for every section");
        let p1 = p.remove(i1);
        let n_real_p = p.iter().filter(|c| c.is_real()).count();
        let (zs, ps): (Vec<C>, Vec<C>) = if p1.is_real() && n_real_p == 0 {
            // The last real pole: pair it with the nearest real zero.
            let zi = nearest(&z, p1, true).expect("a real zero remains");
            let z1 = z.remove(zi);
            (vec![z1], vec![p1])
        } else {
            let p2 = if p1.is_real() {
                let j = (0..p.len())
                    .filter(|&j| p[j].is_real())
                    .min_by(|&a, &b| {
                        (p[a].abs() - 1.0)
                            .abs()
                            .total_cmp(&(p[b].abs() - 1.0).abs())
                    })
                    .expect("a real pole remains");
                Some(p.remove(j))
            } else {
                None // its conjugate
            };
            let mut zs = Vec::new();
            if let Some(zi) = nearest(&z, p1, false) {
                let z1 = z.remove(zi);
                zs.push(z1);
                if z1.is_real() {
                    if let Some(zj) = nearest(&z, p1, true) {
                        zs.push(z.remove(zj));
                    }
                }
            }
            match p2 {
                Some(p2) => (zs, vec![p1, p2]),
                None => (zs, vec![p1]),
            }
        };
        let b = match zs.as_slice() {
            [] => [1.0, 0.0, 0.0],
            [z1] if !z1.is_real() => poly2(*z1, Some(C::new(z1.re, -z1.im))),
            [z1] => poly2(*z1, None),
            [z1, z2, ..] => poly2(*z1, Some(*z2)),
        };
        let a = match ps.as_slice() {
            [p1] if !p1.is_real() => poly2(*p1, Some(C::new(p1.re, -p1.im))),
            [p1] => poly2(*p1, None),
            [p1, p2, ..] => poly2(*p1, Some(*p2)),
            [] => [1.0, 0.0, 0.0],
        };
        *row = [b[0], b[1], b[2], a[0], a[1], a[2]];
    }
    // The worst pole was placed first above; scipy puts it last.
    sos.reverse();
    for v in sos[0][..3].iter_mut() {
        *v *= k;
    }
    sos
}
