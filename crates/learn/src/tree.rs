//! CART regression tree with squared-error splits.

use crate::{LearnError, Matrix};
use serde::{Deserialize, Serialize};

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

/// One presorted entry: the feature value, the target and the sample index, kept together
/// so that the split scan reads memory sequentially.
#[derive(Clone, Copy)]
struct Entry {
    x: f64,
    y: f64,
    idx: u32,
}

/// Fitting state: one sorted entry list per feature.
struct Builder {
    n: usize,
    d: usize,
    params: TreeParams,
    /// `sorted[j * n .. (j + 1) * n]`: within each node's range, the node's samples ordered
    /// by feature `j` (ties by sample index).
    sorted: Vec<Entry>,
    goes_left: Vec<bool>,
    tmp: Vec<Entry>,
    nodes: Vec<TreeNode>,
}

impl Builder {
    fn new(x: &Matrix, y: &[f64], params: TreeParams) -> Self {
        let (n, d) = (x.rows, x.cols);
        let mut sorted = Vec::with_capacity(n * d);
        for j in 0..d {
            let mut col: Vec<Entry> = (0..n)
                .map(|i| Entry {
                    x: x.data[i * d + j],
                    y: y[i],
                    idx: i as u32,
                })
                .collect();
            col.sort_by(|a, b| a.x.total_cmp(&b.x).then(a.idx.cmp(&b.idx)));
            sorted.extend_from_slice(&col);
        }
        Self {
            n,
            d,
            params,
            sorted,
            goes_left: vec![false; n],
            tmp: vec![
                Entry {
                    x: 0.0,
                    y: 0.0,
                    idx: 0
                };
                n
            ],
            nodes: Vec::new(),
        }
    }

    fn run(mut self) -> RegressionTree {
        // (node id, start, end, depth); children are filled when popped.
        let mut stack = vec![(0u32, 0usize, self.n, 0usize)];
        self.nodes.push(self.leaf_node(0, self.n));
        while let Some((id, start, end, depth)) = stack.pop() {
            let Some(split) = self.best_split(start, end, depth) else {
                continue;
            };
            self.partition(start, end, &split);
            let mid = start + split.n_left;
            let left = self.nodes.len() as u32;
            self.nodes.push(self.leaf_node(start, mid));
            let right = self.nodes.len() as u32;
            self.nodes.push(self.leaf_node(mid, end));
            let node = &mut self.nodes[id as usize];
            node.feature = split.feature as u32;
            node.threshold = split.threshold;
            node.left = left;
            node.right = right;
            stack.push((right, mid, end, depth + 1));
            stack.push((left, start, mid, depth + 1));
        }
        RegressionTree {
            dims: self.d,
            nodes: self.nodes,
        }
    }

    /// The targets of a node (in feature 0's order; `fit` guarantees a feature exists).
    fn targets(&self, start: usize, end: usize) -> impl Iterator<Item = f64> + '_ {
        self.sorted[start..end].iter().map(|e| e.y)
    }

    fn leaf_node(&self, start: usize, end: usize) -> TreeNode {
        let sum: f64 = self.targets(start, end).sum();
        TreeNode {
            feature: LEAF,
            threshold: 0.0,
            left: 0,
            right: 0,
            value: sum / (end - start) as f64,
            samples: (end - start) as u32,
        }
    }

    fn best_split(&self, start: usize, end: usize, depth: usize) -> Option<Split> {
        let n_node = end - start;
        let p = &self.params;
        if p.max_depth.is_some_and(|m| depth >= m)
            || n_node < p.min_samples_split
            || n_node < 2 * p.min_samples_leaf
        {
            return None;
        }
        let (mut lo, mut hi, mut sum) = (f64::INFINITY, f64::NEG_INFINITY, 0.0);
        for v in self.targets(start, end) {
            lo = lo.min(v);
            hi = hi.max(v);
            sum += v;
        }
        if lo == hi {
            return None;
        }
        let mean = sum / n_node as f64;
        // Centred node total (near zero, but not exactly, after rounding).
        let total: f64 = self.targets(start, end).map(|v| v - mean).sum();
        let leaf = p.min_samples_leaf;
        let mut best: Option<Split> = None;
        for j in 0..self.d {
            let list = &self.sorted[j * self.n + start..j * self.n + end];
            if list[0].x == list[n_node - 1].x {
                continue; // constant in this node: no threshold
            }
            let mut sl = 0.0;
            // Samples before position `leaf - 1` can never end a valid left child.
            for e in &list[..leaf - 1] {
                sl += e.y - mean;
            }
            for pos in leaf - 1..n_node - leaf {
                let e = list[pos];
                sl += e.y - mean;
                let (a, b) = (e.x, list[pos + 1].x);
                if b <= a {
                    continue;
                }
                let nl = pos + 1;
                let nr = n_node - nl;
                let sr = total - sl;
                let proxy = sl * sl / nl as f64 + sr * sr / nr as f64;
                if best.as_ref().is_none_or(|bs| proxy > bs.proxy) {
                    let mut t = a / 2.0 + b / 2.0;
                    if t >= b || !t.is_finite() {
                        t = a;
                    }
                    best = Some(Split {
                        feature: j,
                        threshold: t,
                        n_left: nl,
                        proxy,
                    });
                }
            }
        }
        best
    }

    /// Stable partition of every feature's list in `start..end` into left | right.
    fn partition(&mut self, start: usize, end: usize, split: &Split) {
        let n = self.n;
        let f = split.feature;
        for e in &self.sorted[f * n + start..f * n + end] {
            self.goes_left[e.idx as usize] = e.x <= split.threshold;
        }
        let m = end - start;
        let n_left = split.n_left;
        for j in 0..self.d {
            let range = &mut self.sorted[j * n + start..j * n + end];
            let tmp = &mut self.tmp[..m];
            let (mut l, mut r) = (0, n_left);
            for e in range.iter() {
                if self.goes_left[e.idx as usize] {
                    tmp[l] = *e;
                    l += 1;
                } else {
                    tmp[r] = *e;
                    r += 1;
                }
            }
            debug_assert_eq!(l, n_left);
            range.copy_from_slice(tmp);
        }
    }
}
