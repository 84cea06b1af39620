//! The per-sample chain, now in `wristemg-chain`: re-exported here under its former path.

pub use wristemg_chain::online::*;
