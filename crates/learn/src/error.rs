//! The crate's one error type.

/// Everything that can go wrong when fitting a model or building folds.
///
/// Validation happens once, when a model is fitted, read or checked (`check` on each fitted
/// type) or a scheme is run. Prediction never fails or panics: a query of the wrong length
/// or with non-finite values gives the documented "no answer" (NaN from the tree, a
/// [`crate::KnnPrediction`] with share 0 from the KNN), never an index out of range.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum LearnError {
    /// A buffer or slice whose length does not fit the declared shape.
    #[error("{what}: expected {expected} values, got {got}")]
    Shape {
        /// What was being checked.
        what: &'static str,
        /// The expected length.
        expected: usize,
        /// The length given.
        got: usize,
    },
    /// Too few rows (instances) for the operation.
    #[error("{what}: needs at least {needed} instances, got {got}")]
    TooFew {
        /// What was being fitted.
        what: &'static str,
        /// The minimum.
        needed: usize,
        /// The number given.
        got: usize,
    },
    /// A NaN or infinite value in the input.
    #[error("{what}: non-finite value at row {row}, column {col}")]
    NonFinite {
        /// What was being checked.
        what: &'static str,
        /// Row (instance) index.
        row: usize,
        /// Column (feature) index.
        col: usize,
    },
    /// A hyperparameter outside its valid range.
    #[error("parameter {name} = {value} is invalid: expected {expected}")]
    InvalidParam {
        /// The parameter name.
        name: &'static str,
        /// The value given, formatted.
        value: String,
        /// What is accepted.
        expected: &'static str,
    },
    /// A stored (deserialised) object whose fields are inconsistent or out of range.
    #[error("{field}: {reason}")]
    Invalid {
        /// The field, as a path below the object (`nodes[3].left`, `scale[2]`).
        field: String,
        /// What is wrong with it.
        reason: String,
    },
    /// A cross-validation scheme that cannot be applied to the instances given.
    #[error("cross-validation scheme {scheme}: {reason}")]
    Scheme {
        /// The scheme's name.
        scheme: &'static str,
        /// Why it failed.
        reason: String,
    },
    /// A large buffer could not be allocated (e.g. under an address-space limit).
    #[error(
        "out of memory: could not allocate {:.1} MB for {what}",
        *bytes as f64 / 1e6
    )]
    OutOfMemory {
        /// What was being allocated.
        what: String,
        /// Its size, bytes.
        bytes: u128,
    },
}

impl LearnError {
    /// An [`LearnError::Invalid`] for `field`.
    pub(crate) fn invalid(field: impl Into<String>, reason: impl Into<String>) -> Self {
        LearnError::Invalid {
            field: field.into(),
            reason: reason.into(),
        }
    }
}

/// The first non-finite value of `v`, as an [`LearnError::Invalid`] naming `field[i]`.
pub(crate) fn check_finite_slice(field: &str, v: &[f64]) -> Result<(), LearnError> {
    match v.iter().position(|x| !x.is_finite()) {
        None => Ok(()),
        Some(i) => Err(LearnError::invalid(
            format!("{field}[{i}]"),
            format!("{} is not a finite number", v[i]),
        )),
    }
}
