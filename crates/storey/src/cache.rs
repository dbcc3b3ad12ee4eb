//! The survey of the built-in building B that `storey demo` drives on, made once and
//! cached (its key names the simulator's survey version and the spec's hash).

use anyhow::{Context, Result, bail};
use std::path::{Path, PathBuf};
use storey_map::{Bundle, StackOptions};
use storey_sim::{BuildingSpec, SurveyOptions, survey};

/// Version of the cached survey: bump when the simulator or survey changes its output
/// (a change of the built-in spec changes the key by itself).
pub const CACHE_VERSION: &str =
    "building-B survey v4 (os1-64x512, 0.75 m steps, 0.1 m voxels, seed 1; stacked level, NDT then GICP)";

/// The cache key of the current simulator and spec.
pub fn cache_key() -> String {
    // FNV-1a of the spec text.
    let h = storey_sim::BUILDING_B
        .bytes()
        .fold(0xcbf2_9ce4_8422_2325u64, |h, b| (h ^ b as u64).wrapping_mul(0x100_0000_01b3));
    format!("{CACHE_VERSION} spec {h:016x}")
}

/// The stacked survey of building B under `root`, made if missing or stale.
pub fn survey_cached(root: &Path, fresh: bool, say: &mut dyn FnMut(&str)) -> Result<PathBuf> {
    let dir = root.join("building-B");
    let key = dir.join("cache-key.txt");
    let valid =
        !fresh && std::fs::read_to_string(&key).is_ok_and(|k| k == cache_key()) && dir.join("building.pcd").is_file();
    if valid {
        say(&format!("using the cached survey in {}", dir.display()));
        return Ok(dir);
    }
    let _ = std::fs::remove_file(&key);
    say(&format!("surveying building B into {} (once; cached after)", dir.display()));
    let spec = BuildingSpec::builtin("B").context("built-in building B")?;
    survey(spec, &dir, &SurveyOptions::default(), say)?;
    say("stacking the floors (NDT then GICP on the stairwell, eq. 1)");
    let mut bundle = Bundle::load(&dir)?;
    let stacks = bundle.build(&StackOptions::default(), 0.2)?;
    for s in &stacks {
        if let Some(w) = &s.warning {
            bail!("stacking: {w}");
        }
    }
    std::fs::write(&key, cache_key()).with_context(|| format!("writing {}", key.display()))?;
    Ok(dir)
}
