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

/// Built-in building `name` (`A` or `B`) surveyed and stacked once per test binary: the
/// map bundle's folder (with the survey's `truth.json`).
#[allow(dead_code)]
pub fn surveyed(name: &str) -> &'static std::path::Path {
    use std::path::PathBuf;
    use std::sync::OnceLock;
    static A: OnceLock<PathBuf> = OnceLock::new();
    static B: OnceLock<PathBuf> = OnceLock::new();
    let cell = if name == "A" { &A } else { &B };
    cell.get_or_init(|| {
        let dir = tempfile::tempdir().expect("temp dir").keep();
        let spec = storey_sim::BuildingSpec::builtin(name).expect("built-in");
        storey_sim::survey(spec, &dir, &storey_sim::SurveyOptions::default(), &mut |_| {}).expect("survey");
        let mut bundle = storey_map::Bundle::load(&dir).expect("bundle");
        let stacks = bundle.build(&storey_map::StackOptions::default(), 0.2).expect("stack");
        assert!(stacks.iter().all(|s| s.warning.is_none()), "{stacks:?}");
        dir
    })
}
