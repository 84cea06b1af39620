//! One module per subcommand. Shared option groups live in `common`.

pub mod bench;
pub mod chain_args;
pub mod common;
pub mod demo;
pub mod inspect;
pub mod predict;
pub mod run;
pub mod simulate;
pub mod study;
pub mod train;
