//! wristemg-stream (work in progress).
