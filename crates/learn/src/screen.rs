//! A single-precision screen over the whole training set, for exact KNN in 10-40 dimensions.
//!
//! # Why
//! In the dimensions the paper's PCA leaves (14 for three channels, 34 for eight on the
//! pilot data), neither the kd-tree nor the scan pruned by the first coordinate prunes much:
//! queries from a dynamic recording sit far from the static training clusters, so the k-th
//! neighbour distance is large and a third of the points stay inside it. On P1's 3144
//! training points the kd-tree took 26 us per query in 14 dimensions and 40 us in 34 (this
//! machine, release). Every point is visited anyway, so the job is to visit them cheaply.
//!
//! # How
//! The training set is copied to `f32` in blocks of eight points, laid out dimension-major
//! inside a block, so one 8-lane vector operation advances eight distances by one dimension:
//! [`wide::f32x8`] in the portable kernel (two SSE halves on baseline x86-64, NEON on a
//! Raspberry Pi 4's aarch64), or one 256-bit AVX register with fused multiply-adds in the
//! x86-64 kernel chosen at run time when the CPU has AVX2 and FMA ([`ScreenKernel`]). The
//! release build targets baseline x86-64, so the compiler cannot use AVX itself; the one
//! `unsafe` call into the `#[target_feature]` loop follows the CPU test
//! (`Screen::blocks_avx2_fma_checked`). Hand-written intrinsics rather than a
//! multiversioning crate: the loop is short, and the kernel must be a separate, testable
//! choice (every kernel runs against the exhaustive search in the tests). The defaults
//! above [`DOT_MAX_DIMS`] dimensions ([`ScreenKernel::Avx2FmaI16`] on x86-64 with AVX2 and
//! FMA, [`ScreenKernel::PortableI16`] elsewhere, the Raspberry Pi 4 among them) keep the coordinates past the head as 16-bit
//! integers on one scale and sum their squared differences exactly (`vpmaddwd`, two
//! dimensions per instruction; NEON's widening multiply-accumulate on aarch64): half the
//! bytes of the `f32` copy, which the 8-channel search is waiting on once the training set
//! is past the core's L2 cache. The first
//! [`HEAD_DIMS`] dimensions (the PCA's largest) are summed first; with the norm of each point's
//! remaining coordinates they give a lower bound, and a block whose eight bounds all exceed
//! the threshold is skipped. Every point that passes the screen gets its exact `f64`
//! distance (the same [`crate::neighbours::dist2`] as every other path) and is offered to the k best.
//! On the same data this took 7-10 us (14 dimensions) and 13-16 us (34), exact on every query.
//!
//! In up to [`DOT_MAX_DIMS`] dimensions the default on x86-64 is another loop
//! ([`ScreenKernel::Avx2Dot16`]): every coordinate as a 16-bit integer on one scale, and
//! each block's eight squared distances whole, from integer dot products, against an
//! integer threshold ([`Int16Whole`]). No head bound: with few dimensions the whole sum
//! costs little more than the head's, and the branch on it goes the same way for nearly
//! every block (about 2.6 % of the blocks passed on P1's 3-channel model, where a fifth
//! passed the head bound), so it is hardly ever mispredicted.
//!
//! # Why the result is exact
//! The screen only decides which points get an exact distance. The threshold `T` is the
//! current k-th exact distance `L` widened by a bound on the single-precision error, so no
//! point whose exact distance is `<= L` can fail it (`u = 2^-24`, `d` dimensions):
//! - rounding `x` and `q` to `f32` and subtracting moves each coordinate difference by at
//!   most `3u (|x_j| + |q_j|)`; by the triangle inequality the `f32` difference vector is
//!   within `E = 3u (|x| + |q|)` of the true one, so its norm is at most `sqrt(D) + E`;
//! - squaring and summing `d` non-negative terms in `f32` (any order, any number of
//!   accumulators) multiplies by at most `1 + (d + 1) u / (1 - (d + 1) u)`: summing `d` terms
//!   takes `d - 1` additions whatever the tree (an addition to an accumulator still at zero
//!   is exact), so each term meets at most one rounding of its square and `d - 1` of sums,
//!   each a factor of at most `1 + u` on non-negative values. A fused multiply-add
//!   `fma(s, s, acc)` (the AVX2 kernel) rounds once where `acc + s * s` rounds twice, so
//!   with it each term meets at most `d` roundings too, never more: the same bound holds;
//! - the tail-norm bound `(|x_tail| - |q_tail|)^2` never exceeds the tail's squared distance
//!   (reverse triangle inequality); its `f32` rounding is absorbed by shrinking `| |x_tail| -
//!   |q_tail| |` by the same kind of bound before squaring, and adding it to the head sum
//!   rounds once (twice without a fused multiply-add), which the widening below covers.
//!
//! - the dot-product kernels (`Avx2Dot16`, `PortableDot16`) round nothing in the lanes:
//!   their bound is [`Int16Whole`]'s;
//! - with the integer-tail kernels (`Avx2FmaI16`, `PortableI16`), the tail's differences
//!   are those of a 16-bit integer copy `c = round(x / s)` of the `f32` tail against the
//!   query's `round(q / s)` (one scale `s` for every tail dimension; [`Int16Tail`]). The
//!   integer sums are exact;
//!   the quantised difference vector `s (c - c_q)` is within `e_x + e_q` of the true one,
//!   where `e_x` is the largest norm over the points of `s c - x` (measured when the copy is
//!   made) and `e_q` that of `s c_q - q` (measured per query, clamping included), both in
//!   `f64` and widened by 1e-6 relative; the two are added to `E`. Converting the exact sum to
//!   `f32` and scaling it by `s^2` rounds twice (with a fused multiply-add onto the head's
//!   sum) or three times (the portable kernel's multiply, then add), inside the widening
//!   below. The head and the tail norms stay in `f32`.
//!
//! `T = (sqrt(L (1 + 1e-9)) + E)^2 (1 + 4 (d + 8) u)` covers all of these with room to spare
//! (the `f64` exact distance itself is within `d 2^-53` relative of the true one). Queries or
//! training sets with coordinates beyond [`F32_SAFE`] (where squares could overflow `f32`)
//! and non-finite queries do not use the screen.
//!
//! # Tried and rejected (`docs/PERFORMANCE.md`)
//! A grouped screen (a centre and radius per 64 points), partial-sum checks every 8
//! dimensions, a second stage bounded by the norm of the remaining dimensions, and
//! triangle-inequality bounds per point carried from one query to the next were all exact
//! and all slower on the pilot and simulated models: the k-th neighbour distance of these
//! queries is large (and consecutive queries move by about half of it), so the cheap head
//! sums already dismiss what the extra bounds could. Those head sums, the part every block
//! pays, are unrolled for the usual four dimensions (`head_sum`).

use crate::neighbours::offer;
use wide::f32x8;

/// Points per block (vector lanes).
pub(crate) const LANES: usize = 8;

/// Dimensions summed before the block-skip test.
///
/// Measured on P1's 14- and 34-dimension GR training sets (2541 queries from the dynamic
/// recording): 2 / 3 / 4 / 6 / 8 head dimensions gave 9.1 / 6.9-9.2 / 6.5-9.9 / 8.2-11.2 /
/// 9.0-11.7 us per query in 14 dimensions and 14.4 / - / 13.0-15.1 / 15.2 / 14.8-16.1 us in 34
/// (the spread is run-to-run variation on a shared virtual machine).
pub(crate) const HEAD_DIMS: usize = 4;

/// Most dimensions for which [`ScreenKernel::best_available`] picks the dot-product kernel.
///
/// Measured with `wristemg bench latency` (release, this 2-core AMD EPYC machine, 512 kB L2
/// per core), alternating builds, p50 per computed sample, `Avx2FmaI16` against
/// `Avx2Dot16`: the embedded simulated subject's GR model (28 256 points) with 3 channels
/// (15 dimensions) 27.0-28.2 against 21.4-21.8 µs, 4 channels (18) 28.6-28.9 against
/// 24.1-26.7, 5 channels (23) 30.1-31.3 against 30.0-30.2, 6 channels (26) 32.0-32.3
/// against 32.8-35.5, 8 channels (35) 42.4-46.2 against 47.8-51.7; the README's 3-channel
/// chain (P1, 3144 points, 14 dimensions) 5.30-5.75 against 5.00-5.20 µs per sample and its
/// 8-channel one (34 dimensions) 9.6-11.3 against 10.4-11.0. Past about 20 dimensions the
/// dot products read every coordinate of every point where the head bound lets the
/// other kernel skip most of the tail.
pub const DOT_MAX_DIMS: usize = 20;

/// Largest coordinate magnitude the screen accepts: squares of differences of up to twice
/// this stay far inside `f32` range even when summed over thousands of dimensions.
pub(crate) const F32_SAFE: f64 = 1e15;

const U: f64 = f32::EPSILON as f64 / 2.0;

/// The `f32` copy of a training set, in blocks of [`LANES`] points.
#[derive(Debug, Clone)]
pub(crate) struct Screen {
    dims: usize,
    head_dims: usize,
    /// `blocks x head_dims` vectors: block `b`, dimension `j` at `b * head_dims + j`.
    head: Vec<f32x8>,
    /// `blocks x (dims - head_dims)` vectors, laid out like `head` (empty with the integer
    /// tail, `int16`).
    tail: Vec<f32x8>,
    /// Per block, the norm of each point's coordinates past `head_dims`.
    tail_norm: Vec<f32x8>,
    /// The tail as 16-bit integers, set exactly when the kernel has an integer tail
    /// (`tail` is then empty: [`Screen::build_for`]).
    int16: Option<Box<Int16Tail>>,
    /// Every coordinate as 16-bit integers, set exactly when the kernel is a dot-product one
    /// (`head`, `tail`, `tail_norm` and `int16` are then empty).
    whole: Option<Box<Int16Whole>>,
    /// Points in the data set (the last block is padded with far-away points).
    n: usize,
    /// Largest training-row norm, and largest tail norm.
    max_norm: f64,
    max_tail_norm: f64,
    /// The block loop [`Screen::search`] runs.
    kernel: ScreenKernel,
}

/// Which block loop a single-precision screen runs. All find the same neighbours (the
/// exhaustive search's); they differ in speed only.
///
/// [`crate::Knn`] picks [`ScreenKernel::Avx2Dot16`] (up to [`DOT_MAX_DIMS`] dimensions) or
/// [`ScreenKernel::Avx2FmaI16`] (above) when the CPU running it has AVX2 and FMA (checked at
/// run time, so one x86-64 binary serves every x86-64 CPU), else
/// [`ScreenKernel::PortableI16`] ([`ScreenKernel::best_available`]);
/// [`crate::Knn::set_screen_kernel`] overrides the choice (tests run every kernel on one
/// machine that way).
///
/// Measured for [`ScreenKernel::Avx2FmaI16`] against [`ScreenKernel::Avx2Fma`] on this
/// 2-core machine (AMD EPYC, 512 kB L2 per core), µs per query: criterion
/// `knn_screen_kernel`, 3000 points in 14 dimensions 10.2 against 6.5, 28 000 in 35 86.5
/// against 68.7; `wristemg bench latency`, alternating builds, p50 per computed sample on the
/// embedded 8-channel model (28 256 points, 35 dimensions) 48.3 / 46.9 / 56.4 against
/// 79.9 / 64.2 / 61.0, and per sample on an 8-channel pilot model (19 067 points, 36
/// dimensions) 34.9 / 26.2 / 35.9 against 44.0 / 41.9 / 33.0. The half-precision tail (F16C)
/// was tried first: faster on the 28 256-point model, slower on the pilot's (two
/// instructions to convert where the integer path saves one).
///
/// [`ScreenKernel::PortableI16`] against [`ScreenKernel::Portable`] (criterion, the same
/// shapes, SSE2 on this machine): 3000 × 14 7.9 against 11.5 µs, 28 000 × 35 83.4 against
/// 122.1 and 93.1 against 124.1 µs. On aarch64 (`bench/cpu_budget.sh`, qemu's instruction
/// count per sample of the README's chain): 8 channels 127 287 against 135 260, 3 channels
/// 64 522 against 64 038 (the 3-channel tail is small, so the query's quantisation costs
/// about what the tail saves).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ScreenKernel {
    /// 8-lane vectors of the `wide` crate, in the instructions the build targets (SSE2 on
    /// baseline x86-64, NEON on aarch64), no fused multiply-add.
    Portable,
    /// [`ScreenKernel::Portable`] with the coordinates past the head as 16-bit integers on
    /// one scale (the same copy as [`ScreenKernel::Avx2FmaI16`]'s), summed exactly in 32-bit
    /// lanes: `pmaddwd` on x86-64's SSE2; on aarch64 a widening multiply-accumulate
    /// (`smlal`) per four coordinates. The default where AVX2 and FMA are missing, a
    /// Raspberry Pi 4 among them.
    PortableI16,
    /// 256-bit AVX registers with fused multiply-adds (x86-64 only).
    Avx2Fma,
    /// [`ScreenKernel::Avx2Fma`] with the coordinates past the head as 16-bit integers on
    /// one scale, summed exactly by `vpmaddwd`: half the bytes of the `f32` tail and fewer
    /// instructions per coordinate. The threshold carries the quantisation error, so the
    /// neighbours are the same.
    Avx2FmaI16,
    /// Every coordinate as a 16-bit integer on one scale, no head and no `f32` copy: each
    /// block's eight distances to the query come whole from integer dot products
    /// (`|c|^2 - 2 c . c_q`, exact in 32-bit lanes) and are compared with an integer
    /// threshold, so a block costs one multiply-add and one addition per two dimensions and
    /// one well-predicted branch (the module docs give the bound). In the build's own
    /// instructions (`pmaddwd` on x86-64's SSE2, two multiplies and a pairwise add per eight
    /// lanes on aarch64).
    PortableDot16,
    /// [`ScreenKernel::PortableDot16`] in 256-bit AVX2 registers (`vpmaddwd`, x86-64 only).
    Avx2Dot16,
}

impl ScreenKernel {
    /// Every kernel, whether or not this CPU runs it ([`ScreenKernel::is_available`]).
    pub const ALL: [ScreenKernel; 6] = [
        ScreenKernel::Portable,
        ScreenKernel::PortableI16,
        ScreenKernel::Avx2Fma,
        ScreenKernel::Avx2FmaI16,
        ScreenKernel::PortableDot16,
        ScreenKernel::Avx2Dot16,
    ];

    /// The fastest kernel this CPU runs for a training set of `dims` dimensions: on x86-64
    /// with AVX2 and FMA, [`ScreenKernel::Avx2Dot16`] up to [`DOT_MAX_DIMS`] dimensions and
    /// [`ScreenKernel::Avx2FmaI16`] above; elsewhere [`ScreenKernel::PortableI16`] (the
    /// portable dot-product kernel is not measured on a Raspberry Pi, so it is not chosen
    /// there).
    pub fn best_available(dims: usize) -> Self {
        #[cfg(target_arch = "x86_64")]
        if avx2_fma_available() {
            return if dims <= DOT_MAX_DIMS {
                ScreenKernel::Avx2Dot16
            } else {
                ScreenKernel::Avx2FmaI16
            };
        }
        let _ = dims;
        ScreenKernel::PortableI16
    }

    /// True when the kernel screens the tail as 16-bit integers ([`Int16Tail`]).
    fn integer_tail(self) -> bool {
        matches!(self, ScreenKernel::PortableI16 | ScreenKernel::Avx2FmaI16)
    }

    /// True when the kernel keeps every coordinate as 16-bit integers ([`Int16Whole`]).
    fn whole_int16(self) -> bool {
        matches!(self, ScreenKernel::PortableDot16 | ScreenKernel::Avx2Dot16)
    }

    /// True when this CPU can run the kernel.
    pub fn is_available(self) -> bool {
        match self {
            ScreenKernel::Portable | ScreenKernel::PortableI16 | ScreenKernel::PortableDot16 => {
                true
            }
            #[cfg(target_arch = "x86_64")]
            ScreenKernel::Avx2Fma | ScreenKernel::Avx2FmaI16 | ScreenKernel::Avx2Dot16 => {
                avx2_fma_available()
            }
            #[cfg(not(target_arch = "x86_64"))]
            ScreenKernel::Avx2Fma | ScreenKernel::Avx2FmaI16 | ScreenKernel::Avx2Dot16 => false,
        }
    }
}

/// Per-query single-precision scratch, owned by the caller's `KnnScratch`.
#[derive(Debug, Clone)]
pub(crate) struct ScreenScratch {
    q: Vec<f32x8>,
    /// The query's tail on the 16-bit integer copy's scale, each pair of dimensions repeated
    /// for the eight points of a block ([`Int16Tail`]).
    qi: Vec<wide::i16x16>,
}

impl Screen {
    /// Builds the screen for the fastest kernel this CPU runs, or `None` when a coordinate
    /// exceeds [`F32_SAFE`].
    pub(crate) fn build(data: &[f64], dims: usize) -> Option<Self> {
        Self::build_for(data, dims, ScreenKernel::best_available(dims))
    }

    /// [`Screen::build`] for `kernel` (the portable one when this CPU cannot run it).
    ///
    /// An integer-tail kernel ([`ScreenKernel::Avx2FmaI16`], [`ScreenKernel::PortableI16`])
    /// gets the 16-bit copy of the tail and no `f32` one: it never reads it, and it is the
    /// largest part of the screen (3.5 MB of 4.4 at 28 256 points in 35 dimensions). The
    /// integer copy is quantised from the `f32`-rounded coordinates (as if from the `f32`
    /// copy, which is never made: holding it while the copy was built raised the peak
    /// memory of loading a model). Invariant: the kernel has an integer tail exactly when
    /// `int16` is set, and then `tail` is empty.
    pub(crate) fn build_for(data: &[f64], dims: usize, kernel: ScreenKernel) -> Option<Self> {
        if dims == 0 || !data.iter().all(|v| screenable(*v)) {
            return None;
        }
        let kernel = if kernel.is_available() {
            kernel
        } else {
            ScreenKernel::Portable
        };
        let integer_tail = kernel.integer_tail();
        let n = data.len() / dims;
        if kernel.whole_int16() {
            return Some(Self {
                dims,
                head_dims: 0,
                head: Vec::new(),
                tail: Vec::new(),
                tail_norm: Vec::new(),
                int16: None,
                whole: Some(Box::new(Int16Whole::build(data, dims))),
                n,
                max_norm: 0.0,
                max_tail_norm: 0.0,
                kernel,
            });
        }
        let head_dims = HEAD_DIMS.min(dims);
        let tail_dims = dims - head_dims;
        let blocks = n.div_ceil(LANES);
        // Padding lanes sit at f32::MAX: their distance is +inf (or huge), and their index
        // is past `n`, which the search ignores.
        // Filled in place as arrays of lanes (`f32x8` is plain data of the same layout): no
        // second buffer per part.
        let splat = f32x8::splat(f32::MAX);
        let mut head_v = vec![splat; blocks * head_dims];
        let f32_tail = if integer_tail { 0 } else { blocks * tail_dims };
        let mut tail_v = vec![splat; f32_tail];
        let mut tail_norm_v = vec![splat; blocks];
        let head: &mut [[f32; LANES]] = bytemuck::cast_slice_mut(&mut head_v);
        let tail: &mut [[f32; LANES]] = bytemuck::cast_slice_mut(&mut tail_v);
        let tail_norm: &mut [[f32; LANES]] = bytemuck::cast_slice_mut(&mut tail_norm_v);
        let (mut max_norm, mut max_tail_norm) = (0.0f64, 0.0f64);
        for (p, row) in data.chunks_exact(dims).enumerate() {
            let (b, l) = (p / LANES, p % LANES);
            for (j, &v) in row[..head_dims].iter().enumerate() {
                head[b * head_dims + j][l] = v as f32;
            }
            if !integer_tail {
                for (j, &v) in row[head_dims..].iter().enumerate() {
                    tail[b * tail_dims + j][l] = v as f32;
                }
            }
            let tn = norm(&row[head_dims..]);
            tail_norm[b][l] = tn as f32;
            max_norm = max_norm.max(norm(row));
            max_tail_norm = max_tail_norm.max(tn);
        }
        let int16 = integer_tail.then(|| {
            Box::new(Int16Tail::build(
                |p, j| f64::from(data[p * dims + head_dims + j] as f32),
                n,
                tail_dims,
            ))
        });
        Some(Self {
            dims,
            head_dims,
            head: head_v,
            tail: tail_v,
            tail_norm: tail_norm_v,
            int16,
            whole: None,
            n,
            max_norm,
            max_tail_norm,
            kernel,
        })
    }

    /// The block loop in use.
    pub(crate) fn kernel(&self) -> ScreenKernel {
        self.kernel
    }

    pub(crate) fn scratch(&self) -> ScreenScratch {
        ScreenScratch {
            // The dot-product kernels read only the integer query, the `f32` ones only the
            // `f32` query.
            q: vec![f32x8::ZERO; if self.whole.is_some() { 0 } else { self.dims }],
            qi: vec![wide::i16x16::ZERO; self.integer_pairs()],
        }
    }

    /// Pairs of dimensions in the integer copy the kernel reads (0 for the `f32` kernels).
    fn integer_pairs(&self) -> usize {
        match (&self.int16, &self.whole) {
            (Some(t), _) => t.pairs,
            (_, Some(w)) => w.copy.pairs,
            _ => 0,
        }
    }

    /// Bytes held (for memory reports).
    #[cfg(test)]
    pub(crate) fn bytes(&self) -> usize {
        (self.head.len() + self.tail.len() + self.tail_norm.len()) * std::mem::size_of::<f32x8>()
            + self
                .int16
                .as_ref()
                .map_or(0, |t| t.tail.len() * std::mem::size_of::<wide::i16x16>())
            + self.whole.as_ref().map_or(0, |w| {
                w.copy.tail.len() * std::mem::size_of::<wide::i16x16>()
                    + w.norms.len() * std::mem::size_of::<wide::i32x8>()
            })
    }

    /// Offers every training point that can be among the k nearest of `q` to `best` (the
    /// ascending k best so far, possibly warm-started), calling `exact(i)` for its exact
    /// distance. Returns `false`, doing nothing, when the query is not screenable (a
    /// non-finite or huge coordinate) or of the wrong length, or `best` is empty; the caller then
    /// runs an exact path.
    pub(crate) fn search(
        &self,
        q: &[f64],
        s: &mut ScreenScratch,
        best: &mut [(f64, u32)],
        mut exact: impl FnMut(usize) -> f64,
    ) -> bool {
        if q.len() != self.dims || best.is_empty() || !q.iter().all(|v| screenable(*v)) {
            return false;
        }
        if let Some(w) = self.whole.as_deref() {
            if s.qi.len() != w.copy.pairs || !s.q.is_empty() {
                return false;
            }
            let (e_q, nq) = w.copy.quantise_query(q, &mut s.qi, -2);
            let a = DotArgs {
                w,
                qi: &s.qi,
                t: DotThreshold {
                    e: w.copy.err + e_q,
                    inv: w.copy.inv,
                    nq: nq as f64,
                },
            };
            match self.kernel {
                #[cfg(target_arch = "x86_64")]
                ScreenKernel::Avx2Dot16 => self.dot_avx2_checked(&a, best, &mut exact),
                _ => self.dot_portable(&a, best, &mut exact),
            }
            return true;
        }
        if s.q.len() != self.dims {
            return false;
        }
        let (d, m) = (self.dims, self.head_dims);
        for (a, &v) in s.q.iter_mut().zip(q) {
            *a = f32x8::splat(v as f32);
        }
        let q_norm = norm(q);
        let q_tail = norm(&q[m..]);
        // The integer tail (set only for its kernel): the scratch must have been made for this
        // shape; then its query, and its share of the bound (the copy's and the query's
        // quantisation errors).
        let int16 = self.int16.as_deref();
        if int16.is_some_and(|t| s.qi.len() != t.pairs) {
            return false;
        }
        let int16_err = int16.map_or(0.0, |t| t.err + t.quantise_query(&q[m..], &mut s.qi, 1).0);
        let bound = Bound {
            e: 3.0 * U * (self.max_norm + q_norm) + 1e-30 + int16_err,
            widen: 1.0 + 4.0 * (d as f64 + 8.0) * U,
        };
        let g_slack = (4.0 * U * (self.max_tail_norm + q_tail) + 1e-30) as f32;
        let args = BlockArgs {
            q: &s.q,
            qi: &s.qi,
            q_tail: q_tail as f32,
            g_slack,
            bound,
        };
        match self.kernel {
            #[cfg(target_arch = "x86_64")]
            ScreenKernel::Avx2Fma | ScreenKernel::Avx2FmaI16 => {
                self.blocks_avx2_fma_checked(&args, int16, best, &mut exact)
            }
            _ => self.blocks_portable(&args, int16, best, &mut exact),
        }
        true
    }

    /// The block loop in portable 8-lane vectors ([`wide::f32x8`]); with `int16`
    /// ([`ScreenKernel::PortableI16`]) the tail comes from the integer copy, as in
    /// [`Screen::blocks_avx2_fma`].
    fn blocks_portable(
        &self,
        a: &BlockArgs<'_>,
        int16: Option<&Int16Tail>,
        best: &mut [(f64, u32)],
        exact: &mut impl FnMut(usize) -> f64,
    ) {
        let m = self.head_dims;
        let tail_dims = self.dims - m;
        let k = best.len();
        let mut t = f32x8::splat(a.bound.threshold(best[k - 1].0));
        let qt = f32x8::splat(a.q_tail);
        let g_slack = f32x8::splat(a.g_slack);
        let (qh, qtail) = a.q.split_at(m);
        for (b, head) in self.head.chunks_exact(m).enumerate() {
            let mut acc = match (
                <&[f32x8; HEAD_DIMS]>::try_from(head),
                <&[f32x8; HEAD_DIMS]>::try_from(qh),
            ) {
                (Ok(h), Ok(q4)) => head_sum(h, q4),
                _ => lanes(f32x8::ZERO, head, qh),
            };
            if tail_dims > 0 {
                let g = ((self.tail_norm[b] - qt).abs() - g_slack).max(f32x8::ZERO);
                if (acc + g * g).simd_gt(t).all() {
                    continue;
                }
                acc = match int16 {
                    Some(t16) => {
                        let p = t16.pairs;
                        let sum = pair_sums_portable(&t16.tail[b * p..(b + 1) * p], a.qi);
                        acc + sum.round_float() * f32x8::splat(t16.s2)
                    }
                    None => lanes(acc, &self.tail[b * tail_dims..(b + 1) * tail_dims], qtail),
                };
            }
            let mask = acc.simd_le(t).to_bitmask();
            if let Some(l) = self.offer_lanes(b, mask, best, exact) {
                t = f32x8::splat(a.bound.threshold(l));
            }
        }
    }

    /// Offers the points of block `b` whose lanes are set in `mask` to `best`; returns the
    /// new k-th best distance when it changed.
    #[inline(always)]
    fn offer_lanes(
        &self,
        b: usize,
        mut mask: u32,
        best: &mut [(f64, u32)],
        exact: &mut impl FnMut(usize) -> f64,
    ) -> Option<f64> {
        let k = best.len();
        let mut changed = None;
        while mask != 0 {
            let l = mask.trailing_zeros() as usize;
            mask &= mask - 1;
            let i = b * LANES + l;
            if i >= self.n {
                continue;
            }
            let before = best[k - 1];
            offer(best, exact(i), i as u32);
            if best[k - 1] != before {
                changed = Some(best[k - 1].0);
            }
        }
        changed
    }

    /// [`Screen::blocks_avx2_fma`], entered only when the kernel was chosen for a CPU with
    /// both features (checked again here, so the `unsafe` call rests on a test made in the
    /// same function, not on how `kernel` was set).
    #[cfg(target_arch = "x86_64")]
    #[allow(unsafe_code)]
    fn blocks_avx2_fma_checked(
        &self,
        a: &BlockArgs<'_>,
        int16: Option<&Int16Tail>,
        best: &mut [(f64, u32)],
        exact: &mut impl FnMut(usize) -> f64,
    ) {
        if avx2_fma_available() {
            // SAFETY: `blocks_avx2_fma` needs the CPU to support AVX2 and FMA, which
            // `avx2_fma_available` (std's cached CPUID test) has just confirmed. It has no
            // other precondition: every memory access in it is a bounds-checked slice access.
            unsafe { self.blocks_avx2_fma(a, int16, best, exact) }
        } else {
            self.blocks_portable(a, int16, best, exact)
        }
    }

    /// The block loop in 256-bit AVX registers with fused multiply-adds. The same blocks,
    /// bounds and thresholds as [`Screen::blocks_portable`]; only the rounding of the `f32`
    /// sums differs (fewer roundings: see the module's bound), and the tail is summed with
    /// four accumulators instead of two (the bound holds for any order).
    ///
    /// With `int16` ([`ScreenKernel::Avx2FmaI16`]) the tail comes from the 16-bit integer
    /// copy: per block and pair of tail dimensions, one `vpsubw` against the query's pair and
    /// one `vpmaddwd` give the eight points' exact sums of two squared differences; the
    /// block's exact integer sum is converted once and scaled by `s^2` onto the head's sum.
    /// The threshold then carries the quantisation errors (module docs).
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    fn blocks_avx2_fma(
        &self,
        a: &BlockArgs<'_>,
        int16: Option<&Int16Tail>,
        best: &mut [(f64, u32)],
        exact: &mut impl FnMut(usize) -> f64,
    ) {
        use core::arch::x86_64::*;
        let m = self.head_dims;
        let tail_dims = self.dims - m;
        let k = best.len();
        // The integer tail: its vectors, the query's pairs, pairs per block and `s^2`.
        let int16 = int16.map(|t16| {
            let tail: &[__m256i] = bytemuck::cast_slice(&t16.tail);
            let qi: &[__m256i] = bytemuck::cast_slice(a.qi);
            (tail, qi, t16.pairs, _mm256_set1_ps(t16.s2))
        });
        let mut t = _mm256_set1_ps(a.bound.threshold(best[k - 1].0));
        let qt = _mm256_set1_ps(a.q_tail);
        let g_slack = _mm256_set1_ps(a.g_slack);
        let sign = _mm256_set1_ps(-0.0);
        let zero = _mm256_setzero_ps();
        let q: &[__m256] = bytemuck::cast_slice(a.q);
        let head: &[__m256] = bytemuck::cast_slice(&self.head);
        let tail: &[__m256] = bytemuck::cast_slice(&self.tail);
        let tail_norm: &[__m256] = bytemuck::cast_slice(&self.tail_norm);
        let (qh, qtail) = q.split_at(m);
        for (b, h) in head.chunks_exact(m).enumerate() {
            let mut acc = match (
                <&[__m256; HEAD_DIMS]>::try_from(h),
                <&[__m256; HEAD_DIMS]>::try_from(qh),
            ) {
                (Ok(h4), Ok(q4)) => head_sum_fma(h4, q4),
                _ => lanes_fma(zero, h, qh),
            };
            if tail_dims > 0 {
                let diff = _mm256_sub_ps(tail_norm[b], qt);
                let g = _mm256_max_ps(_mm256_sub_ps(_mm256_andnot_ps(sign, diff), g_slack), zero);
                let lower = _mm256_fmadd_ps(g, g, acc);
                if _mm256_movemask_ps(_mm256_cmp_ps::<_CMP_GT_OQ>(lower, t)) == 0xFF {
                    continue;
                }
                acc = match int16 {
                    Some((tail16, qi, pairs, s2)) => {
                        let sum = pair_sums(&tail16[b * pairs..(b + 1) * pairs], qi);
                        _mm256_fmadd_ps(_mm256_cvtepi32_ps(sum), s2, acc)
                    }
                    None => lanes_fma(acc, &tail[b * tail_dims..(b + 1) * tail_dims], qtail),
                };
            }
            let mask = _mm256_movemask_ps(_mm256_cmp_ps::<_CMP_LE_OQ>(acc, t)) as u32;
            if let Some(l) = self.offer_lanes(b, mask, best, exact) {
                t = _mm256_set1_ps(a.bound.threshold(l));
            }
        }
    }
}

impl Screen {
    /// The dot-product block loop in portable vectors ([`ScreenKernel::PortableDot16`]):
    /// per block, the exact integer sums of [`Int16Whole`] against the threshold.
    fn dot_portable(
        &self,
        a: &DotArgs<'_>,
        best: &mut [(f64, u32)],
        exact: &mut impl FnMut(usize) -> f64,
    ) {
        let (w, t) = (a.w, &a.t);
        let k = best.len();
        let p = w.copy.pairs;
        let mut tau = wide::i32x8::splat(t.of(best[k - 1].0));
        for (b, (x, &norm)) in w.copy.tail.chunks_exact(p).zip(&w.norms).enumerate() {
            let mut acc = norm;
            for (x, y) in x.iter().zip(a.qi) {
                acc += x.dot(*y);
            }
            let over = acc.simd_gt(tau).to_bitmask();
            if over == 0xFF {
                continue;
            }
            if let Some(l) = self.offer_lanes(b, !over & 0xFF, best, exact) {
                tau = wide::i32x8::splat(t.of(l));
            }
        }
    }

    /// [`Screen::dot_avx2`], entered only when the CPU has AVX2 (checked here, as for
    /// [`Screen::blocks_avx2_fma_checked`]).
    #[cfg(target_arch = "x86_64")]
    #[allow(unsafe_code)]
    fn dot_avx2_checked(
        &self,
        a: &DotArgs<'_>,
        best: &mut [(f64, u32)],
        exact: &mut impl FnMut(usize) -> f64,
    ) {
        if avx2_fma_available() {
            // SAFETY: `dot_avx2` needs AVX2, which `avx2_fma_available` has just confirmed;
            // every memory access in it is a bounds-checked slice access.
            unsafe { self.dot_avx2(a, best, exact) }
        } else {
            self.dot_portable(a, best, exact)
        }
    }

    /// [`Screen::dot_portable`] in 256-bit registers: per block and pair of dimensions one
    /// `vpmaddwd` and one `vpaddd`, into one accumulator (an integer addition takes one
    /// cycle, so one chain does not hold the loop up). Measured on the real chains: the
    /// README's 3-channel one p50 4.45-4.60 µs against 4.60-5.10 with two accumulators
    /// (four alternating pairs), the embedded 4-channel one 22.4-25.5 against 25.6-27.3 µs;
    /// criterion's random queries (no warm start) favoured two.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    fn dot_avx2(
        &self,
        a: &DotArgs<'_>,
        best: &mut [(f64, u32)],
        exact: &mut impl FnMut(usize) -> f64,
    ) {
        use core::arch::x86_64::*;
        let (w, t) = (a.w, &a.t);
        let k = best.len();
        let p = w.copy.pairs;
        let coords: &[__m256i] = bytemuck::cast_slice(&w.copy.tail);
        let norms: &[__m256i] = bytemuck::cast_slice(&w.norms);
        let qi: &[__m256i] = bytemuck::cast_slice(a.qi);
        let mut tau = _mm256_set1_epi32(t.of(best[k - 1].0));
        for (b, (x, &norm)) in coords.chunks_exact(p).zip(norms).enumerate() {
            let mut s = norm;
            for (x, q) in x.iter().zip(qi) {
                s = _mm256_add_epi32(s, _mm256_madd_epi16(*x, *q));
            }
            let over = _mm256_cmpgt_epi32(s, tau);
            let over = _mm256_movemask_ps(_mm256_castsi256_ps(over)) as u32;
            if over == 0xFF {
                continue;
            }
            if let Some(l) = self.offer_lanes(b, !over & 0xFF, best, exact) {
                tau = _mm256_set1_epi32(t.of(l));
            }
        }
    }
}

/// What both block loops take from [`Screen::search`].
struct BlockArgs<'a> {
    /// The query, each coordinate splatted over the lanes.
    q: &'a [f32x8],
    /// The query's tail on the integer copy's scale (used by the integer-tail kernels).
    qi: &'a [wide::i16x16],
    /// Norm of the query's coordinates past the head.
    q_tail: f32,
    /// Slack subtracted from the tail-norm gap (its rounding).
    g_slack: f32,
    bound: Bound,
}

/// The screen's threshold for a k-th exact distance `l` (module docs).
struct Bound {
    /// `E`, the bound on how far the `f32` difference vector is from the true one.
    e: f64,
    /// `1 + 4 (d + 8) u`.
    widen: f64,
}

impl Bound {
    #[inline(always)]
    fn threshold(&self, l: f64) -> f32 {
        if l.is_finite() {
            let t = (f64::sqrt(l * (1.0 + 1e-9)) + self.e).powi(2) * self.widen;
            // The cast rounds to nearest: push it up by more than half an f32 ulp.
            (t * (1.0 + 4.0 * U)) as f32
        } else {
            f32::INFINITY
        }
    }
}

/// [`lanes`] in AVX with fused multiply-adds and four accumulators.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn lanes_fma(
    acc: core::arch::x86_64::__m256,
    block: &[core::arch::x86_64::__m256],
    q: &[core::arch::x86_64::__m256],
) -> core::arch::x86_64::__m256 {
    use core::arch::x86_64::*;
    let mut s = [
        acc,
        _mm256_setzero_ps(),
        _mm256_setzero_ps(),
        _mm256_setzero_ps(),
    ];
    let mut quads = block.chunks_exact(4).zip(q.chunks_exact(4));
    for (x, y) in &mut quads {
        for j in 0..4 {
            let d = _mm256_sub_ps(x[j], y[j]);
            s[j] = _mm256_fmadd_ps(d, d, s[j]);
        }
    }
    let r = q.len() - q.len() % 4;
    for (j, (x, y)) in block[r..].iter().zip(&q[r..]).enumerate() {
        let d = _mm256_sub_ps(*x, *y);
        s[j] = _mm256_fmadd_ps(d, d, s[j]);
    }
    _mm256_add_ps(_mm256_add_ps(s[0], s[1]), _mm256_add_ps(s[2], s[3]))
}

/// One block's exact sum over the tail of squared integer differences, per point: the pairs
/// of dimensions of [`Int16Tail`] against the query's, two accumulators. No overflow: the
/// copy's range keeps every point's whole sum below `2^31` ([`Int16Tail::build`]).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn pair_sums(
    block: &[core::arch::x86_64::__m256i],
    q: &[core::arch::x86_64::__m256i],
) -> core::arch::x86_64::__m256i {
    use core::arch::x86_64::*;
    let (mut a, mut b) = (_mm256_setzero_si256(), _mm256_setzero_si256());
    let mut twos = block.chunks_exact(2).zip(q.chunks_exact(2));
    for (x, y) in &mut twos {
        let d = _mm256_sub_epi16(x[0], y[0]);
        a = _mm256_add_epi32(a, _mm256_madd_epi16(d, d));
        let e = _mm256_sub_epi16(x[1], y[1]);
        b = _mm256_add_epi32(b, _mm256_madd_epi16(e, e));
    }
    if block.len() % 2 == 1 {
        let j = block.len() - 1;
        let d = _mm256_sub_epi16(block[j], q[j]);
        a = _mm256_add_epi32(a, _mm256_madd_epi16(d, d));
    }
    _mm256_add_epi32(a, b)
}

/// [`pair_sums`] in the build's own instructions: per point of the block, the exact sum over
/// the tail of squared integer differences (the same bound on the sums: no overflow).
///
/// On aarch64 the `wide` crate's `i16x16::dot` is two multiplies and a pairwise add per
/// eight lanes; summing the squares with the widening multiply-accumulate `smlal` instead
/// takes one instruction per four lanes and one pairwise add per block, not per pair.
#[cfg(target_arch = "aarch64")]
#[allow(unsafe_code)]
#[inline(always)]
fn pair_sums_portable(block: &[wide::i16x16], q: &[wide::i16x16]) -> wide::i32x8 {
    use core::arch::aarch64::*;
    let block: &[[int16x8_t; 2]] = bytemuck::cast_slice(block);
    let q: &[[int16x8_t; 2]] = bytemuck::cast_slice(q);
    // SAFETY: NEON is part of the aarch64 baseline (every aarch64 target Rust builds for
    // enables it, and `wide` itself compiles its aarch64 paths to it); the intrinsics only
    // read and write registers.
    unsafe {
        let mut acc = [vdupq_n_s32(0); 4];
        for (x, y) in block.iter().zip(q) {
            for h in 0..2 {
                let d = vsubq_s16(x[h], y[h]);
                acc[2 * h] = vmlal_s16(acc[2 * h], vget_low_s16(d), vget_low_s16(d));
                acc[2 * h + 1] = vmlal_high_s16(acc[2 * h + 1], d, d);
            }
        }
        // Lanes 2l and 2l + 1 of the sixteen hold point l's even and odd dimensions.
        let lo = vpaddq_s32(acc[0], acc[1]);
        let hi = vpaddq_s32(acc[2], acc[3]);
        bytemuck::cast([lo, hi])
    }
}

/// [`pair_sums`] in the build's own instructions (`pmaddwd` on x86-64's SSE2): per point of
/// the block, the exact sum over the tail of squared integer differences.
#[cfg(not(target_arch = "aarch64"))]
#[inline(always)]
fn pair_sums_portable(block: &[wide::i16x16], q: &[wide::i16x16]) -> wide::i32x8 {
    let mut acc = wide::i32x8::ZERO;
    for (x, y) in block.iter().zip(q) {
        let d = *x - *y;
        acc += d.dot(d);
    }
    acc
}

/// The screen's tail coordinates as 16-bit integers on one scale, for
/// [`ScreenKernel::Avx2FmaI16`] and [`ScreenKernel::PortableI16`]: half the bytes of the
/// `f32` tail (what the 8-channel search waits on), and a sum of two squared differences
/// per instruction.
///
/// Block `b`, pair `p` of tail dimensions (`2p`, `2p + 1`; a last odd dimension pairs with
/// zeros) is one vector of sixteen values at `b * pairs + p`: point `l`'s two at lanes `2l`
/// and `2l + 1`, so that `vpmaddwd` of the differences with themselves gives each point's
/// sum of the two squares.
#[derive(Debug, Clone)]
struct Int16Tail {
    tail: Vec<wide::i16x16>,
    pairs: usize,
    /// The scale `s`: a stored value `c` stands for `s c`; and `1 / s`.
    scale: f64,
    inv: f64,
    /// Largest magnitude stored, for the points and for a query (clamped).
    range: i32,
    /// `s^2` in `f32`.
    s2: f32,
    /// Largest norm over the points of (`s c` minus the `f32` tail), widened: the copy's
    /// share of the bound's `E`.
    err: f64,
}

impl Int16Tail {
    /// The copy of a tail of `n` points, `tail_dims` wide, whose coordinate `j` of point `p`
    /// is `x(p, j)`. Its error is counted from those values: the tails pass the coordinates
    /// rounded to `f32` (`E` already covers rounding to `f32`), [`Int16Whole`] the exact
    /// ones.
    ///
    /// The range `R` keeps every sum exact in `i32`: a difference is at most `2R` (which
    /// `i16` holds for `R <= 16383`), so a point's sum is at most `2 pairs (2R)^2`, below
    /// `2^31` for `R <= sqrt((2^31 - 1) / (8 pairs))` (4095 for the 16 pairs of an
    /// 8-channel model's 31 tail dimensions).
    fn build(x: impl Fn(usize, usize) -> f64, n: usize, tail_dims: usize) -> Self {
        let pairs = tail_dims.div_ceil(2);
        let blocks = n.div_ceil(LANES);
        let limit = ((i32::MAX as f64) / (8.0 * pairs.max(1) as f64))
            .sqrt()
            .floor();
        let range = limit.min(16383.0) as i32;
        let mut max = 0.0f64;
        for p in 0..n {
            for j in 0..tail_dims {
                max = max.max(x(p, j).abs());
            }
        }
        let scale = if max > 0.0 {
            max / f64::from(range)
        } else {
            1.0
        };
        let inv = 1.0 / scale;
        // Padding lanes (past `n`) stay 0: their exact distance is never asked for, and
        // their head sums are infinite anyway.
        let mut tail = vec![wide::i16x16::ZERO; blocks * pairs];
        let words: &mut [[i16; 16]] = bytemuck::cast_slice_mut(&mut tail);
        let mut err = 0.0f64;
        for p in 0..n {
            let (b, l) = (p / LANES, p % LANES);
            let mut e2 = 0.0f64;
            for j in 0..tail_dims {
                let v = x(p, j);
                let c = quantise(v, inv, range);
                words[b * pairs + j / 2][2 * l + j % 2] = c as i16;
                e2 += (scale * f64::from(c) - v).powi(2);
            }
            err = err.max(e2.sqrt());
        }
        Self {
            tail,
            pairs,
            scale,
            inv,
            range,
            s2: (scale * scale) as f32,
            // The f64 sums and roots are within a few ulps of the true norms: 1e-6 relative
            // covers them.
            err: err * (1.0 + 1e-6) + 1e-300,
        }
    }

    /// Writes the query's tail `q` on the copy's scale, times `factor` (1, or -2 for the
    /// dot-product kernels), into `out` (one vector per pair, the pair repeated for the eight
    /// points), and returns the norm of its quantisation error, clamping included, widened
    /// like [`Int16Tail::err`], and the exact sum of the squared integers (before `factor`).
    /// `factor` times an integer within the range fits `i16` (the range is at most 16383).
    fn quantise_query(&self, q: &[f64], out: &mut [wide::i16x16], factor: i32) -> (f64, i64) {
        let mut e2 = 0.0f64;
        let mut sq = 0i64;
        for (p, o) in out.iter_mut().enumerate() {
            let mut pair = [0i16; 2];
            for (i, c) in pair.iter_mut().enumerate() {
                if let Some(&v) = q.get(2 * p + i) {
                    let k = quantise(v, self.inv, self.range);
                    *c = (factor * k) as i16;
                    sq += i64::from(k) * i64::from(k);
                    e2 += (self.scale * f64::from(k) - v).powi(2);
                }
            }
            let mut lanes = [0i16; 16];
            for l in lanes.chunks_exact_mut(2) {
                l.copy_from_slice(&pair);
            }
            *o = wide::i16x16::from(lanes);
        }
        (e2.sqrt() * (1.0 + 1e-6) + 1e-300, sq)
    }
}

/// Every coordinate of the training set as a 16-bit integer on one scale, for the
/// dot-product kernels ([`ScreenKernel::Avx2Dot16`], [`ScreenKernel::PortableDot16`]).
///
/// The copy is an [`Int16Tail`] of all `dims` coordinates (quantised from the exact `f64`
/// values, so its error `e_x` is measured against them), and `norms` holds each point's
/// exact `|c|^2`. For a query quantised the same way (`c_q`, its error `e_q`), the block
/// loop sums `I = |c|^2 + sum_j c_j (-2 c_q,j)` exactly in 32-bit lanes: every partial sum
/// is at most `|c|^2 + 2 |c| |c_q| <= 3 dims R^2` in magnitude, inside `i32` because the
/// range `R` keeps `8 pairs R^2 < 2^31` ([`Int16Tail::build`]), and each `vpmaddwd` pair
/// of products is at most `4 R^2`. `I + |c_q|^2` is the squared distance of the two
/// integer vectors, so a point at true distance `sqrt(D) <= sqrt(L)` has
/// `s sqrt(I + |c_q|^2) <= sqrt(L) + e_x + e_q` (triangle inequality), that is
/// `I <= ((sqrt(L) + e_x + e_q) / s)^2 - |c_q|^2`; since `I` is an integer, the
/// threshold is the floor of that bound ([`DotThreshold::of`]), and nothing is rounded
/// in the lanes at all. Padding lanes have `c = 0` and `|c|^2 = i32::MAX`, so their sum is
/// `i32::MAX`, past every threshold below it (and their index is past `n`).
#[derive(Debug, Clone)]
struct Int16Whole {
    copy: Int16Tail,
    /// Per block, the eight points' `|c|^2`.
    norms: Vec<wide::i32x8>,
}

impl Int16Whole {
    fn build(data: &[f64], dims: usize) -> Self {
        let n = data.len() / dims;
        let copy = Int16Tail::build(|p, j| data[p * dims + j], n, dims);
        let mut norms = vec![wide::i32x8::splat(i32::MAX); n.div_ceil(LANES)];
        let lanes: &mut [[i32; LANES]] = bytemuck::cast_slice_mut(&mut norms);
        let words: &[[i16; 16]] = bytemuck::cast_slice(&copy.tail);
        for p in 0..n {
            let (b, l) = (p / LANES, p % LANES);
            let sq: i64 = (0..copy.pairs)
                .flat_map(|q| words[b * copy.pairs + q][2 * l..2 * l + 2].iter())
                .map(|&c| i64::from(c) * i64::from(c))
                .sum();
            // At most `2 pairs R^2`, a quarter of `i32::MAX` (the range's bound).
            lanes[b][l] = sq as i32;
        }
        Self { copy, norms }
    }
}

/// What the dot-product block loops take from [`Screen::search`].
struct DotArgs<'a> {
    w: &'a Int16Whole,
    /// The query on the copy's scale times -2, each pair repeated for the eight points.
    qi: &'a [wide::i16x16],
    t: DotThreshold,
}

/// The dot-product kernels' integer threshold for a k-th exact distance `l`
/// ([`Int16Whole`]): `floor(((sqrt(l) + e) / s)^2) - |c_q|^2`, computed in `f64` with room
/// (a relative 1e-9 on `l` and on the square, and one more unit), clamped to `i32`.
struct DotThreshold {
    /// `e_x + e_q`.
    e: f64,
    /// `1 / s`.
    inv: f64,
    /// `|c_q|^2` (exact: at most `dims R^2`, far inside `f64`'s integers).
    nq: f64,
}

impl DotThreshold {
    #[inline(always)]
    fn of(&self, l: f64) -> i32 {
        if !l.is_finite() {
            return i32::MAX;
        }
        let r = (f64::sqrt(l * (1.0 + 1e-9)) + self.e) * self.inv;
        let t = (r * r * (1.0 + 1e-9)).floor() - self.nq + 1.0;
        // `as` saturates, and the clamp keeps the meaning: at `i32::MAX` every lane passes.
        t.clamp(f64::from(i32::MIN), f64::from(i32::MAX)) as i32
    }
}

/// `v / s` (given `inv = 1 / s`) to the nearest integer, clamped to `-range..=range`. Any
/// integer would do for exactness (the copy's and the query's errors are measured from the
/// integers chosen); the nearest keeps them small. Rounded by adding a half and truncating:
/// `f64::round` is a library call on baseline x86-64 (no SSE4.1).
fn quantise(v: f64, inv: f64, range: i32) -> i32 {
    let r = f64::from(range);
    let t = (v * inv).clamp(-r, r);
    (t + 0.5f64.copysign(t)) as i32
}

/// [`head_sum`] in AVX with fused multiply-adds.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn head_sum_fma(
    block: &[core::arch::x86_64::__m256; HEAD_DIMS],
    q: &[core::arch::x86_64::__m256; HEAD_DIMS],
) -> core::arch::x86_64::__m256 {
    use core::arch::x86_64::*;
    let (mut a, mut b) = (_mm256_setzero_ps(), _mm256_setzero_ps());
    for j in (0..HEAD_DIMS).step_by(2) {
        let s = _mm256_sub_ps(block[j], q[j]);
        a = _mm256_fmadd_ps(s, s, a);
        if j + 1 < HEAD_DIMS {
            let t = _mm256_sub_ps(block[j + 1], q[j + 1]);
            b = _mm256_fmadd_ps(t, t, b);
        }
    }
    _mm256_add_ps(a, b)
}

/// True when this CPU has AVX2 and FMA (std caches the CPUID test).
#[cfg(target_arch = "x86_64")]
pub(crate) fn avx2_fma_available() -> bool {
    std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
}

/// Adds the squared differences of `q` and one block's coordinates to `acc`. Two
/// accumulators keep the additions of neighbouring dimensions independent.
#[inline(always)]
fn lanes(acc: f32x8, block: &[f32x8], q: &[f32x8]) -> f32x8 {
    let (mut a, mut b) = (acc, f32x8::ZERO);
    let mut pairs = block.chunks_exact(2).zip(q.chunks_exact(2));
    for (x, y) in &mut pairs {
        let s = x[0] - y[0];
        let t = x[1] - y[1];
        a += s * s;
        b += t * t;
    }
    if q.len() % 2 == 1 {
        let j = q.len() - 1;
        let s = block[j] - q[j];
        a += s * s;
    }
    a + b
}

/// [`lanes`] for the usual head of [`HEAD_DIMS`] dimensions, unrolled (the same sums, in
/// pairs).
#[inline(always)]
fn head_sum(block: &[f32x8; HEAD_DIMS], q: &[f32x8; HEAD_DIMS]) -> f32x8 {
    let (mut a, mut b) = (f32x8::ZERO, f32x8::ZERO);
    for j in (0..HEAD_DIMS).step_by(2) {
        let s = block[j] - q[j];
        a += s * s;
        if j + 1 < HEAD_DIMS {
            let t = block[j + 1] - q[j + 1];
            b += t * t;
        }
    }
    a + b
}

/// Finite and within [`F32_SAFE`] (false for NaN).
fn screenable(v: f64) -> bool {
    v.is_finite() && v.abs() <= F32_SAFE
}

fn norm(v: &[f64]) -> f64 {
    v.iter().map(|x| x * x).sum::<f64>().sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn refuses_huge_or_non_finite() {
        assert!(Screen::build(&[0.0, 1e16], 2).is_none());
        assert!(Screen::build(&[0.0, f64::NAN], 2).is_none());
        let s = Screen::build(&[0.0, 1.0, 2.0, 3.0], 2).unwrap();
        let mut sc = s.scratch();
        let mut best = [(f64::INFINITY, u32::MAX)];
        assert!(!s.search(&[f64::NAN, 0.0], &mut sc, &mut best, |_| 0.0));
        assert!(!s.search(&[2e15, 0.0], &mut sc, &mut best, |_| 0.0));
        assert!(s.search(&[2.0, 3.0], &mut sc, &mut best, |i| [8.0, 0.0][i]));
        assert_eq!(best, [(0.0, 1)]);
        // 2 points, one block of 8 lanes, 2 head + 0 tail dimensions.
        let s = Screen::build_for(&[0.0, 1.0, 2.0, 3.0], 2, ScreenKernel::Portable).unwrap();
        assert_eq!(s.bytes(), 2 * 32 + 32);
        // The dot-product copy: one pair of 16-bit coordinates and one norm per lane.
        let s = Screen::build_for(&[0.0, 1.0, 2.0, 3.0], 2, ScreenKernel::PortableDot16).unwrap();
        assert_eq!(s.bytes(), 32 + 32);
    }
}
