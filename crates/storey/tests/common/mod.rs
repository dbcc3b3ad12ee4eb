//! What the CLI tests share: running the built binary, and a child process that ends
//! with the test.

use std::process::{Child, Command, Output};

/// Runs `storey` with `args` and returns its output.
#[allow(dead_code)]
pub fn storey(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_storey")).args(args).output().expect("run storey")
}

/// A child process killed and reaped when the test lets go of it (a failed assertion too).
#[allow(dead_code)]
pub struct Proc(pub Child);

impl Drop for Proc {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}
