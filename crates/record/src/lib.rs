//! Guided, crash-safe recording from the devices of the paper's rig.
//!
//! - [`protocol`]: what the participant does (the paper's, the pilot's, or a TOML file) and
//!   the labels of each step.
//! - [`align`]: one timeline for several devices: EMG sample times from the notification
//!   order, force resampled onto them, the 200 Hz stream taken to the pipeline's 100 Hz.
//! - [`writer`]: the incremental `.wemg` writer, synced every second, never overwriting.
//! - [`session`]: runs a protocol over `Box<dyn Device>`s into one file per task and forearm,
//!   showing the participant the steps through a [`guide::Guide`].

#![forbid(unsafe_code)]

pub mod align;
pub mod guide;
pub mod protocol;
pub mod session;
pub mod writer;

pub use protocol::{Protocol, Step, Task};
pub use session::{IMU_STALE_S, RowTap, Session, SessionConfig, SessionError, Written};
