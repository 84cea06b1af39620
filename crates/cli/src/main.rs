//! The `wristemg` command-line program.
fn main() {
    println!("wristemg (work in progress)");
}
