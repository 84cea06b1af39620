//! CART regression tree with squared-error splits.

use crate::{LearnError, Matrix};
use serde::{Deserialize, Serialize};
use wide::f64x4;

/// Regression-tree hyperparameters (scikit-learn's names and meanings).
///
/// ```
/// use wristemg_learn::TreeParams;
/// let p = TreeParams::default();
/// assert_eq!((p.min_samples_leaf, p.min_samples_split, p.max_depth), (10, 2, None));
/// ```
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct TreeParams {
    /// A split is allowed only if both children keep at least this many samples
    /// (the paper's minimum leaf size of 10).
    pub min_samples_leaf: usize,
    /// A node with fewer samples is not split.
    pub min_samples_split: usize,
    /// Maximum depth (root = depth 0); `None` = unlimited.
    pub max_depth: Option<usize>,
}

impl Default for TreeParams {
    fn default() -> Self {
        Self {
            min_samples_leaf: 10,
            min_samples_split: 2,
            max_depth: None,
        }
    }
}

const LEAF: u32 = u32::MAX;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct TreeNode {
    /// Split feature, or `LEAF`.
    feature: u32,
    /// Go left when `x[feature] <= threshold`.
    threshold: f64,
    left: u32,
    right: u32,
    /// Mean target of the node's training samples (the prediction at a leaf).
    value: f64,
    samples: u32,
}

/// A fitted CART regression tree (squared error).
///
/// # Fitting rules
/// - A node is a leaf when it is at `max_depth`, has fewer than `min_samples_split` or
///   fewer than `2 * min_samples_leaf` samples, or all its targets are equal.
/// - Candidate thresholds are midpoints between consecutive distinct sorted values of a
///   feature in the node (`a/2 + b/2`; if rounding makes it equal to `b`, `a` is used, as
///   scikit-learn does); a sample goes left when `x <= threshold`. A candidate is valid
///   only if both children keep `>= min_samples_leaf` samples.
/// - The best split maximises the impurity decrease, computed as the proxy
///   `S_l²/n_l + S_r²/n_r` on targets centred at the node mean. Exact ties in that value
///   go to the lowest feature index, then the lowest threshold. A node splits whenever a
///   valid candidate exists, even with zero decrease (as scikit-learn with
///   `min_impurity_decrease = 0`).
/// - Prediction: the mean target of the leaf reached.
///
/// Fitting presorts every feature once and then partitions the sorted index lists stably
/// at each split, so a level costs `O(n · features)`.
///
/// Not for: extrapolation (predictions are piecewise constant, bounded by the training
/// targets), smooth outputs (the paper low-passes them at 1 Hz), or missing values.
///
/// ```
/// use wristemg_learn::{Matrix, RegressionTree, TreeParams};
/// let x = Matrix::from_rows(&[[0.0], [1.0], [2.0], [3.0]]).unwrap();
/// let y = [1.0, 1.0, 5.0, 5.0];
/// let p = TreeParams { min_samples_leaf: 1, ..TreeParams::default() };
/// let t = RegressionTree::fit(&x, &y, p).unwrap();
/// assert_eq!(t.predict_one(&[0.4]), 1.0);
/// assert_eq!(t.predict_one(&[2.6]), 5.0);
/// assert_eq!(t.n_leaves(), 2);
/// ```
///
/// A stored tree is checked when it is read: at least one node, every split's feature below
/// `dims`, and both children after their parent and inside the node list (as fitting lays
/// them out), so prediction always ends at a leaf.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "StoredTree")]
pub struct RegressionTree {
    dims: usize,
    nodes: Vec<TreeNode>,
}

/// [`RegressionTree`] as stored, before it is checked.
#[derive(Deserialize)]
struct StoredTree {
    dims: usize,
    nodes: Vec<TreeNode>,
}

impl TryFrom<StoredTree> for RegressionTree {
    type Error = LearnError;
    fn try_from(t: StoredTree) -> Result<Self, LearnError> {
        // One set of rules for a stored tree: `check` (every index in range, children after
        // their parent and with one parent each, finite numbers). A tree that fails it
        // never exists, so no walk can loop.
        let tree = Self {
            dims: t.dims,
            nodes: t.nodes,
        };
        tree.check()?;
        Ok(tree)
    }
}

struct Split {
    feature: usize,
    threshold: f64,
    /// Number of samples going left.
    n_left: usize,
    proxy: f64,
}

impl RegressionTree {
    /// Fits on rows `x` and targets `y`.
    ///
    /// Errors: no rows or columns, a target count different from the row count, non-finite values,
    /// `min_samples_leaf == 0` or `min_samples_split < 2`.
    ///
    /// ```
    /// # use wristemg_learn::{Matrix, RegressionTree, TreeParams};
    /// let x = Matrix::from_rows(&[[0.0], [1.0]]).unwrap();
    /// assert!(RegressionTree::fit(&x, &[1.0], TreeParams::default()).is_err());
    /// ```
    pub fn fit(x: &Matrix, y: &[f64], params: TreeParams) -> Result<Self, LearnError> {
        if params.min_samples_leaf == 0 {
            return Err(LearnError::InvalidParam {
                name: "min_samples_leaf",
                value: "0".into(),
                expected: "at least 1",
            });
        }
        if params.min_samples_split < 2 {
            return Err(LearnError::InvalidParam {
                name: "min_samples_split",
                value: params.min_samples_split.to_string(),
                expected: "at least 2",
            });
        }
        if x.rows == 0 {
            return Err(LearnError::TooFew {
                what: "regression tree",
                needed: 1,
                got: 0,
            });
        }
        if x.cols == 0 {
            return Err(LearnError::Shape {
                what: "regression tree features",
                expected: 1,
                got: 0,
            });
        }
        if x.rows >= u32::MAX as usize {
            return Err(LearnError::InvalidParam {
                name: "training rows",
                value: x.rows.to_string(),
                expected: "fewer than u32::MAX",
            });
        }
        if y.len() != x.rows {
            return Err(LearnError::Shape {
                what: "regression tree targets",
                expected: x.rows,
                got: y.len(),
            });
        }
        x.check_finite("regression tree features")?;
        if let Some(p) = y.iter().position(|v| !v.is_finite()) {
            return Err(LearnError::NonFinite {
                what: "regression tree targets",
                row: p,
                col: 0,
            });
        }
        Ok(Builder::new(x, y, params).run())
    }

    /// Feature dimension.
    pub fn dims(&self) -> usize {
        self.dims
    }

    /// Number of leaves.
    pub fn n_leaves(&self) -> usize {
        self.nodes.iter().filter(|n| n.feature == LEAF).count()
    }

    /// Depth (a single leaf has depth 0). One pass over the nodes in index order (children
    /// come after their parent); bounded for any stored tree.
    pub fn depth(&self) -> usize {
        let mut depth = vec![0usize; self.nodes.len()];
        let mut max = 0;
        for i in 0..self.nodes.len() {
            let n = &self.nodes[i];
            if n.feature == LEAF {
                continue;
            }
            let d = depth[i] + 1;
            for c in [n.left as usize, n.right as usize] {
                if c > i && c < depth.len() {
                    depth[c] = d;
                    max = max.max(d);
                }
            }
        }
        max
    }

    /// Number of nodes (splits and leaves).
    pub fn n_nodes(&self) -> usize {
        self.nodes.len()
    }

    /// Checks a stored tree: at least one node; `dims > 0`; every split's feature below
    /// `dims`; every child index after its parent's and inside the node list, and each node
    /// the child of at most one parent (so the tree is acyclic and every walk ends); every
    /// threshold and value finite. The error names the field (`nodes[4].left`).
    ///
    /// ```
    /// # use wristemg_learn::{Matrix, RegressionTree, TreeParams};
    /// let x = Matrix::from_rows(&[[0.0], [1.0]]).unwrap();
    /// let t = RegressionTree::fit(&x, &[2.0, 4.0], TreeParams::default()).unwrap();
    /// assert!(t.check().is_ok());
    /// ```
    pub fn check(&self) -> Result<(), LearnError> {
        if self.dims == 0 {
            return Err(LearnError::invalid("dims", "0 input dimensions"));
        }
        if self.nodes.is_empty() {
            return Err(LearnError::invalid("nodes", "no nodes"));
        }
        let n = self.nodes.len();
        let mut has_parent = vec![false; n];
        for (i, node) in self.nodes.iter().enumerate() {
            if !node.value.is_finite() {
                return Err(LearnError::invalid(
                    format!("nodes[{i}].value"),
                    format!("{} is not a finite number", node.value),
                ));
            }
            if node.feature == LEAF {
                continue;
            }
            if node.feature as usize >= self.dims {
                return Err(LearnError::invalid(
                    format!("nodes[{i}].feature"),
                    format!(
                        "feature {} out of range (the tree has {} input dimensions)",
                        node.feature, self.dims
                    ),
                ));
            }
            if !node.threshold.is_finite() {
                return Err(LearnError::invalid(
                    format!("nodes[{i}].threshold"),
                    format!("{} is not a finite number", node.threshold),
                ));
            }
            for (side, c) in [("left", node.left), ("right", node.right)] {
                let c = c as usize;
                if c <= i || c >= n {
                    return Err(LearnError::invalid(
                        format!("nodes[{i}].{side}"),
                        format!(
                            "child {c} is not after its parent {i} and before the end ({n} \
                             nodes): the tree would loop or index past its nodes"
                        ),
                    ));
                }
                if std::mem::replace(&mut has_parent[c], true) {
                    return Err(LearnError::invalid(
                        format!("nodes[{i}].{side}"),
                        format!("node {c} is already the child of another node"),
                    ));
                }
            }
        }
        Ok(())
    }

    /// The number of training samples in the leaf `x` falls into (0 when the walk fails: see
    /// [`predict_one`](Self::predict_one)).
    pub fn leaf_samples(&self, x: &[f64]) -> usize {
        self.leaf_of(x)
            .and_then(|i| self.nodes.get(i))
            .map_or(0, |n| n.samples as usize)
    }

    /// The leaf `x` reaches, or `None` when `x` has a NaN at a split's feature, is shorter
    /// than that feature, or the stored tree is malformed (an index out of range, or no leaf
    /// within `nodes` steps: a cycle). At most `nodes` steps, whatever the tree holds.
    fn leaf_of(&self, x: &[f64]) -> Option<usize> {
        let mut i = 0;
        for _ in 0..self.nodes.len() {
            let n = self.nodes.get(i)?;
            if n.feature == LEAF {
                return Some(i);
            }
            let v = *x.get(n.feature as usize)?;
            if v.is_nan() {
                return None;
            }
            i = if v <= n.threshold {
                n.left as usize
            } else {
                n.right as usize
            };
        }
        None
    }

    /// Predicts one instance; no allocation, no scratch (the real-time path).
    ///
    /// Never panics and never loops: NaN when there is no answer (a NaN at a visited split
    /// feature, an `x` shorter than the features the walk visits, or a malformed stored tree
    /// that [`check`](Self::check) would refuse). Infinite values are ordered as usual.
    pub fn predict_one(&self, x: &[f64]) -> f64 {
        self.leaf_of(x)
            .and_then(|i| self.nodes.get(i))
            .map_or(f64::NAN, |n| n.value)
    }

    /// Predicts every row.
    ///
    /// # Panics
    /// If `x.cols != dims()`.
    ///
    /// ```
    /// # use wristemg_learn::{Matrix, RegressionTree, TreeParams};
    /// let x = Matrix::from_rows(&[[0.0], [1.0]]).unwrap();
    /// let t = RegressionTree::fit(&x, &[2.0, 4.0], TreeParams::default()).unwrap();
    /// assert_eq!(t.predict(&x), vec![3.0, 3.0]); // too few samples to split
    /// ```
    pub fn predict(&self, x: &Matrix) -> Vec<f64> {
        assert_eq!(x.cols, self.dims, "tree: column count differs from fit");
        x.iter_rows().map(|r| self.predict_one(r)).collect()
    }
}

/// One presorted entry: the rank of the feature value and the sample index.
///
/// The value itself is not carried: the scan only asks whether two neighbours in a sorted
/// list are equal, which their dense ranks answer (equal values under `==` share a rank, so
/// -0.0 and 0.0 do), and the partition knows each side by position. The value is read from
/// the matrix, by the entry's index, only when a candidate becomes the best split. Nor is
/// the target: the scan reads it from the targets by index, a load whose address is known
/// well ahead of the sum that waits on it. 8 bytes instead of 24 (a value, a target and an
/// index padded): the fit's two buffers of `n` entries per feature were most of a force
/// study's peak memory (docs/PERFORMANCE.md, tenth round).
#[derive(Clone, Copy)]
struct Entry {
    rank: u32,
    idx: u32,
}

/// Fitting state: one sorted entry list per feature, in two buffers.
///
/// A node's entries live in one of the two buffers (`sorted[b]`, at the node's range in
/// every feature's list); splitting it partitions them stably into the same range of the
/// other buffer, where its children find them. So no list is copied back after a split,
/// and every node's lists hold exactly what a single buffer partitioned in place would.
struct Builder<'a> {
    n: usize,
    /// The targets, by sample index.
    y: &'a [f64],
    d: usize,
    params: TreeParams,
    /// `sorted[b][j * n .. (j + 1) * n]`: within each node's range (in the buffer the node
    /// lives in), the node's samples ordered by feature `j` (ties by sample index).
    sorted: [Vec<Entry>; 2],
    /// The features, for the two values around a new best split.
    x: &'a Matrix,
    goes_left: Vec<bool>,
    /// `recip[m] = 1 / m` for `m` in `1..=n` (`recip[0]` unused), for the split scan's
    /// bound.
    recip: Vec<f64>,
    /// The split scan's running sums of one list (`n` slots, reused).
    prefix: Vec<f64>,
    nodes: Vec<TreeNode>,
}

/// A key whose unsigned order is `f64::total_cmp`'s: the sign bit flipped for positive
/// values, every bit flipped for negative ones (as `total_cmp` does on the signed integer).
fn total_order_key(x: f64) -> u64 {
    let b = x.to_bits();
    if b >> 63 == 1 { !b } else { b | 1 << 63 }
}

/// Sorts `(key, index)` pairs, given in index order, by key and then index.
///
/// A stable radix sort on the key's upper 32 bits (4 byte passes where the whole key took 8,
/// `radsort` skipping none of them on PCA scores), then each run of equal upper halves
/// sorted stably by the whole key: the same order as a stable sort by the whole key.
/// Runs are short on continuous features (the upper half holds the sign, the exponent and
/// 20 bits of the mantissa); a feature with many equal values gives runs whose whole keys
/// are equal, which the check below passes over without sorting.
fn sort_keys(keys: &mut [(u64, u32)]) {
    radsort::sort_by_key(keys, |k| (k.0 >> 32) as u32);
    let mut start = 0;
    while start < keys.len() {
        let hi = keys[start].0 >> 32;
        let mut end = start + 1;
        let mut sorted = true;
        while end < keys.len() && keys[end].0 >> 32 == hi {
            sorted &= keys[end - 1].0 <= keys[end].0;
            end += 1;
        }
        if !sorted {
            keys[start..end].sort_by_key(|k| k.0);
        }
        start = end;
    }
}

/// The value of a [`total_order_key`].
fn from_total_order_key(k: u64) -> f64 {
    f64::from_bits(if k >> 63 == 1 { k & !(1 << 63) } else { !k })
}

impl<'a> Builder<'a> {
    fn new(x: &'a Matrix, y: &'a [f64], params: TreeParams) -> Self {
        let (n, d) = (x.rows, x.cols);
        let mut sorted = Vec::with_capacity(n * d);
        // Each column ordered by (value in `total_cmp`'s order, sample index): a stable
        // radix sort of the keys, which start in index order, gives exactly that order
        // (`fit` checks `n < u32::MAX`). It replaced an unstable sort of packed
        // `key << 32 | index` values (the same order): criterion `tree_fit` (below). The
        // sort itself is in two steps ([`sort_keys`]).
        let mut keys: Vec<(u64, u32)> = Vec::with_capacity(n);
        for j in 0..d {
            keys.clear();
            keys.extend((0..n).map(|i| (total_order_key(x.data[i * d + j]), i as u32)));
            sort_keys(&mut keys);
            // Dense ranks: a new rank wherever the sorted value changes under `==` (which
            // is where the scan may place a threshold). Ranks stay below `n < u32::MAX`.
            let mut rank = 0u32;
            let mut prev = f64::NAN;
            // The value from its key, read in order, not from the matrix at a random row
            // (that load's latency was most of this loop).
            for (k, &(key, i)) in keys.iter().enumerate() {
                let v = from_total_order_key(key);
                if k > 0 && v != prev {
                    rank += 1;
                }
                prev = v;
                sorted.push(Entry { rank, idx: i });
            }
        }
        let other = sorted.clone();
        Self {
            n,
            d,
            y,
            params,
            sorted: [sorted, other],
            x,
            goes_left: vec![false; n],
            recip: (0..=n).map(|m| 1.0 / m as f64).collect(),
            prefix: vec![0.0; n],
            nodes: Vec::new(),
        }
    }

    fn run(mut self) -> RegressionTree {
        // (node id, buffer, start, end, depth); children are filled when popped.
        let mut stack = vec![(0u32, 0usize, 0usize, self.n, 0usize)];
        self.nodes.push(self.leaf_node(0, 0, self.n));
        while let Some((id, b, start, end, depth)) = stack.pop() {
            let Some(split) = self.best_split(b, start, end, depth) else {
                continue;
            };
            // Children that will never be split need only feature 0's list (their means are
            // summed in its order): the other lists are not partitioned for them.
            let n_right = end - start - split.n_left;
            let lists = if self.splittable(split.n_left, depth + 1)
                || self.splittable(n_right, depth + 1)
            {
                self.d
            } else {
                1
            };
            self.partition(b, start, end, &split, lists);
            // The children's lists are now in the other buffer.
            let c = 1 - b;
            let mid = start + split.n_left;
            let left = self.nodes.len() as u32;
            self.nodes.push(self.leaf_node(c, start, mid));
            let right = self.nodes.len() as u32;
            self.nodes.push(self.leaf_node(c, mid, end));
            let node = &mut self.nodes[id as usize];
            node.feature = split.feature as u32;
            node.threshold = split.threshold;
            node.left = left;
            node.right = right;
            stack.push((right, c, mid, end, depth + 1));
            stack.push((left, c, start, mid, depth + 1));
        }
        RegressionTree {
            dims: self.d,
            nodes: self.nodes,
        }
    }

    /// The targets of a node living in buffer `b` (in feature 0's order; `fit` guarantees a
    /// feature exists).
    fn targets(&self, b: usize, start: usize, end: usize) -> impl Iterator<Item = f64> + '_ {
        self.sorted[b][start..end]
            .iter()
            .map(|e| self.y[e.idx as usize])
    }

    fn leaf_node(&self, b: usize, start: usize, end: usize) -> TreeNode {
        let sum: f64 = self.targets(b, start, end).sum();
        TreeNode {
            feature: LEAF,
            threshold: 0.0,
            left: 0,
            right: 0,
            value: sum / (end - start) as f64,
            samples: (end - start) as u32,
        }
    }

    /// Whether a node of `n_node` samples at `depth` may be split at all (else it is a leaf
    /// whatever its samples).
    fn splittable(&self, n_node: usize, depth: usize) -> bool {
        let p = &self.params;
        !(p.max_depth.is_some_and(|m| depth >= m)
            || n_node < p.min_samples_split
            || n_node < 2 * p.min_samples_leaf)
    }

    fn best_split(&mut self, b: usize, start: usize, end: usize, depth: usize) -> Option<Split> {
        let n_node = end - start;
        let p = &self.params;
        if !self.splittable(n_node, depth) {
            return None;
        }
        let (mut lo, mut hi, mut sum) = (f64::INFINITY, f64::NEG_INFINITY, 0.0);
        for v in self.targets(b, start, end) {
            lo = lo.min(v);
            hi = hi.max(v);
            sum += v;
        }
        if lo == hi {
            return None;
        }
        let mean = sum / n_node as f64;
        // Centred node total (near zero, but not exactly, after rounding).
        let total: f64 = self.targets(b, start, end).map(|v| v - mean).sum();
        let leaf = p.min_samples_leaf;
        let y = self.y;
        let mut best: Option<Split> = None;
        // Candidate positions `leaf - 1 .. n_node - leaf` (both children keep `leaf`).
        let cands = n_node + 1 - 2 * leaf;
        // The buffer is taken out of `self` for the scan (and put back below), so that the
        // candidate test can borrow `self` while it is written.
        let mut buf = std::mem::take(&mut self.prefix);
        let prefix = &mut buf[..cands];
        let recip = &self.recip;
        for j in 0..self.d {
            let list = &self.sorted[b][j * self.n + start..j * self.n + end];
            if list[0].rank == list[n_node - 1].rank {
                continue; // constant in this node: no threshold
            }
            // First pass: the running sum of the centred targets at every candidate, added
            // one by one in the list's order (the sums the scan has always used). This chain
            // of additions is the scan's floor; the checks of the second pass no longer sit
            // inside it.
            let mut sl = 0.0;
            // Samples before position `leaf - 1` can never end a valid left child.
            for e in &list[..leaf - 1] {
                sl += y[e.idx as usize] - mean;
            }
            for (p, e) in prefix.iter_mut().zip(&list[leaf - 1..n_node - leaf]) {
                sl += y[e.idx as usize] - mean;
                *p = sl;
            }
            // Second pass: four candidates at a time are dropped when none can beat the
            // best so far (the test of `cand` below, with the same operations in each
            // lane). The best only grows during the scan, so a group compared with an
            // earlier best keeps every candidate the one-by-one test keeps; `cand` then
            // tests each of them again against the current best, in order. So the same
            // candidates are computed exactly, in the same order, as by one loop.
            let mut k = 0;
            while k + 4 <= cands {
                if let Some(bs) = &best {
                    let slv = f64x4::from(<[f64; 4]>::try_from(&prefix[k..k + 4]).unwrap());
                    let srv = f64x4::splat(total) - slv;
                    let rl = &recip[leaf + k..leaf + k + 4];
                    let rr = &recip[n_node - leaf - k - 3..=n_node - leaf - k];
                    let rlv = f64x4::from([rl[0], rl[1], rl[2], rl[3]]);
                    let rrv = f64x4::from([rr[3], rr[2], rr[1], rr[0]]);
                    let approx = (slv * slv) * rlv + (srv * srv) * rrv;
                    let bound = approx * f64x4::splat(1.0 + 1e-12) + f64x4::splat(1e-300);
                    if bound.simd_lt(f64x4::splat(bs.proxy)).all() {
                        k += 4;
                        continue;
                    }
                }
                for (kk, &sl) in prefix[k..k + 4].iter().enumerate() {
                    self.cand(&mut best, j, list, k + kk, sl, total, n_node);
                }
                k += 4;
            }
            for (kk, &sl) in prefix[k..].iter().enumerate() {
                self.cand(&mut best, j, list, k + kk, sl, total, n_node);
            }
        }
        self.prefix = buf;
        best
    }

    /// Tests the candidate at position `leaf - 1 + k` of feature `j`'s `list` (running sum
    /// `sl`) against `best`, and makes it the best when its proxy is higher.
    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    fn cand(
        &self,
        best: &mut Option<Split>,
        j: usize,
        list: &[Entry],
        k: usize,
        sl: f64,
        total: f64,
        n_node: usize,
    ) {
        let leaf = self.params.min_samples_leaf;
        let pos = leaf - 1 + k;
        let (ra, rb) = (list[pos].rank, list[pos + 1].rank);
        if rb == ra {
            return;
        }
        let nl = pos + 1;
        let nr = n_node - nl;
        let sr = total - sl;
        let (sl2, sr2) = (sl * sl, sr * sr);
        // A candidate that cannot beat the best so far is dropped without the two
        // divisions: with the stored reciprocals the sum is within a few units in the last
        // place of the divided one (both terms are non-negative), far inside the relative
        // margin of 1e-12; the absolute 1e-300 covers results too small for a relative
        // bound (subnormal). So `approx * (1 + 1e-12) + 1e-300 < best` proves
        // `proxy < best`, and every candidate that could win (or tie) is computed exactly
        // as documented. A NaN anywhere fails the test and goes the exact way.
        if let Some(bs) = best {
            let approx = sl2 * self.recip[nl] + sr2 * self.recip[nr];
            if approx * (1.0 + 1e-12) + 1e-300 < bs.proxy {
                return;
            }
        }
        let proxy = sl2 / nl as f64 + sr2 / nr as f64;
        if best.as_ref().is_none_or(|bs| proxy > bs.proxy) {
            // The two values around the threshold, from the matrix (a rare read: only a new
            // best needs them).
            let value = |e: Entry| self.x.data[e.idx as usize * self.d + j];
            let (a, b) = (value(list[pos]), value(list[pos + 1]));
            let mut t = a / 2.0 + b / 2.0;
            if t >= b || !t.is_finite() {
                t = a;
            }
            *best = Some(Split {
                feature: j,
                threshold: t,
                n_left: nl,
                proxy,
            });
        }
    }

    /// Stable partition of the first `lists` features' lists in `start..end` of buffer `b`
    /// into left | right, written to the same range of the other buffer.
    fn partition(&mut self, b: usize, start: usize, end: usize, split: &Split, lists: usize) {
        let n = self.n;
        let f = split.feature;
        let [b0, b1] = &mut self.sorted;
        let (src, dst) = if b == 0 { (b0, b1) } else { (b1, b0) };
        // In the split feature's sorted list the first `n_left` entries go left: the
        // threshold lies in `[a, b)`, between the values at positions `n_left - 1` and
        // `n_left` (see `best_split`), so `x <= threshold` holds exactly for them.
        let n_left = split.n_left;
        for (k, e) in src[f * n + start..f * n + end].iter().enumerate() {
            self.goes_left[e.idx as usize] = k < n_left;
        }
        for j in 0..lists {
            let from = &src[j * n + start..j * n + end];
            let to = &mut dst[j * n + start..j * n + end];
            let (mut l, mut r) = (0, n_left);
            // Without a branch on the side: the side is as good as random in every list
            // but the split feature's, so a branch was mispredicted about half the time
            // (perf: the partition was over half of the tree fit on the grip-force study).
            for e in from {
                let left = self.goes_left[e.idx as usize];
                let at = if left { l } else { r };
                to[at] = *e;
                l += usize::from(left);
                r += usize::from(!left);
            }
            debug_assert_eq!(l, n_left);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::{from_total_order_key, total_order_key};

    #[test]
    fn a_value_comes_back_from_its_key_bit_for_bit_and_keys_sort_as_total_cmp() {
        let vals = [
            f64::NEG_INFINITY,
            -1e300,
            -1.5,
            -f64::MIN_POSITIVE,
            -5e-324,
            -0.0,
            0.0,
            5e-324,
            f64::MIN_POSITIVE,
            1.0,
            2.5e10,
            f64::MAX,
            f64::INFINITY,
        ];
        for w in vals.windows(2) {
            assert!(total_order_key(w[0]) < total_order_key(w[1]), "{w:?}");
        }
        for &v in &vals {
            assert_eq!(
                from_total_order_key(total_order_key(v)).to_bits(),
                v.to_bits()
            );
        }
        let nan = f64::from_bits(0x7ff8_0000_0000_0001);
        assert_eq!(
            from_total_order_key(total_order_key(nan)).to_bits(),
            nan.to_bits()
        );
    }
}
