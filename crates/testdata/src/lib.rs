//! The one way storey's tests find the shared real data (`../shared/data`, see its README).
//!
//! The data is third-party and never committed. A test asks for a sub-folder with
//! [`dir`]; it gets `None` (and a line on stderr saying the test is skipped) when the
//! data is absent, as on a user's fresh clone. With `STOREY_REQUIRE_DATA=1` (set by
//! `.ci/run`) a missing folder fails the test instead.
//!
//! Lookup order: the `STOREY_DATA` environment variable, then `../shared/data` from the
//! workspace root.
//!
//! ```
//! if let Some(lidar) = storey_testdata::dir("lidar") {
//!     assert!(lidar.join("README.md").exists());
//! }
//! ```

use std::path::PathBuf;

/// Environment variable naming the data folder explicitly.
pub const DATA_ENV: &str = "STOREY_DATA";
/// Environment variable that turns a missing data folder into a test failure.
pub const REQUIRE_ENV: &str = "STOREY_REQUIRE_DATA";

/// The root of the shared data, if it exists.
pub fn root() -> Option<PathBuf> {
    // Every crate sits at `crates/NAME`, so `../../../shared/data` from a crate's manifest
    // folder is `shared/data` beside the checkout. The manifest folder is read at run time
    // (cargo sets it for tests and benches) so a moved checkout still finds its data.
    let manifest =
        std::env::var_os("CARGO_MANIFEST_DIR").map_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")), PathBuf::from);
    let candidate = match std::env::var_os(DATA_ENV) {
        Some(p) => PathBuf::from(p),
        None => manifest.join("../../../shared/data"),
    };
    candidate.is_dir().then_some(candidate)
}

/// The sub-folder `sub` of the shared data, or `None` when it is absent (the caller then
/// returns early: the test passes with a note on stderr).
///
/// # Panics
/// When the folder is absent and `STOREY_REQUIRE_DATA=1`: CI must not pass silently
/// without its data.
pub fn dir(sub: &str) -> Option<PathBuf> {
    let found = root().map(|r| r.join(sub)).filter(|p| p.is_dir());
    if found.is_none() {
        let required = std::env::var(REQUIRE_ENV).is_ok_and(|v| v == "1");
        assert!(
            !required,
            "shared test data `{sub}` not found ({DATA_ENV} unset or wrong, and no ../shared/data) \
             while {REQUIRE_ENV}=1"
        );
        eprintln!("skipped: shared test data `{sub}` not found (set {DATA_ENV})");
    }
    found
}

/// The file `name` inside the data sub-folder `sub` (see [`dir`]).
///
/// # Panics
/// When the folder exists but the file does not: the data set is broken.
pub fn file(sub: &str, name: &str) -> Option<PathBuf> {
    let path = dir(sub)?.join(name);
    assert!(path.is_file(), "shared test data file {} is missing", path.display());
    Some(path)
}

/// A path that `.ci/run` makes with a third-party tool before the tests (a venv's Python,
/// files a vendor's library wrote) and names in the environment variable `var`; `None`
/// (and a line on stderr) when it is unset, as on a user's machine without the tool.
///
/// # Panics
/// When `var` is unset and `STOREY_REQUIRE_DATA=1`, or set to a path that does not exist.
pub fn made(var: &str, how: &str) -> Option<PathBuf> {
    let Some(path) = std::env::var_os(var).map(PathBuf::from) else {
        let required = std::env::var(REQUIRE_ENV).is_ok_and(|v| v == "1");
        assert!(!required, "{var} is not set while {REQUIRE_ENV}=1: {how} (see .ci/run)");
        eprintln!("skipped: {var} not set ({how})");
        return None;
    };
    assert!(path.exists(), "{var}={} does not exist: {how}", path.display());
    Some(path)
}
