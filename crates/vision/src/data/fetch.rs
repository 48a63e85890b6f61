//! Fetching CIFAR-10: the official binary archive, downloaded into the user cache by `ecnp data
//! fetch` and by `ecnp reproduce` when the cache lacks it, resumed after an interruption (HTTP range
//! requests on `<archive>.partial`), checked against pinned checksums, then unpacked atomically (a
//! temporary folder, checked by a full load, then renamed). On any failure nothing is installed.
//!
//! Where it comes from and what it must hash to are settings ([`CifarOrigin::from_env`]):
//! `ECNP_CIFAR_URL` (a mirror's address, or a local file's path), `ECNP_CIFAR_SHA256` and
//! `ECNP_CIFAR_MD5` (the official archive's by default; an empty value skips that check), so that a
//! mirror of a rebuilt archive, or a test's, can be pinned by its own checksums.

use std::io::{Read, Write};
use std::path::{Path, PathBuf};

use ecnp_core::Progress;
use md5::Md5;
use sha2::{Digest, Sha256};

use crate::data::cifar::{ARCHIVE_DIR, ARCHIVE_NAME, Source};
use crate::error::VisionError;

/// The official archive's address.
pub const OFFICIAL_URL: &str = "https://www.cs.toronto.edu/~kriz/cifar-10-binary.tar.gz";
/// Its published MD5.
pub const OFFICIAL_MD5: &str = "c32a1d4ab5d03f1284b67883e8d87530";
/// Its SHA-256 (170,052,171 bytes).
pub const OFFICIAL_SHA256: &str =
    "c4a38c50a1bc5f3a1c5537f2155ab9d68f9f25eb1ed8d9ddda3db29a59bca1dd";

/// The setting naming where the archive comes from (an `http(s)://` address or a local path).
pub const URL_ENV: &str = "ECNP_CIFAR_URL";
/// The setting pinning its SHA-256 (empty: not checked).
pub const SHA256_ENV: &str = "ECNP_CIFAR_SHA256";
/// The setting pinning its MD5 (empty: not checked).
pub const MD5_ENV: &str = "ECNP_CIFAR_MD5";

/// The checksums an archive must have (None: that one is not checked).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Pins {
    /// SHA-256, lower-case hex.
    pub sha256: Option<String>,
    /// MD5, lower-case hex.
    pub md5: Option<String>,
}

impl Pins {
    /// The official archive's.
    pub fn official() -> Pins {
        Pins {
            sha256: Some(OFFICIAL_SHA256.into()),
            md5: Some(OFFICIAL_MD5.into()),
        }
    }
}

/// Where the archive comes from, and its pins.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct CifarOrigin {
    /// An `http(s)://` address, or a local file.
    pub location: String,
    /// The checksums it must have.
    pub pins: Pins,
}

impl CifarOrigin {
    /// The settings from the environment ([`URL_ENV`], [`SHA256_ENV`], [`MD5_ENV`]), else the
    /// official archive.
    pub fn from_env() -> CifarOrigin {
        let var = |k: &str| std::env::var(k).ok();
        let pin = |k: &str, official: &str| match var(k) {
            Some(v) if v.trim().is_empty() => None,
            Some(v) => Some(v.trim().to_lowercase()),
            None => Some(official.to_string()),
        };
        CifarOrigin {
            location: var(URL_ENV)
                .filter(|v| !v.trim().is_empty())
                .unwrap_or_else(|| OFFICIAL_URL.into()),
            pins: Pins {
                sha256: pin(SHA256_ENV, OFFICIAL_SHA256),
                md5: pin(MD5_ENV, OFFICIAL_MD5),
            },
        }
    }

    fn is_url(&self) -> bool {
        self.location.starts_with("http://") || self.location.starts_with("https://")
    }
}

/// SHA-256 and MD5 of a file, as lower-case hex.
pub fn digests(path: &Path) -> Result<(String, String), VisionError> {
    let mut f = std::fs::File::open(path).map_err(VisionError::io(path))?;
    let (mut sha, mut md) = (Sha256::new(), Md5::new());
    let mut buf = vec![0u8; 1 << 20];
    loop {
        let n = f.read(&mut buf).map_err(VisionError::io(path))?;
        if n == 0 {
            break;
        }
        sha.update(&buf[..n]);
        md.update(&buf[..n]);
    }
    Ok((
        format!("{:x}", sha.finalize()),
        format!("{:x}", md.finalize()),
    ))
}

/// MD5 of a file, as lower-case hex.
pub fn md5_file(path: &Path) -> Result<String, VisionError> {
    Ok(digests(path)?.1)
}

/// Check `path` against `pins`.
pub fn verify(path: &Path, pins: &Pins) -> Result<(), VisionError> {
    let (sha, md) = digests(path)?;
    for (kind, expected, found) in [("SHA-256", &pins.sha256, sha), ("MD5", &pins.md5, md)] {
        if let Some(expected) = expected
            && *expected != found
        {
            return Err(VisionError::Checksum {
                file: path.to_path_buf(),
                kind,
                expected: expected.clone(),
                found,
            });
        }
    }
    Ok(())
}

/// How many times a dropped download is resumed before giving up.
const RESUMES: usize = 5;

/// Download `url` to `dest`, resuming `<dest>.partial` with range requests: after a dropped
/// connection (up to [`RESUMES`] times in one call) and across calls, so an interrupted run goes
/// on where it stopped. `dest` appears only once the whole body has arrived. `offline` says what
/// to do instead when the server cannot be reached at all (it ends the error).
pub fn download(
    url: &str,
    dest: &Path,
    offline: &str,
    progress: &mut dyn Progress,
) -> Result<(), VisionError> {
    let partial = partial_path(dest);
    let err = |why: String| VisionError::Download {
        url: url.to_string(),
        why,
    };
    let mut last_error = String::new();
    for _ in 0..=RESUMES {
        let have = std::fs::metadata(&partial).map(|m| m.len()).unwrap_or(0);
        let mut req = ureq::get(url);
        if have > 0 {
            req = req.header("Range", &format!("bytes={have}-"));
        }
        let mut resp = match req.call() {
            Ok(r) => r,
            // A range past the end: the partial file is already whole.
            Err(ureq::Error::StatusCode(416)) if have > 0 => break,
            Err(ureq::Error::StatusCode(code)) => {
                return Err(err(format!("the server answered HTTP {code}")));
            }
            Err(e) if have == 0 => {
                return Err(err(format!("{e}; offline? {offline}")));
            }
            Err(e) => {
                last_error = e.to_string();
                continue;
            }
        };
        let resumed = resp.status().as_u16() == 206;
        let length: Option<u64> = resp
            .headers()
            .get("content-length")
            .and_then(|v| v.to_str().ok()?.parse().ok());
        let total = length.map(|l| if resumed { l + have } else { l });
        let mut out = std::fs::OpenOptions::new()
            .create(true)
            .append(resumed)
            .write(true)
            .truncate(!resumed)
            .open(&partial)
            .map_err(VisionError::io(&partial))?;
        let mut got = if resumed { have } else { 0 };
        let mut body = resp.body_mut().with_config().limit(1 << 32).reader();
        let mut buf = vec![0u8; 1 << 20];
        let outcome = loop {
            match body.read(&mut buf) {
                Ok(0) => break Ok(()),
                Ok(n) => {
                    out.write_all(&buf[..n])
                        .map_err(VisionError::io(&partial))?;
                    got += n as u64;
                    if let Some(t) = total {
                        progress.step(got as usize, t as usize);
                    }
                }
                Err(e) => break Err(e.to_string()),
            }
        };
        out.sync_all().map_err(VisionError::io(&partial))?;
        match (outcome, total) {
            (Ok(()), Some(t)) if got < t => {
                last_error = format!("the connection closed after {got} of {t} bytes")
            }
            (Ok(()), _) => {
                last_error.clear();
                break;
            }
            (Err(e), _) => last_error = format!("{e} after {got} bytes"),
        }
    }
    if !last_error.is_empty() {
        return Err(err(format!(
            "{last_error}; {} is kept: run again to resume",
            partial.display()
        )));
    }
    std::fs::rename(&partial, dest).map_err(VisionError::io(dest))
}

fn partial_path(p: &Path) -> PathBuf {
    let mut s = p.as_os_str().to_owned();
    s.push(".partial");
    PathBuf::from(s)
}

/// `<dir>/.<name>.tmp.<pid>`: the form `ecnp_core::io::remove_stale_temporaries` knows, so a
/// killed install's folder is removed by the next one.
fn tmp_path(p: &Path) -> PathBuf {
    let name = p.file_name().unwrap_or_default().to_string_lossy();
    p.with_file_name(format!(".{name}.tmp.{}", std::process::id()))
}

/// Check `archive` against `pins`, load it fully, then unpack its batch files into
/// `root/cifar-10-batches-bin` through a temporary folder and a rename. On any failure nothing is
/// left under `root` but what was there before. Returns the installed folder.
pub fn install_archive(archive: &Path, root: &Path, pins: &Pins) -> Result<PathBuf, VisionError> {
    verify(archive, pins)?;
    let data = Source::Archive(archive.to_path_buf()).load()?;
    std::fs::create_dir_all(root).map_err(VisionError::io(root))?;
    let dest = root.join(ARCHIVE_DIR);
    ecnp_core::io::remove_stale_temporaries(root);
    let tmp = tmp_path(&dest);
    let _ = std::fs::remove_dir_all(&tmp);
    std::fs::create_dir_all(&tmp).map_err(VisionError::io(&tmp))?;
    let write = || -> Result<(), VisionError> {
        let f = std::fs::File::open(archive).map_err(VisionError::io(archive))?;
        let mut tar = tar::Archive::new(flate2::read::GzDecoder::new(f));
        // A corrupt archive's error can quote its bytes: keep the message one readable line.
        let readable = |why: String| {
            why.chars()
                .map(|c| {
                    if c.is_control() || c == '\u{FFFD}' {
                        '?'
                    } else {
                        c
                    }
                })
                .take(200)
                .collect::<String>()
        };
        let bad = |e: std::io::Error| VisionError::Archive {
            file: archive.to_path_buf(),
            why: readable(e.to_string()),
        };
        for entry in tar.entries().map_err(bad)? {
            let mut entry = entry.map_err(bad)?;
            let name = entry.path().map_err(bad)?.to_string_lossy().into_owned();
            let base = name.rsplit('/').next().unwrap_or("").to_string();
            if base.ends_with(".bin") || base.ends_with(".txt") || base.ends_with(".html") {
                let target = tmp.join(&base);
                let mut out = std::fs::File::create(&target).map_err(VisionError::io(&target))?;
                std::io::copy(&mut entry, &mut out).map_err(bad)?;
            }
        }
        // What was unpacked must load exactly as the archive did.
        let again = Source::Dir(tmp.clone()).load()?;
        if again != data {
            return Err(VisionError::Archive {
                file: archive.to_path_buf(),
                why: "unpacked files differ from the archive".into(),
            });
        }
        Ok(())
    };
    if let Err(e) = write() {
        let _ = std::fs::remove_dir_all(&tmp);
        return Err(e);
    }
    let _ = std::fs::remove_dir_all(&dest);
    std::fs::rename(&tmp, &dest).map_err(VisionError::io(&dest))?;
    Ok(dest)
}

/// Fetch the archive from `origin` into `root`, verify and install it; the archive is removed after
/// a successful install (a downloaded one that fails its checksums too, so the next try starts
/// clean). Returns the installed folder.
pub fn fetch(
    root: &Path,
    origin: &CifarOrigin,
    progress: &mut dyn Progress,
) -> Result<PathBuf, VisionError> {
    std::fs::create_dir_all(root).map_err(VisionError::io(root))?;
    if !origin.is_url() {
        let local = Path::new(&origin.location);
        if !local.is_file() {
            return Err(VisionError::Download {
                url: origin.location.clone(),
                why: format!("no such file; {URL_ENV} names a local archive or an http(s) address"),
            });
        }
        return install_archive(local, root, &origin.pins);
    }
    let archive = root.join(ARCHIVE_NAME);
    if !archive.exists() {
        let offline = format!(
            "put {ARCHIVE_NAME} at {}, or point {URL_ENV} at a mirror or a local copy",
            archive.display()
        );
        download(&origin.location, &archive, &offline, progress)?;
    }
    match install_archive(&archive, root, &origin.pins) {
        Ok(dest) => {
            let _ = std::fs::remove_file(&archive);
            Ok(dest)
        }
        Err(e) => {
            let _ = std::fs::remove_file(&archive);
            Err(e)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::cifar::{TEST_FILE, TRAIN_FILES};
    use crate::data::synthetic::batch_bytes;

    fn make_archive(path: &Path, truncate_to: Option<usize>) {
        let mut raw = vec![];
        {
            let gz = flate2::write::GzEncoder::new(&mut raw, flate2::Compression::fast());
            let mut tar = tar::Builder::new(gz);
            for (i, name) in TRAIN_FILES.iter().chain([TEST_FILE].iter()).enumerate() {
                let bytes = batch_bytes(i as u64);
                let mut h = tar::Header::new_gnu();
                h.set_size(bytes.len() as u64);
                h.set_mode(0o644);
                h.set_cksum();
                tar.append_data(&mut h, format!("{ARCHIVE_DIR}/{name}"), bytes.as_slice())
                    .unwrap();
            }
            tar.into_inner().unwrap().finish().unwrap();
        }
        if let Some(n) = truncate_to {
            raw.truncate(n);
        }
        std::fs::write(path, raw).unwrap();
    }

    #[test]
    fn install_checks_md5_then_unpacks_atomically() {
        let tmp = tempfile::tempdir().unwrap();
        let archive = tmp.path().join(ARCHIVE_NAME);
        make_archive(&archive, None);
        let root = tmp.path().join("cache");

        let err = install_archive(&archive, &root, &Pins::official())
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("SHA-256")
                && err.contains(&format!("does not match the pinned {OFFICIAL_SHA256}")),
            "{err}"
        );
        assert!(!root.exists(), "nothing installed on a checksum failure");

        let md5 = md5_file(&archive).unwrap();
        // A killed install's half-unpacked folder (process 4,000,000,000 cannot exist) goes.
        let dead = root.join(format!(".{ARCHIVE_DIR}.tmp.4000000000"));
        std::fs::create_dir_all(&dead).unwrap();
        std::fs::write(dead.join("data_batch_1.bin"), b"half").unwrap();
        let dest = install_archive(
            &archive,
            &root,
            &Pins {
                sha256: None,
                md5: Some(md5),
            },
        )
        .unwrap();
        let from_dir = Source::Dir(dest.clone()).load().unwrap();
        let from_archive = Source::Archive(archive.clone()).load().unwrap();
        assert_eq!(from_dir, from_archive);
        assert_eq!(from_dir.train.len(), 50_000);
        let leftovers: Vec<_> = std::fs::read_dir(&root)
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(leftovers, vec![std::ffi::OsString::from(ARCHIVE_DIR)]);
    }

    #[test]
    fn truncated_archive_is_named() {
        let tmp = tempfile::tempdir().unwrap();
        let archive = tmp.path().join(ARCHIVE_NAME);
        make_archive(&archive, Some(200_000));
        let err = Source::Archive(archive.clone())
            .load()
            .unwrap_err()
            .to_string();
        assert!(
            err.starts_with(&format!("{}: ", archive.display())),
            "{err}"
        );
        assert!(
            err.contains("truncated or corrupt") || err.contains("expected 30730000 bytes"),
            "{err}"
        );
        let md5 = md5_file(&archive).unwrap();
        let root = tmp.path().join("cache");
        assert!(
            install_archive(
                &archive,
                &root,
                &Pins {
                    sha256: None,
                    md5: Some(md5)
                }
            )
            .is_err()
        );
        assert!(!root.exists(), "nothing installed from a truncated archive");
    }
}
