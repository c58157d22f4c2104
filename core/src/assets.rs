//! Finding the shared asset folder (`../shared/assets`: the ICT rigs and light probes).
//!
//! The project never ships these files: it builds, demos and tests without them. Where they
//! are wanted, they are looked up in `$FERNCAP_ASSETS`, then in `shared/assets` or
//! `../shared/assets` above the current directory and above this crate's source.

use std::path::{Path, PathBuf};

/// The shared asset folder, if one can be found.
pub fn dir() -> Option<PathBuf> {
    if let Some(d) = std::env::var_os("FERNCAP_ASSETS") {
        let d = PathBuf::from(d);
        return d.is_dir().then_some(d);
    }
    let mut starts: Vec<PathBuf> = Vec::new();
    if let Ok(cwd) = std::env::current_dir() {
        starts.push(cwd);
    }
    starts.push(PathBuf::from(env!("CARGO_MANIFEST_DIR")));
    for start in starts {
        for anc in start.ancestors() {
            for cand in [anc.join("shared/assets"), anc.join("../shared/assets")] {
                if cand.join("ATTRIBUTION.md").is_file() || cand.join("lightprobes").is_dir() {
                    return Some(cand);
                }
            }
        }
    }
    None
}

/// A file in the shared asset folder, if it exists.
pub fn find(name: &str) -> Option<PathBuf> {
    dir().map(|d| d.join(name)).filter(|p| p.exists())
}

/// For tests that need a shared asset: returns its path, or, when it is missing, fails if
/// `FERNCAP_REQUIRE_ASSETS=1` is set (CI sets it) and otherwise prints why the test is
/// skipped and returns `None`.
pub fn for_test(name: &str) -> Option<PathBuf> {
    match find(name) {
        Some(p) => Some(p),
        None => {
            let required = std::env::var("FERNCAP_REQUIRE_ASSETS").is_ok_and(|v| v == "1");
            assert!(
                !required,
                "shared asset {name} not found (FERNCAP_REQUIRE_ASSETS=1): looked in $FERNCAP_ASSETS and ../shared/assets"
            );
            eprintln!(
                "skipped: shared asset {name} not found (set FERNCAP_ASSETS or provide ../shared/assets)"
            );
            None
        }
    }
}

/// True for a path inside the shared asset folder (used to label reports).
pub fn is_shared(path: &Path) -> bool {
    dir().is_some_and(|d| path.starts_with(d))
}
