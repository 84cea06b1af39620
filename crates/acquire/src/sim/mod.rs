//! Simulated devices, for tests and for `wristemg record --simulate`: each serves the same
//! bytes as the real device on a pseudo-terminal or channel, with fault knobs.

pub mod bled112;
