//! wristemg-control (work in progress).
