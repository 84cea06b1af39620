//! The learning stages of the paper's chain: channel ranking, scaling, projection, the
//! gesture classifier, the force regressor, metrics and cross-validation.
//!
//! # Principal types and data flow
//!
//! ```text
//! normalised envelopes ──► mrmr() ──► MrmrRanking (channel order, scores)
//! window features (Matrix, one row per instance)
//!     ──► Standardiser ──► Pca (95 % variance) ──► Knn (k = 10)          gesture class + vote share
//!                                               ├─► RegressionTree (leaf 10)  force
//!                                               └─► Ridge (linear or quadratic) force
//! InstanceInfo per row ──► CvScheme::folds() ──► Vec<Fold> ──► metrics (accuracy, MdAPE, ...)
//! ```
//!
//! - [`Matrix`]: dense row-major `f64`, rows = instances, columns = features.
//! - [`Standardiser`]: column mean and population std (Pitzalis et al., section 4: "standardized
//!   data").
//! - [`Pca`]: covariance eigen-decomposition, fewest components reaching a cumulative explained
//!   variance ratio (the paper keeps 95 %, section 3.4).
//! - [`Knn`]: k-nearest-neighbour classifier, Euclidean, uniform vote (the paper: 10
//!   neighbours, section 4); a kd-tree in low dimensions, a single-precision screen with exact
//!   distances above, chosen at fit time ([`KnnAlgorithm`]); every search gives the same
//!   neighbours.
//! - [`RegressionTree`]: CART with squared error and `min_samples_leaf` (the paper: 10).
//! - [`mrmr`]: mRMR channel ranking (Peng et al. 2005, the paper's reference 15) on
//!   equal-frequency discretised values, MIQ or MID.
//! - Metrics: [`accuracy`], [`balanced_accuracy`], [`ConfusionMatrix`], [`rmse`], [`mdape`],
//!   [`r2`].
//! - [`CvScheme`] with [`InstanceInfo`] → [`Fold`]s: the paper's shuffled 5-fold, and
//!   blocked, leave-one-cycle/subject-out, session and task splits.
//!
//! Every fitted object is `Serialize + Deserialize` (stored in model files) and
//! `Send + Sync` (checked at compile time below).
//!
//! # Conventions
//! - Features are rows of `f64`; labels are `u8` class codes (the Myo data set's gesture
//!   codes, `wristemg_core::Gesture::code`); regression targets are `f64` in the caller's unit.
//! - Channels are 0-based everywhere in this crate.
//! - Mutual information is in nats.
//! - Prediction of one instance never allocates: [`Knn::predict_into`] takes a
//!   [`KnnScratch`] made once by [`Knn::scratch`] (size documented there);
//!   [`Standardiser::transform_row`], [`Pca::transform_row_into`] and
//!   [`RegressionTree::predict_one`] need no scratch. Batch calls may allocate.
//!
//! # Tie rules (all deterministic)
//! - KNN neighbours are ordered by (squared distance, training index): equidistant training
//!   instances are taken in index order. The vote goes to the most frequent class; equal counts
//!   go to the smallest class code (scikit-learn's `mode`).
//! - Tree splits: exact ties in the impurity decrease go to the lowest feature index, then the
//!   lowest threshold.
//! - mRMR: ties in the criterion go to the lowest channel index.
//! - PCA: eigenvalue ties keep nalgebra's order by index; each component's sign makes its
//!   largest-magnitude loading positive.
//!
//! # What these are not for
//! - The kd-tree is for the low-dimensional PCA space; above [`KDTREE_MAX_DIMS`] the
//!   single-precision screen is used, which still visits every training point (cheaply), so
//!   its cost grows linearly with the training set. Neither is an approximate index, nor one
//!   for hundreds of dimensions or millions of points.
//! - The tree is a single unpruned CART: piecewise constant, no extrapolation beyond the
//!   training targets, no missing-value handling; not an ensemble.
//! - mRMR here uses the plug-in MI estimator on equal-frequency bins, which is biased upwards
//!   for small samples; use it for ranking, not for absolute information values.
//! - `CvScheme::Shuffled` (the paper's scheme) puts overlapping windows of one recording in
//!   both train and test; it estimates within-recording interpolation, not performance on a
//!   new repetition, session or person (use `Blocked`, `LeaveOneCycleOut`, `Sessions` or
//!   `LeaveOneSubjectOut` for those).
//!
//! # Example
//! ```
//! use wristemg_learn::{Knn, KnnParams, Matrix, Pca, Standardiser};
//! let mut x = Matrix::from_rows(&[
//!     [0.0, 0.1], [0.2, 0.0], [0.1, 0.2], [5.0, 5.1], [5.2, 5.0], [5.1, 4.9],
//! ]).unwrap();
//! let y = [0, 0, 0, 4, 4, 4];
//! let s = Standardiser::fit(&x).unwrap();
//! s.transform(&mut x);
//! let pca = Pca::fit(&x, 0.95).unwrap();
//! let z = pca.transform(&x);
//! let knn = Knn::fit(&z, &y, KnnParams { k: 3, ..KnnParams::default() }).unwrap();
//!
//! // Real-time path: scratch made once, nothing allocated per sample.
//! let mut scratch = knn.scratch();
//! let mut row = [5.0, 5.0];
//! let mut proj = vec![0.0; pca.n_components()];
//! s.transform_row(&mut row);
//! pca.transform_row_into(&row, &mut proj);
//! let p = knn.predict_into(&proj, &mut scratch);
//! assert_eq!((p.class, p.share), (4, 1.0));
//! ```
#![deny(missing_docs)]

mod blocks;
mod cv;
mod error;
mod knn;
mod lda;
mod matrix;
mod metrics;
mod mrmr;
mod neighbours;
pub mod packed;
mod pca;
mod ridge;
mod screen;
mod standardise;
mod tree;

pub use blocks::{RowBlocks, STANDARDISED_BLOCK, Standardised, for_each_block};
pub use cv::{CvScheme, Fold, InstanceInfo};
pub use error::LearnError;
pub use knn::{
    KDTREE_LEAF, KDTREE_MAX_DIMS, Knn, KnnAlgorithm, KnnParams, KnnPrediction, KnnScratch,
    TrainForm,
};
pub use lda::{Lda, LdaParams, LdaPrediction, LdaStats};
pub use matrix::Matrix;
pub use metrics::{ConfusionMatrix, MdapeThreshold, accuracy, balanced_accuracy, mdape, r2, rmse};
pub use mrmr::{
    MIQ_REDUNDANCY_FLOOR, MrmrCriterion, MrmrParams, MrmrRanking, MrmrTarget, equal_frequency_bins,
    mrmr, mrmr_columns, mutual_information,
};
pub use pca::{Pca, SHRINK_IN_PLACE};
pub use ridge::{RIDGE_MAX_DIMS, Ridge, RidgeParams};
pub use screen::{DOT_MAX_DIMS, ScreenKernel};
pub use standardise::Standardiser;
pub use tree::{RegressionTree, TreeParams};

// Fitted objects cross threads (trainer pools, the real-time engine): checked here.
const _: () = {
    const fn send_sync<T: Send + Sync>() {}
    send_sync::<Matrix>();
    send_sync::<Standardiser>();
    send_sync::<Pca>();
    send_sync::<Knn>();
    send_sync::<KnnScratch>();
    send_sync::<RegressionTree>();
    send_sync::<Lda>();
    send_sync::<Ridge>();
    send_sync::<MrmrRanking>();
    send_sync::<InstanceInfo>();
    send_sync::<Fold>();
};
