//! The chain's settings, now in `wristemg-chain`: re-exported here under their former path.

pub use wristemg_chain::config::*;
