//! wristemg-io (work in progress).
