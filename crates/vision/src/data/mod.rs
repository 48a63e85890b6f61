//! CIFAR-10: where it lives, loading it ([`cifar`]), its normalised images prepared once per
//! machine and mapped by every worker ([`prepared`]), augmenting it ([`augment`]), shifting it for
//! Experiment 6 ([`shift`]) and fetching the official archive ([`fetch`]).
//!
//! The location comes from, in order: the `--data-dir` flag, the `ECNP_DATA_DIR` environment
//! variable, then the user cache (`$ECNP_CACHE`, else the platform cache dir + `/ecnp`), where
//! `ecnp data fetch` installs it.

pub mod augment;
pub mod cifar;
pub mod fetch;
pub mod prepared;
pub mod shift;
pub mod synthetic;

use std::path::{Path, PathBuf};

pub use cifar::{Cifar10, Normalization, Source, Split};

/// The environment variable naming the data location.
pub const DATA_DIR_ENV: &str = "ECNP_DATA_DIR";
/// The environment variable overriding the user cache root.
pub const CACHE_ENV: &str = "ECNP_CACHE";

/// Where a data location came from, in the order they are tried.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DataOrigin {
    /// The `--data-dir` flag.
    Flag,
    /// The `ECNP_DATA_DIR` environment variable.
    Env,
    /// The user cache, where `ecnp data fetch` installs it.
    UserCache,
}

impl DataOrigin {
    /// How messages name it: `--data-dir`, `ECNP_DATA_DIR` or `user cache`.
    pub fn name(self) -> &'static str {
        match self {
            DataOrigin::Flag => "--data-dir",
            DataOrigin::Env => DATA_DIR_ENV,
            DataOrigin::UserCache => "user cache",
        }
    }
}

impl std::fmt::Display for DataOrigin {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// A resolved data location and where it came from.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct DataLocation {
    /// The path to search.
    pub path: PathBuf,
    /// Where the path came from.
    pub origin: DataOrigin,
}

/// The project's user cache root: `$ECNP_CACHE`, else `<platform cache dir>/ecnp`.
pub fn cache_root() -> PathBuf {
    match std::env::var_os(CACHE_ENV) {
        Some(v) if !v.is_empty() => PathBuf::from(v),
        _ => dirs::cache_dir()
            .unwrap_or_else(|| PathBuf::from(".cache"))
            .join("ecnp"),
    }
}

/// Resolve the data location: flag, then environment, then user cache.
pub fn resolve(flag: Option<&Path>) -> DataLocation {
    if let Some(p) = flag {
        return DataLocation {
            path: p.to_path_buf(),
            origin: DataOrigin::Flag,
        };
    }
    match std::env::var_os(DATA_DIR_ENV) {
        Some(v) if !v.is_empty() => DataLocation {
            path: PathBuf::from(v),
            origin: DataOrigin::Env,
        },
        _ => DataLocation {
            path: cache_root().join(cifar::ARCHIVE_DIR),
            origin: DataOrigin::UserCache,
        },
    }
}

/// Resolve, find and load CIFAR-10 in one step.
pub fn load(flag: Option<&Path>) -> Result<(Source, Cifar10), crate::VisionError> {
    let loc = resolve(flag);
    let source = Source::find(&loc.path, loc.origin.name())?;
    let data = source.load()?;
    Ok((source, data))
}

/// [`load`], first fetching the official archive into the user cache when nothing names a copy and
/// the cache has none (checked, resumable, atomic: [`fetch::fetch`]). Every command that needs
/// CIFAR-10 (`reproduce`, `train`, `eval`) finds or fetches it through this one function.
pub fn ensure(
    flag: Option<&Path>,
    progress: &mut dyn ecnp_core::progress::Progress,
) -> Result<(Source, Cifar10), crate::VisionError> {
    let loc = resolve(flag);
    if loc.origin == DataOrigin::UserCache && Source::find(&loc.path, loc.origin.name()).is_err() {
        let origin = fetch::CifarOrigin::from_env();
        progress.line(&format!(
            "CIFAR-10 is not in the user cache: fetching {} into {}",
            origin.location,
            cache_root().display()
        ));
        fetch::fetch(&cache_root(), &origin, progress)?;
    }
    load(flag)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn flag_wins_and_missing_location_is_named() {
        let loc = resolve(Some(Path::new("/nowhere/cifar")));
        assert_eq!(loc.origin, DataOrigin::Flag);
        let err = Source::find(&loc.path, loc.origin.name())
            .unwrap_err()
            .to_string();
        assert!(
            err.starts_with("no CIFAR-10 found at /nowhere/cifar (--data-dir)"),
            "{err}"
        );
        assert!(err.contains("ecnp data fetch"));
    }
}
