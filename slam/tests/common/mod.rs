//! Shared by slam's integration tests.

use std::path::PathBuf;

/// The published datasets: `$SEXTANT_DATASETS`, else `../shared/datasets` beside the checkout;
/// `None` (with a note that the test skipped) when neither exists.
pub fn datasets() -> Option<PathBuf> {
    let dir = std::env::var_os("SEXTANT_DATASETS")
        .map(PathBuf::from)
        .unwrap_or_else(|| {
            PathBuf::from(concat!(
                env!("CARGO_MANIFEST_DIR"),
                "/../../shared/datasets"
            ))
        });
    if dir.is_dir() {
        Some(dir)
    } else {
        eprintln!(
            "skipped: no datasets at {} (set SEXTANT_DATASETS)",
            dir.display()
        );
        None
    }
}
