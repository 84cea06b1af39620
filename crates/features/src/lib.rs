//! wristemg-features (work in progress).
