//! wristemg-pipeline (work in progress).
