//! K-nearest-neighbour classification (Euclidean, uniform vote).
//!
//! (Over 600 lines on purpose: the classifier, its stored form and its three exact searches
//! (scan, kd-tree, the single-precision screen's dispatch) must agree on one tie rule, kept
//! here beside the tests that check they do.)

use crate::neighbours::{dist2, dist2_bounded, offer};
use crate::screen::{Screen, ScreenKernel, ScreenScratch};
use crate::{LearnError, Matrix};
#[cfg(feature = "parallel")]
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// How neighbours are searched. Every algorithm returns exactly the same neighbours.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
pub enum KnnAlgorithm {
    /// Pick at fit time: a kd-tree up to [`KDTREE_MAX_DIMS`] dimensions, the screen above.
    #[default]
    Auto,
    /// Scan every training instance in order of its first coordinate, abandoning a distance
    /// as soon as its partial sum exceeds the current k-th best.
    Brute,
    /// A kd-tree (median splits on the widest dimension, buckets of [`KDTREE_LEAF`]).
    KdTree,
    /// Every training instance screened in single precision, eight at a time, with exact
    /// distances for those the screen cannot rule out (module `screen`: the error bound that
    /// keeps it exact). Falls back to [`KnnAlgorithm::Brute`] for training sets with
    /// coordinates beyond 1e15, and to a plain scan for such queries.
    Screen,
}

/// Largest dimension for which [`KnnAlgorithm::Auto`] builds a kd-tree (the screen above).
///
/// Measured by the timing test that `benches/knn.rs` (group `knn_query`, the same grid)
/// replaces (release, k = 10, 6 Gaussian clusters, 1500 queries in random order, this 2-core
/// machine), us per query for kd-tree / screen: at n = 3000,
/// 3.9 / 5.1, 8.6 / 10.9, 26.1 / 13.7, 40.1 / 8.8 and 118.9 / 22.3 for 3 / 5 / 8 / 12 / 30
/// dimensions; at n = 20000, 4.4 / 23.4, 29.2 / 43.0, 68.2 / 66.4, 234.4 / 57.1 and
/// 720.6 / 118.9. The tree wins up to 5 dimensions and loses from 8, so the cut sits between.
/// (The scan pruned by the first coordinate lost to both everywhere.)
pub const KDTREE_MAX_DIMS: usize = 6;

/// Training instances per kd-tree leaf.
pub const KDTREE_LEAF: usize = 16;

/// KNN hyperparameters.
///
/// ```
/// use wristemg_learn::{KnnParams, KnnAlgorithm};
/// let p = KnnParams::default();
/// assert_eq!((p.k, p.algorithm), (10, KnnAlgorithm::Auto));
/// ```
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct KnnParams {
    /// Number of neighbours (the paper's 10).
    pub k: usize,
    /// Search algorithm.
    pub algorithm: KnnAlgorithm,
}

impl Default for KnnParams {
    fn default() -> Self {
        Self {
            k: 10,
            algorithm: KnnAlgorithm::Auto,
        }
    }
}

/// One prediction: the winning class and its share of the k votes.
///
/// A query with no answer (a NaN or infinite coordinate, the wrong length, or a scratch from
/// another model) gives class 0 with share 0: check [`KnnPrediction::is_answer`] before
/// using the class.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct KnnPrediction {
    /// The class code.
    pub class: u8,
    /// Votes for `class` divided by k, in `(0, 1]`; 0 when there is no answer.
    pub share: f64,
}

impl KnnPrediction {
    /// The "no answer" prediction.
    pub const NONE: KnnPrediction = KnnPrediction {
        class: 0,
        share: 0.0,
    };

    /// True when neighbours were found and voted (share above 0).
    pub fn is_answer(&self) -> bool {
        self.share > 0.0
    }
}

/// Largest `n_classes` a classifier can hold: labels are `u8` codes.
const MAX_CLASSES: usize = 256;

/// Per-caller scratch for allocation-free prediction, made by [`Knn::scratch`].
///
/// Size: `k` (distance, index) pairs (16 bytes each), one `u32` vote counter per class
/// (`max class code + 1`) and `dims` `f64` cell offsets for the kd-tree: for k = 10,
/// 6 classes and 30 dimensions, 424 bytes plus three `Vec` headers.
#[derive(Debug, Clone)]
pub struct KnnScratch {
    best: Vec<(f64, u32)>,
    votes: Vec<u32>,
    offsets: Vec<f64>,
    /// The previous query's neighbours (training indices; `u32::MAX` = none). A search first
    /// scores these against the new query: consecutive EMG windows are close, so this gives
    /// a tight k-th distance before the search starts and lets it prune far more. The result
    /// stays exact: these are real training points with their true distances, and the search
    /// skips indices already held.
    warm: Vec<u32>,
    /// The screen's single-precision query (empty for the other searches).
    screen: Option<ScreenScratch>,
}

impl KnnScratch {
    /// The k nearest neighbours found by the last search, nearest first, as
    /// (squared distance, training index).
    pub fn neighbours(&self) -> &[(f64, u32)] {
        &self.best
    }
}

#[derive(Debug, Clone, PartialEq)]
enum Node {
    Split {
        dim: u32,
        value: f64,
        left: u32,
        right: u32,
    },
    /// Points `start..end` of the tree's permuted copy.
    Leaf { start: u32, end: u32 },
}

#[derive(Debug, Clone, PartialEq)]
struct KdTree {
    nodes: Vec<Node>,
    /// Training rows in leaf order (row-major, `dims` wide), for cache locality.
    points: Vec<f64>,
    /// Original training index of each permuted row.
    index: Vec<u32>,
}

/// A fitted KNN classifier: Euclidean distance, k neighbours, one vote each.
///
/// # Tie rules
/// - Distance ties: neighbours are ordered by (squared distance, training index), so among
///   equidistant instances the one with the smaller training index is taken first. The
///   order is total and every search algorithm uses the same float summation order, so the
///   kd-tree and the scan return identical neighbours, duplicates included.
/// - Vote ties: the class with the most votes wins; among equal counts the smallest class
///   code (scikit-learn's `mode`).
///
/// Not for: very high dimensions with the kd-tree (use [`KnnAlgorithm::Brute`], which
/// `Auto` does above [`KDTREE_MAX_DIMS`]), distance weighting, or features on different
/// scales (standardise first).
///
/// ```
/// use wristemg_learn::{Knn, KnnParams, Matrix};
/// let x = Matrix::from_rows(&[[0.0], [0.1], [0.2], [5.0], [5.1]]).unwrap();
/// let knn = Knn::fit(&x, &[0, 0, 0, 1, 1], KnnParams { k: 3, ..KnnParams::default() }).unwrap();
/// let mut s = knn.scratch();
/// let p = knn.predict_into(&[4.9], &mut s);
/// assert_eq!(p.class, 1);
/// assert!((p.share - 2.0 / 3.0).abs() < 1e-12);
/// ```
///
/// # Serialised form
/// The parameters, the training set and its labels. The search index is rebuilt from them
/// when the classifier is read (milliseconds for thousands of points), so files do not depend
/// on the index's layout; fields of older files' stored indices (`tree`, `scan_order`,
/// `scan_key`) are ignored.
#[derive(Debug, Clone, Deserialize)]
#[serde(try_from = "KnnFile")]
pub struct Knn {
    k: usize,
    dims: usize,
    n_classes: usize,
    algorithm: KnnAlgorithm,
    train: Matrix,
    labels: Vec<u8>,
    train_form: TrainForm,
    index: Index,
}

/// How a [`Knn`]'s training set is written (`train.data`); reading takes either.
///
/// The choice is kept with the classifier: a fitted one writes [`TrainForm::Packed`], a read
/// one writes what it was read from, so a file read and written again is the same bytes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum TrainForm {
    /// One JSON number (shortest round-trip decimal) per value, row after row (model files
    /// up to version 4).
    Decimal,
    /// One base64 string per row, of the row's little-endian `f64` bytes
    /// ([`crate::packed`]): exact, about 10.7 characters per value instead of about 19, and
    /// several times faster to write and read (model files from version 5).
    #[default]
    Packed,
}

/// The search structure, derived from the training set at fit or load time.
#[derive(Debug, Clone)]
enum Index {
    KdTree(KdTree),
    Screen(Screen),
    /// For the scan: training indices sorted by their first coordinate, and those
    /// coordinates. The scan walks outwards from the query's first coordinate and stops once
    /// that coordinate alone puts every remaining point beyond the k-th best distance. With
    /// PCA scores, the first coordinate carries the most variance, so this prunes most of
    /// the set; it cut the study's KNN time several-fold on the simulated cohort (perf).
    Scan {
        order: Vec<u32>,
        key: Vec<f64>,
    },
}

/// [`Knn`] as read: everything but the index.
#[derive(Deserialize)]
struct KnnFile {
    k: usize,
    dims: usize,
    n_classes: usize,
    #[serde(default)]
    algorithm: KnnAlgorithm,
    train: crate::packed::StoredMatrix,
    labels: Vec<u8>,
}

/// Written field by field from the classifier (no copy of the training set), in
/// `KnnFile`'s order: `k`, `dims`, `n_classes`, `algorithm`, `train`, `labels`; `train`
/// in the classifier's [`TrainForm`]. In [`TrainForm::Decimal`] these are the bytes the
/// derived serialisation of earlier builds wrote.
impl Serialize for Knn {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        use serde::ser::SerializeStruct;
        let mut st = s.serialize_struct("KnnFile", 6)?;
        st.serialize_field("k", &self.k)?;
        st.serialize_field("dims", &self.dims)?;
        st.serialize_field("n_classes", &self.n_classes)?;
        st.serialize_field("algorithm", &self.algorithm)?;
        match self.train_form {
            TrainForm::Decimal => st.serialize_field("train", &self.train)?,
            TrainForm::Packed => {
                st.serialize_field("train", &crate::packed::PackedMatrix(&self.train))?;
            }
        }
        st.serialize_field("labels", &self.labels)?;
        st.end()
    }
}

impl TryFrom<KnnFile> for Knn {
    type Error = LearnError;
    fn try_from(f: KnnFile) -> Result<Self, LearnError> {
        let train_form = f.train.form;
        let train = f.train.matrix;
        if train.cols != f.dims {
            return Err(LearnError::invalid(
                "train.cols",
                format!("{} columns, but dims is {}", train.cols, f.dims),
            ));
        }
        if f.n_classes == 0 || f.n_classes > MAX_CLASSES {
            return Err(LearnError::invalid(
                "n_classes",
                format!("{} classes (expected 1 to {MAX_CLASSES})", f.n_classes),
            ));
        }
        if f.k == 0 || f.k > train.rows {
            return Err(LearnError::invalid(
                "k",
                format!(
                    "{} neighbours, but the training set has {} instances",
                    f.k, train.rows
                ),
            ));
        }
        if f.labels.len() != train.rows {
            return Err(LearnError::invalid(
                "labels",
                format!(
                    "{} labels for {} training instances",
                    f.labels.len(),
                    train.rows
                ),
            ));
        }
        if let Some(i) = f.labels.iter().position(|&l| l as usize >= f.n_classes) {
            return Err(LearnError::invalid(
                format!("labels[{i}]"),
                format!(
                    "class {} is not below n_classes = {}",
                    f.labels[i], f.n_classes
                ),
            ));
        }
        if let Some(p) = train.data.iter().position(|v| !v.is_finite()) {
            let c = train.cols.max(1);
            return Err(LearnError::invalid(
                format!("train.data[{p}]"),
                format!(
                    "{} is not a finite number (row {}, column {})",
                    train.data[p],
                    p / c,
                    p % c
                ),
            ));
        }
        let knn = Knn::fit_owned(
            train,
            f.labels,
            KnnParams {
                k: f.k,
                algorithm: f.algorithm,
            },
        )?;
        if knn.n_classes > f.n_classes {
            return Err(LearnError::InvalidParam {
                name: "knn n_classes",
                value: f.n_classes.to_string(),
                expected: "more than the largest label",
            });
        }
        Ok(Self {
            n_classes: f.n_classes,
            train_form,
            ..knn
        })
    }
}

/// Equal when the parameters and training data are: the index is a function of them.
impl PartialEq for Knn {
    fn eq(&self, o: &Self) -> bool {
        (
            self.k,
            self.dims,
            self.n_classes,
            self.algorithm,
            &self.train,
            &self.labels,
        ) == (o.k, o.dims, o.n_classes, o.algorithm, &o.train, &o.labels)
    }
}

impl KdTree {
    fn build(x: &Matrix) -> Self {
        let d = x.cols;
        let mut idx: Vec<u32> = (0..x.rows as u32).collect();
        let mut nodes = Vec::new();
        Self::build_node(x, &mut idx, 0, &mut nodes);
        let mut points = Vec::with_capacity(x.data.len());
        for &i in &idx {
            points.extend_from_slice(&x.data[i as usize * d..(i as usize + 1) * d]);
        }
        Self {
            nodes,
            points,
            index: idx,
        }
    }

    /// Builds the subtree over `idx` (positions `offset..offset+idx.len()`), returns its id.
    fn build_node(x: &Matrix, idx: &mut [u32], offset: usize, nodes: &mut Vec<Node>) -> u32 {
        let id = nodes.len() as u32;
        let n = idx.len();
        let leaf = Node::Leaf {
            start: offset as u32,
            end: (offset + n) as u32,
        };
        if n <= KDTREE_LEAF {
            nodes.push(leaf);
            return id;
        }
        // Split the widest dimension at its median.
        let d = x.cols;
        let mut best_dim = 0;
        let mut best_spread = -1.0;
        for j in 0..d {
            let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
            for &i in idx.iter() {
                let v = x.data[i as usize * d + j];
                lo = lo.min(v);
                hi = hi.max(v);
            }
            if hi - lo > best_spread {
                best_spread = hi - lo;
                best_dim = j;
            }
        }
        if best_spread <= 0.0 {
            // All points identical: nothing to split.
            nodes.push(leaf);
            return id;
        }
        let mid = n / 2;
        let key = |i: &u32| x.data[*i as usize * d + best_dim];
        idx.select_nth_unstable_by(mid, |a, b| key(a).total_cmp(&key(b)));
        let value = key(&idx[mid]);
        nodes.push(Node::Split {
            dim: best_dim as u32,
            value,
            left: 0,
            right: 0,
        });
        // Left holds values <= value, right values >= value (select_nth's guarantee).
        let (l, r) = idx.split_at_mut(mid);
        let left = Self::build_node(x, l, offset, nodes);
        let right = Self::build_node(x, r, offset + mid, nodes);
        if let Node::Split {
            left: lref,
            right: rref,
            ..
        } = &mut nodes[id as usize]
        {
            *lref = left;
            *rref = right;
        }
        id
    }

    fn depth(&self, node: u32) -> usize {
        match self.nodes[node as usize] {
            Node::Leaf { .. } => 1,
            Node::Split { left, right, .. } => 1 + self.depth(left).max(self.depth(right)),
        }
    }

    fn search(&self, node: u32, q: &[f64], off: &mut [f64], best: &mut [(f64, u32)]) {
        let d = q.len();
        match self.nodes[node as usize] {
            Node::Leaf { start, end } => {
                for p in start as usize..end as usize {
                    let limit = best[best.len() - 1].0;
                    if let Some(dd) = dist2_bounded(q, &self.points[p * d..(p + 1) * d], limit) {
                        offer(best, dd, self.index[p]);
                    }
                }
            }
            Node::Split {
                dim,
                value,
                left,
                right,
            } => {
                let j = dim as usize;
                let qj = q[j];
                let (near, far, gap) = if qj <= value {
                    (left, right, value - qj)
                } else {
                    (right, left, qj - value)
                };
                self.search(near, q, off, best);
                let old = off[j];
                off[j] = old.max(gap);
                // Lower bound on the distance to any point of the far cell, summed in
                // dimension order like dist2, so it never exceeds a true distance.
                let mut bound = 0.0;
                for o in off.iter() {
                    bound += o * o;
                }
                if bound <= best[best.len() - 1].0 {
                    self.search(far, q, off, best);
                }
                off[j] = old;
            }
        }
    }
}

impl Knn {
    /// Fits (stores) the training set. `y` holds one class code per row.
    ///
    /// Errors: `k == 0`, `k > rows`, a label count that differs from the row count, or a
    /// non-finite feature.
    ///
    /// ```
    /// # use wristemg_learn::{Knn, KnnParams, Matrix};
    /// let x = Matrix::from_rows(&[[0.0], [1.0]]).unwrap();
    /// assert!(Knn::fit(&x, &[0, 1], KnnParams::default()).is_err()); // k = 10 > 2
    /// ```
    pub fn fit(x: &Matrix, y: &[u8], params: KnnParams) -> Result<Self, LearnError> {
        Self::fit_owned(x.clone(), y.to_vec(), params)
    }

    /// [`Knn::fit`] taking ownership of the training set (no copy: reading a model file
    /// builds the classifier this way, so its training set is held once, not twice).
    pub fn fit_owned(x: Matrix, y: Vec<u8>, params: KnnParams) -> Result<Self, LearnError> {
        if params.k == 0 {
            return Err(LearnError::InvalidParam {
                name: "k",
                value: "0".into(),
                expected: "at least 1",
            });
        }
        if x.rows < params.k {
            return Err(LearnError::TooFew {
                what: "knn (k neighbours)",
                needed: params.k,
                got: x.rows,
            });
        }
        if x.cols == 0 {
            return Err(LearnError::Shape {
                what: "knn features",
                expected: 1,
                got: 0,
            });
        }
        if x.rows > u32::MAX as usize {
            return Err(LearnError::InvalidParam {
                name: "training rows",
                value: x.rows.to_string(),
                expected: "at most u32::MAX",
            });
        }
        if y.len() != x.rows {
            return Err(LearnError::Shape {
                what: "knn labels",
                expected: x.rows,
                got: y.len(),
            });
        }
        x.check_finite("knn training features")?;
        let n_classes = y.iter().copied().max().map_or(0, |m| m as usize + 1);
        let choice = match params.algorithm {
            KnnAlgorithm::Auto if x.cols <= KDTREE_MAX_DIMS && x.rows > 4 * KDTREE_LEAF => {
                KnnAlgorithm::KdTree
            }
            KnnAlgorithm::Auto => KnnAlgorithm::Screen,
            other => other,
        };
        let index = match choice {
            KnnAlgorithm::KdTree => Index::KdTree(KdTree::build(&x)),
            KnnAlgorithm::Screen => match Screen::build(&x.data, x.cols) {
                Some(s) => Index::Screen(s),
                None => Self::scan_index(&x),
            },
            _ => Self::scan_index(&x),
        };
        Ok(Self {
            k: params.k,
            dims: x.cols,
            n_classes,
            algorithm: params.algorithm,
            train: x,
            labels: y,
            train_form: TrainForm::Packed,
            index,
        })
    }

    fn scan_index(x: &Matrix) -> Index {
        let mut order: Vec<u32> = (0..x.rows as u32).collect();
        order.sort_by(|&a, &b| {
            x.data[a as usize * x.cols]
                .total_cmp(&x.data[b as usize * x.cols])
                .then(a.cmp(&b))
        });
        let key = order.iter().map(|&i| x.data[i as usize * x.cols]).collect();
        Index::Scan { order, key }
    }

    /// How the training set is written ([`TrainForm`]).
    pub fn train_form(&self) -> TrainForm {
        self.train_form
    }

    /// Sets how the training set is written (the classifier itself is unchanged).
    pub fn set_train_form(&mut self, form: TrainForm) {
        self.train_form = form;
    }

    /// Number of neighbours.
    pub fn k(&self) -> usize {
        self.k
    }

    /// Feature dimension.
    pub fn dims(&self) -> usize {
        self.dims
    }

    /// Number of training instances.
    pub fn n_train(&self) -> usize {
        self.train.rows
    }

    /// The class code of each training instance.
    pub fn labels(&self) -> &[u8] {
        &self.labels
    }

    /// True when a kd-tree is used.
    pub fn uses_kdtree(&self) -> bool {
        matches!(self.index, Index::KdTree(_))
    }

    /// The search in use ([`KnnAlgorithm::KdTree`], [`KnnAlgorithm::Screen`] or
    /// [`KnnAlgorithm::Brute`]; never `Auto`).
    pub fn search_used(&self) -> KnnAlgorithm {
        match self.index {
            Index::KdTree(_) => KnnAlgorithm::KdTree,
            Index::Screen(_) => KnnAlgorithm::Screen,
            Index::Scan { .. } => KnnAlgorithm::Brute,
        }
    }

    /// The screen's block loop, when the search is [`KnnAlgorithm::Screen`].
    pub fn screen_kernel(&self) -> Option<ScreenKernel> {
        match &self.index {
            Index::Screen(s) => Some(s.kernel()),
            _ => None,
        }
    }

    /// Makes the screen run `kernel` (by default the fastest this CPU has). Returns `false`,
    /// changing nothing, when the search is not the screen or this CPU cannot run `kernel`.
    /// Every kernel finds the same neighbours; this exists so that tests and benches can run
    /// each one on the same machine.
    ///
    /// ```
    /// # use wristemg_learn::{Knn, KnnAlgorithm, KnnParams, Matrix, ScreenKernel};
    /// let x = Matrix::from_rows(&[[0.0, 0.0], [1.0, 1.0], [2.0, 2.0]]).unwrap();
    /// let p = KnnParams { k: 1, algorithm: KnnAlgorithm::Screen };
    /// let mut knn = Knn::fit(&x, &[0, 1, 1], p).unwrap();
    /// assert!(knn.set_screen_kernel(ScreenKernel::Portable));
    /// assert_eq!(knn.screen_kernel(), Some(ScreenKernel::Portable));
    /// assert_eq!(knn.predict_into(&[1.9, 2.1], &mut knn.scratch()).class, 1);
    /// ```
    pub fn set_screen_kernel(&mut self, kernel: ScreenKernel) -> bool {
        if !kernel.is_available() {
            return false;
        }
        match &mut self.index {
            Index::Screen(s) if s.kernel() == kernel => true,
            // Each kernel keeps only the copy it reads, so the screen is made again for it.
            Index::Screen(s) => match Screen::build_for(&self.train.data, self.dims, kernel) {
                Some(new) if new.kernel() == kernel => {
                    *s = new;
                    true
                }
                _ => false,
            },
            _ => false,
        }
    }

    /// Depth of the kd-tree (0 without one); the recursion depth of a search.
    pub fn tree_depth(&self) -> usize {
        match &self.index {
            Index::KdTree(t) => t.depth(0),
            _ => 0,
        }
    }

    /// A scratch buffer for [`Knn::predict_into`] (one per thread).
    pub fn scratch(&self) -> KnnScratch {
        KnnScratch {
            best: vec![(f64::INFINITY, u32::MAX); self.k],
            votes: vec![0; self.n_classes.max(1)],
            offsets: vec![0.0; self.dims],
            warm: vec![u32::MAX; self.k],
            screen: match &self.index {
                Index::Screen(s) => Some(s.scratch()),
                _ => None,
            },
        }
    }

    /// Finds the k nearest neighbours of `x` into `scratch`; no allocation.
    ///
    /// Never panics: a query of the wrong length or with a NaN or infinite coordinate, or a
    /// scratch not made by this model's [`Knn::scratch`], finds no neighbour (every entry is
    /// the `(inf, u32::MAX)` sentinel). Huge finite queries are searched as usual (their
    /// distances may overflow to infinity; ties then go by index).
    pub fn neighbours_into<'s>(&self, x: &[f64], scratch: &'s mut KnnScratch) -> &'s [(f64, u32)] {
        scratch.best.fill((f64::INFINITY, u32::MAX));
        if x.len() != self.dims
            || scratch.best.len() != self.k
            || scratch.offsets.len() != self.dims
            || scratch.votes.len() < self.n_classes
            || !x.iter().all(|v| v.is_finite())
        {
            scratch.warm.fill(u32::MAX);
            return &scratch.best;
        }
        let d = self.dims;
        for &i in &scratch.warm {
            if (i as usize) < self.labels.len() {
                let r = &self.train.data[i as usize * d..(i as usize + 1) * d];
                offer(&mut scratch.best, dist2(x, r), i);
            }
        }
        let row = |i: usize| &self.train.data[i * d..(i + 1) * d];
        match &self.index {
            Index::KdTree(t) => {
                scratch.offsets.fill(0.0);
                t.search(0, x, &mut scratch.offsets, &mut scratch.best);
            }
            Index::Screen(s) => {
                let KnnScratch { best, screen, .. } = scratch;
                let done = match screen {
                    Some(sc) => s.search(x, sc, best, |i| dist2(x, row(i))),
                    None => false,
                };
                if !done {
                    // A query the screen cannot take (non-finite or huge), or a scratch
                    // from another model: every distance, exactly.
                    for i in 0..self.labels.len() {
                        offer(best, dist2(x, row(i)), i as u32);
                    }
                }
            }
            Index::Scan {
                order: scan_order,
                key: scan_key,
            } => {
                // Walk outwards from the query's first coordinate, always taking the nearer
                // side. A point's squared distance is at least the square of its first
                // coordinate's gap (the first term of the same sum), so once the nearer
                // gap exceeds the k-th best distance no remaining point can enter.
                let n = scan_key.len();
                let x0 = x[0];
                let start = scan_key.partition_point(|&v| v < x0);
                let (mut lo, mut hi) = (start, start); // lo: next is lo - 1
                loop {
                    let glo = (lo > 0).then(|| {
                        let g = x0 - scan_key[lo - 1];
                        g * g
                    });
                    let ghi = (hi < n).then(|| {
                        let g = scan_key[hi] - x0;
                        g * g
                    });
                    let (pos, gap) = match (glo, ghi) {
                        (Some(a), Some(b)) if a <= b => (lo - 1, a),
                        (_, Some(b)) => (hi, b),
                        (Some(a), None) => (lo - 1, a),
                        (None, None) => break,
                    };
                    let limit = scratch.best[self.k - 1].0;
                    if gap > limit {
                        break;
                    }
                    if pos < lo {
                        lo -= 1;
                    } else {
                        hi += 1;
                    }
                    let i = scan_order[pos] as usize;
                    if let Some(dd) = dist2_bounded(x, row(i), limit) {
                        offer(&mut scratch.best, dd, i as u32);
                    }
                }
            }
        }
        for (w, &(_, i)) in scratch.warm.iter_mut().zip(&scratch.best) {
            *w = i;
        }
        &scratch.best
    }

    /// The oracle: every distance computed, fully sorted by (distance, index), first k.
    /// Allocates; for tests and checks, not the real-time path.
    ///
    /// ```
    /// # use wristemg_learn::{Knn, KnnParams, Matrix};
    /// let x = Matrix::from_rows(&[[0.0], [1.0], [1.0], [3.0]]).unwrap();
    /// let knn = Knn::fit(&x, &[0, 1, 1, 0], KnnParams { k: 2, ..KnnParams::default() }).unwrap();
    /// assert_eq!(knn.neighbours_exhaustive(&[1.0]), vec![(0.0, 1), (0.0, 2)]);
    /// ```
    pub fn neighbours_exhaustive(&self, x: &[f64]) -> Vec<(f64, u32)> {
        let mut all: Vec<(f64, u32)> = self
            .train
            .iter_rows()
            .enumerate()
            .map(|(i, r)| (dist2(x, r), i as u32))
            .collect();
        all.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        all.truncate(self.k);
        all
    }

    /// Majority vote over neighbour indices (ties -> smallest class code). Sentinel or
    /// out-of-range entries get no vote; no vote at all gives [`KnnPrediction::NONE`].
    fn vote(&self, neighbours: &[(f64, u32)], votes: &mut [u32]) -> KnnPrediction {
        votes.fill(0);
        let mut cast = 0;
        for &(_, i) in neighbours {
            let slot = self
                .labels
                .get(i as usize)
                .and_then(|&l| votes.get_mut(l as usize));
            if let Some(v) = slot {
                *v += 1;
                cast += 1;
            }
        }
        if cast == 0 || self.k == 0 {
            return KnnPrediction::NONE;
        }
        let mut class = 0;
        for (c, &v) in votes.iter().enumerate() {
            if v > votes[class] {
                class = c;
            }
        }
        KnnPrediction {
            class: class as u8,
            share: votes[class] as f64 / self.k as f64,
        }
    }

    /// Predicts one instance; no allocation (the real-time path).
    ///
    /// `x` should have `dims()` finite values and `scratch` come from this model's
    /// [`Knn::scratch`]; otherwise the result is [`KnnPrediction::NONE`] (never a panic).
    pub fn predict_into(&self, x: &[f64], scratch: &mut KnnScratch) -> KnnPrediction {
        self.neighbours_into(x, scratch);
        let KnnScratch { best, votes, .. } = scratch;
        self.vote(best, votes)
    }

    /// The oracle's prediction: [`Knn::neighbours_exhaustive`] then the same vote.
    ///
    /// ```
    /// # use wristemg_learn::{Knn, KnnParams, Matrix};
    /// let x = Matrix::from_rows(&[[0.0], [1.0], [2.0], [3.0]]).unwrap();
    /// let knn = Knn::fit(&x, &[3, 1, 1, 3], KnnParams { k: 4, ..KnnParams::default() }).unwrap();
    /// assert_eq!(knn.predict_exhaustive(&[0.0]).class, 1); // 2-2 tie -> smaller code
    /// ```
    pub fn predict_exhaustive(&self, x: &[f64]) -> KnnPrediction {
        if x.len() != self.dims || !x.iter().all(|v| v.is_finite()) {
            return KnnPrediction::NONE;
        }
        let nb = self.neighbours_exhaustive(x);
        let mut votes = vec![0; self.n_classes.max(1)];
        self.vote(&nb, &mut votes)
    }

    /// Predicts every row of `x`: in parallel (rayon, one scratch per worker) with the
    /// `parallel` feature (the default), else on this thread; the results are the same.
    ///
    /// # Panics
    /// If `x.cols != dims()`.
    ///
    /// ```
    /// # use wristemg_learn::{Knn, KnnParams, Matrix};
    /// let x = Matrix::from_rows(&[[0.0], [1.0], [10.0], [11.0]]).unwrap();
    /// let knn = Knn::fit(&x, &[0, 0, 1, 1], KnnParams { k: 1, ..KnnParams::default() }).unwrap();
    /// let p = knn.predict_batch(&Matrix::from_rows(&[[0.5], [10.5]]).unwrap());
    /// assert_eq!(p.iter().map(|p| p.class).collect::<Vec<_>>(), vec![0, 1]);
    /// ```
    pub fn predict_batch(&self, x: &Matrix) -> Vec<KnnPrediction> {
        assert_eq!(x.cols, self.dims, "knn: column count differs from fit");
        let mut out = vec![
            KnnPrediction {
                class: 0,
                share: 0.0
            };
            x.rows
        ];
        let chunk = |s: &mut KnnScratch, (c, chunk): (usize, &mut [KnnPrediction])| {
            for (j, o) in chunk.iter_mut().enumerate() {
                *o = self.predict_into(x.row(c * 256 + j), s);
            }
        };
        #[cfg(feature = "parallel")]
        out.par_chunks_mut(256)
            .enumerate()
            .for_each_init(|| self.scratch(), chunk);
        #[cfg(not(feature = "parallel"))]
        {
            let mut s = self.scratch();
            out.chunks_mut(256)
                .enumerate()
                .for_each(|c| chunk(&mut s, c));
        }
        out
    }
}
