//! wristemg-sim (work in progress).
