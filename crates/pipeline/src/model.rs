//! The model file, now in `wristemg-chain`: re-exported here under its former path.

pub use wristemg_chain::model::*;
