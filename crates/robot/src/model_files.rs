//! Checking a Menagerie `franka_emika_panda` folder against the SHA-256 list shipped with ecnp
//! (`menagerie.sha256`: the files of the folder as ecnp was developed against them).
//!
//! Users get the folder from MuJoCo Menagerie (see README, "Robot model") and run
//! `ecnp robot verify-model --model-dir DIR` once.

use std::io::Read;
use std::path::Path;

use sha2::{Digest, Sha256};

use crate::error::RobotError;

/// The expected digests, `sha256  ./relative/path` per line.
pub const EXPECTED: &str = include_str!("../menagerie.sha256");

/// SHA-256 of a file as lower-case hex.
pub fn sha256(path: &Path) -> Result<String, RobotError> {
    let io = |source| RobotError::Io {
        path: path.to_path_buf(),
        source,
    };
    let mut f = std::fs::File::open(path).map_err(io)?;
    let mut h = Sha256::new();
    let mut buf = vec![0u8; 1 << 16];
    loop {
        let n = f.read(&mut buf).map_err(io)?;
        if n == 0 {
            break;
        }
        h.update(&buf[..n]);
    }
    Ok(format!("{:x}", h.finalize()))
}

/// A digest of the model as found under `dir`: SHA-256 over every listed file's own SHA-256 (missing
/// files count as absent), so that any change to the model files changes it.
pub fn digest(dir: &Path) -> Result<String, RobotError> {
    let mut h = Sha256::new();
    for line in EXPECTED.lines().filter(|l| !l.trim().is_empty()) {
        let Some((_, name)) = line.split_once("  ") else {
            continue;
        };
        let file = dir.join(name.trim_start_matches("./"));
        let found = if file.is_file() {
            sha256(&file)?
        } else {
            "absent".into()
        };
        h.update(format!("{name} {found}\n").as_bytes());
    }
    Ok(format!("{:x}", h.finalize()))
}

/// Verify every listed file under `dir`; returns how many were checked.
pub fn verify(dir: &Path) -> Result<usize, RobotError> {
    let mut n = 0;
    for line in EXPECTED.lines().filter(|l| !l.trim().is_empty()) {
        let Some((digest, name)) = line.split_once("  ") else {
            continue;
        };
        let file = dir.join(name.trim_start_matches("./"));
        if !file.is_file() {
            return Err(RobotError::ModelNotFound {
                path: file,
                origin: "listed in menagerie.sha256".into(),
            });
        }
        let found = sha256(&file)?;
        if found != digest {
            return Err(RobotError::Checksum {
                file,
                expected: digest.into(),
                found,
            });
        }
        n += 1;
    }
    Ok(n)
}
