//! wristemg-dsp (work in progress).
