//! The Menagerie Franka Panda for Experiment 5: where it is, and fetching it into the user cache
//! when a run needs it and has none. The files are fetched one by one from a pinned upstream commit
//! (or a mirror, `ECNP_MENAGERIE_URL`), each checked against the SHA-256 list ecnp ships, into a
//! temporary folder renamed into place only when every file matches: nothing half-installed.

use std::path::{Path, PathBuf};

use ecnp_core::Progress;

use crate::error::HarnessError;

/// The SHA-256 list of the model's files, `sha256  ./relative/path` per line (shipped with the robot
/// crate, which checks a model folder against the same list).
pub const MANIFEST: &str = include_str!("../../robot/menagerie.sha256");

/// The upstream commit the files are fetched from: the one whose `panda.xml` matches the shipped
/// model's (same length and contact excludes). Not every file of it has been compared with the list
/// yet; since each fetched file is checked against `menagerie.sha256`, a file that differs fails the
/// fetch with its name and installs nothing, and `ECNP_MENAGERIE_URL` points at a mirror of a copy
/// that matches.
pub const COMMIT: &str = "f2e9fb62b7c9aa03b518be180b25d5b6a67972e2";

/// The setting naming the folder's address (`<base>/<relative path>` per file).
pub const URL_ENV: &str = "ECNP_MENAGERIE_URL";

/// The setting naming an existing model folder (the robot binary reads it too).
pub const DIR_ENV: &str = "ECNP_MENAGERIE_DIR";

/// The upstream address of the folder at [`COMMIT`].
pub fn upstream() -> String {
    format!(
        "https://raw.githubusercontent.com/google-deepmind/mujoco_menagerie/{COMMIT}/franka_emika_panda"
    )
}

/// Where the user cache keeps the fetched model.
pub fn cache_dir() -> PathBuf {
    ecnp_vision::data::cache_root()
        .join(format!("menagerie-{}", &COMMIT[..12]))
        .join("franka_emika_panda")
}

/// The model folder for a run: `flag`, else `$ECNP_MENAGERIE_DIR`, else the user cache, fetched
/// there first when it is not complete.
pub fn ensure(flag: Option<&Path>, progress: &mut dyn Progress) -> Result<PathBuf, HarnessError> {
    if let Some(p) = flag {
        return Ok(p.to_path_buf());
    }
    if let Some(v) = std::env::var_os(DIR_ENV).filter(|v| !v.is_empty()) {
        return Ok(PathBuf::from(v));
    }
    let dir = cache_dir();
    if !dir.join("panda.xml").is_file() {
        let base = std::env::var(URL_ENV)
            .ok()
            .filter(|v| !v.trim().is_empty())
            .unwrap_or_else(upstream);
        progress.line(&format!(
            "the Menagerie Panda is not in the user cache: fetching its {} files from {base}",
            files().count()
        ));
        fetch(&base, &dir, progress)?;
    }
    Ok(dir)
}

fn files() -> impl Iterator<Item = (&'static str, &'static str)> {
    MANIFEST
        .lines()
        .filter_map(|l| l.split_once("  "))
        .map(|(sha, name)| (sha, name.trim_start_matches("./")))
}

/// Fetch every listed file from `base` into `dest`, checked, atomically.
pub fn fetch(base: &str, dest: &Path, progress: &mut dyn Progress) -> Result<(), HarnessError> {
    let parent = dest.parent().expect("the cache folder has a parent");
    let tmp = parent.join(format!(
        ".{}.tmp.{}",
        dest.file_name().unwrap_or_default().to_string_lossy(),
        std::process::id()
    ));
    let _ = std::fs::remove_dir_all(&tmp);
    let fetched = (|| -> Result<(), HarnessError> {
        let total = files().count();
        for (i, (sha, name)) in files().enumerate() {
            let file = tmp.join(name);
            std::fs::create_dir_all(file.parent().expect("a file has a folder"))
                .map_err(HarnessError::io(&file))?;
            let url = format!("{}/{name}", base.trim_end_matches('/'));
            let local = Path::new(base).join(name);
            if base.starts_with("http://") || base.starts_with("https://") {
                let offline = format!(
                    "put Menagerie's franka_emika_panda folder (commit {COMMIT}) at {}, or pass --model-dir / set {DIR_ENV} to a copy, or point {URL_ENV} at a mirror",
                    dest.display()
                );
                ecnp_vision::data::fetch::download(&url, &file, &offline, &mut |_: &str| {})?;
            } else {
                std::fs::copy(&local, &file).map_err(HarnessError::io(&local))?;
            }
            let (found, _) = ecnp_vision::data::fetch::digests(&file)?;
            if found != sha {
                return Err(HarnessError::ModelChecksum {
                    url: url.to_string(),
                    found,
                    expected: sha.to_string(),
                    env: URL_ENV,
                    commit: COMMIT,
                });
            }
            progress.step(i + 1, total);
        }
        std::fs::create_dir_all(parent).map_err(HarnessError::io(parent))?;
        std::fs::rename(&tmp, dest).map_err(HarnessError::io(dest))
    })();
    if fetched.is_err() {
        let _ = std::fs::remove_dir_all(&tmp);
    }
    fetched
}
