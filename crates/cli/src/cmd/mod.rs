//! One module per subcommand. The reading options shared by the commands that read recordings live in `read_args`.

pub mod bench;
pub mod calibrate;
pub mod chain_args;
pub mod demo;
pub mod force_source;
pub mod inspect;
pub mod lsl;
pub mod myo_source;
pub mod predict;
pub mod progress;
pub mod read_args;
pub mod record;
pub mod report;
pub mod run;
pub mod simulate;
pub mod study;
pub mod train;
pub mod view;
