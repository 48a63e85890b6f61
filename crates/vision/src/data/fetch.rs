//! `ecnp data fetch`: download the official CIFAR-10 binary archive, check its MD5 and unpack it
//! atomically into the user cache (a temporary folder, checked by a full load, then renamed).

use std::io::{Read, Write};
use std::path::{Path, PathBuf};

use md5::{Digest, Md5};

use crate::data::cifar::{ARCHIVE_DIR, ARCHIVE_NAME, Source};
use crate::error::VisionError;

/// The official archive's address.
pub const OFFICIAL_URL: &str = "https://www.cs.toronto.edu/~kriz/cifar-10-binary.tar.gz";
/// Its published MD5.
pub const OFFICIAL_MD5: &str = "c32a1d4ab5d03f1284b67883e8d87530";

/// MD5 of a file, as lower-case hex.
pub fn md5_file(path: &Path) -> Result<String, VisionError> {
    let mut f = std::fs::File::open(path).map_err(VisionError::io(path))?;
    let mut h = Md5::new();
    let mut buf = vec![0u8; 1 << 20];
    loop {
        let n = f.read(&mut buf).map_err(VisionError::io(path))?;
        if n == 0 {
            break;
        }
        h.update(&buf[..n]);
    }
    Ok(format!("{:x}", h.finalize()))
}

/// Download `url` to `dest` (via a temporary file beside it).
pub fn download(url: &str, dest: &Path) -> Result<(), VisionError> {
    let err = |why: String| VisionError::Download { url: url.to_string(), why };
    let mut resp = ureq::get(url).call().map_err(|e| err(e.to_string()))?;
    let tmp = tmp_path(dest);
    let mut out = std::fs::File::create(&tmp).map_err(VisionError::io(&tmp))?;
    let mut body = resp.body_mut().with_config().limit(512 << 20).reader();
    let mut buf = vec![0u8; 1 << 20];
    loop {
        let n = body.read(&mut buf).map_err(|e| err(e.to_string()))?;
        if n == 0 {
            break;
        }
        out.write_all(&buf[..n]).map_err(VisionError::io(&tmp))?;
    }
    out.sync_all().map_err(VisionError::io(&tmp))?;
    std::fs::rename(&tmp, dest).map_err(VisionError::io(dest))
}

fn tmp_path(p: &Path) -> PathBuf {
    let mut s = p.as_os_str().to_owned();
    s.push(format!(".tmp.{}", std::process::id()));
    PathBuf::from(s)
}

/// Check `archive` against `expected_md5`, load it fully, then unpack its batch files into
/// `root/cifar-10-batches-bin` through a temporary folder and a rename. On any failure nothing is
/// left under `root` but what was there before. Returns the installed folder.
pub fn install_archive(archive: &Path, root: &Path, expected_md5: &str) -> Result<PathBuf, VisionError> {
    let found = md5_file(archive)?;
    if found != expected_md5 {
        return Err(VisionError::Checksum { file: archive.to_path_buf(), expected: expected_md5.to_string(), found });
    }
    let data = Source::Archive(archive.to_path_buf()).load()?;
    std::fs::create_dir_all(root).map_err(VisionError::io(root))?;
    let dest = root.join(ARCHIVE_DIR);
    let tmp = tmp_path(&dest);
    let _ = std::fs::remove_dir_all(&tmp);
    std::fs::create_dir_all(&tmp).map_err(VisionError::io(&tmp))?;
    let write = || -> Result<(), VisionError> {
        let f = std::fs::File::open(archive).map_err(VisionError::io(archive))?;
        let mut tar = tar::Archive::new(flate2::read::GzDecoder::new(f));
        // A corrupt archive's error can quote its bytes: keep the message one readable line.
        let readable = |why: String| why.chars().map(|c| if c.is_control() || c == '\u{FFFD}' { '?' } else { c }).take(200).collect::<String>();
        let bad = |e: std::io::Error| VisionError::Archive { file: archive.to_path_buf(), why: readable(e.to_string()) };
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
            return Err(VisionError::Archive { file: archive.to_path_buf(), why: "unpacked files differ from the archive".into() });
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

/// Download the official archive into `root`, verify and install it; the archive is removed after a
/// successful install. Returns the installed folder.
pub fn fetch_official(root: &Path) -> Result<PathBuf, VisionError> {
    std::fs::create_dir_all(root).map_err(VisionError::io(root))?;
    let archive = root.join(ARCHIVE_NAME);
    if !archive.exists() || md5_file(&archive)? != OFFICIAL_MD5 {
        download(OFFICIAL_URL, &archive)?;
    }
    let dest = install_archive(&archive, root, OFFICIAL_MD5)?;
    let _ = std::fs::remove_file(&archive);
    Ok(dest)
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
                tar.append_data(&mut h, format!("{ARCHIVE_DIR}/{name}"), bytes.as_slice()).unwrap();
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

        let err = install_archive(&archive, &root, OFFICIAL_MD5).unwrap_err().to_string();
        assert!(err.contains("does not match the official c32a1d4ab5d03f1284b67883e8d87530"), "{err}");
        assert!(!root.exists(), "nothing installed on a checksum failure");

        let md5 = md5_file(&archive).unwrap();
        let dest = install_archive(&archive, &root, &md5).unwrap();
        let from_dir = Source::Dir(dest.clone()).load().unwrap();
        let from_archive = Source::Archive(archive.clone()).load().unwrap();
        assert_eq!(from_dir, from_archive);
        assert_eq!(from_dir.train.len(), 50_000);
        let leftovers: Vec<_> = std::fs::read_dir(&root).unwrap().map(|e| e.unwrap().file_name()).collect();
        assert_eq!(leftovers, vec![std::ffi::OsString::from(ARCHIVE_DIR)]);
    }

    #[test]
    fn truncated_archive_is_named() {
        let tmp = tempfile::tempdir().unwrap();
        let archive = tmp.path().join(ARCHIVE_NAME);
        make_archive(&archive, Some(200_000));
        let err = Source::Archive(archive.clone()).load().unwrap_err().to_string();
        assert!(err.starts_with(&format!("{}: ", archive.display())), "{err}");
        assert!(err.contains("truncated or corrupt") || err.contains("expected 30730000 bytes"), "{err}");
        let md5 = md5_file(&archive).unwrap();
        let root = tmp.path().join("cache");
        assert!(install_archive(&archive, &root, &md5).is_err());
        assert!(!root.exists(), "nothing installed from a truncated archive");
    }
}
