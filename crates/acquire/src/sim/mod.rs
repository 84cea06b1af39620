//! Simulated devices, for tests and for trying the recorder without hardware
//! (`wristemg record --simulate`): the BLED112 dongle with a Myo behind it serves the real
//! device's bytes on a pseudo-terminal; the Go Direct and the EMG participant run in process.
//! Each has fault knobs.

pub mod bled112;
pub mod emg;
pub mod godirect;
