//! The crate's one error type.

/// Everything that can go wrong when fitting a model or building folds.
///
/// Validation happens once, when a model is fitted or a scheme is run; prediction on a fitted
/// model cannot fail (its preconditions are `debug_assert!`s).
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
    /// A cross-validation scheme that cannot be applied to the instances given.
    #[error("cross-validation scheme {scheme}: {reason}")]
    Scheme {
        /// The scheme's name.
        scheme: &'static str,
        /// Why it failed.
        reason: String,
    },
}
