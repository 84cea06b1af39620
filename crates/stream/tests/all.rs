//! This crate's integration tests as one test binary: each file below is a module here
//! (`#[path]`, so the files stay where they are) and a test's name is `FILE::NAME`, e.g.
//! `cargo test -p wristemg-stream --test all chain::`.
//! One binary links the dependencies once, where a binary per file linked them again for
//! every file. A new file in tests/ goes here or into Cargo.toml as a `[[test]]` of its own
//! (the crate sets `autotests = false`); the testkit test `every_test_file_is_built` fails
//! when a file is in neither.
//!
//! Test binaries of their own (Cargo.toml), since they need a process to themselves:
//! - `alloc.rs`: counts allocations with a `#[global_allocator]` (tests/counting), which
//!   counts for the whole process.
//! - `alloc_chain.rs`: the same counting allocator.
//! - `faults.rs`: installs a panic hook, which is process-wide, and leaves a hung engine
//!   thread behind (`a_looping_model_is_abandoned_and_the_run_ends`).
//! - `out_of_memory.rs`: installs the program's reporting allocator, whose failure path ends
//!   the process (the test runs itself again as a child).

#[path = "chain.rs"]
mod chain;
#[path = "engine.rs"]
mod engine;
