//! wristemg-learn (work in progress).
