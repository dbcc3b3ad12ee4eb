//! What the CLI tests share: running the built binary.

use std::process::{Command, Output};

/// Runs `storey` with `args` and returns its output.
pub fn storey(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_storey")).args(args).output().expect("run storey")
}
