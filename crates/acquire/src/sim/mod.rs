//! In-process simulators of the devices, for tests and for trying the recorder without
//! hardware (`wristemg record --simulate`).

pub mod emg;
pub mod godirect;
