//! The prepared cache: CIFAR-10's two splits as the normalised `f32` images training and
//! evaluation read, written once per machine and data set and memory-mapped read-only by every
//! worker after that, so that a worker's data cost is a page-in shared with the others, not a
//! conversion of 61,440,000 pixels of its own (measured in `docs/timings.md`).
//!
//! One file per data set, `<cache>/prepared/cifar10-<fingerprint>.f32`:
//! `ecnp-prepared-cifar10 v1\n`, a JSON header line, zero padding to 64 bytes, then the training
//! images `[50000, 3, 32, 32]` and the test images `[10000, 3, 32, 32]`, `f32` little-endian.
//! The header holds the normalisation, the image counts, the XXH3-64 of the source's labels and
//! pixels (so a file written from other data, even data of the same fingerprint, is never read)
//! and the XXH3-64 of the body (so a truncated or damaged file is never read): both are checked
//! on every open, at memory bandwidth. A file that fails a check is written again; a cache that
//! cannot be written falls back to the same tensors built in memory, and says why.
//!
//! The bytes are exactly [`Split::to_tensors`]'s, so a model trains on the same numbers either
//! way (a test checks every bit).

use std::io::Write;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use tch::{Device, Kind, Tensor};

use super::cifar::{Cifar10, IMAGE_BYTES, Normalization, Split};

/// The folder under the cache root.
pub const PREPARED_DIR: &str = "prepared";
/// The file's first line.
const MAGIC: &[u8] = b"ecnp-prepared-cifar10 v1\n";
/// The body starts at a multiple of this (a float array aligned for every SIMD width).
const ALIGN: usize = 64;

/// What the header line records.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
struct Header {
    /// The data's fingerprint (also in the file name).
    fingerprint: String,
    /// The normalisation the images were made with.
    normalization: Normalization,
    /// Training images.
    train: usize,
    /// Test images.
    test: usize,
    /// XXH3-64 of the source labels and pixels, hex.
    source_xxh3: String,
    /// XXH3-64 of the body, hex.
    body_xxh3: String,
}

/// Where a [`Prepared`]'s images came from.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum PreparedOrigin {
    /// An existing cache file, mapped.
    Mapped(PathBuf),
    /// Written now (there was none), then mapped.
    Written(PathBuf),
    /// Written again now (the file there failed a check), then mapped.
    Rewritten {
        /// The file.
        path: PathBuf,
        /// The check it failed.
        why: String,
    },
    /// Built in memory: the cache could not be written.
    InMemory {
        /// Why not.
        why: String,
    },
}

impl PreparedOrigin {
    /// One line for the run's log.
    pub fn describe(&self) -> String {
        match self {
            PreparedOrigin::Mapped(p) => format!("prepared images mapped from {}", p.display()),
            PreparedOrigin::Written(p) => format!(
                "prepared images written to {} (once per machine and data set)",
                p.display()
            ),
            PreparedOrigin::Rewritten { path, why } => format!(
                "prepared images written again to {} ({why})",
                path.display()
            ),
            PreparedOrigin::InMemory { why } => {
                format!("prepared images built in memory: the cache could not be used ({why})")
            }
        }
    }
}

/// Both splits' normalised images, `[N, 3, 32, 32]` `f32` on the CPU.
pub struct Prepared {
    train: Tensor,
    test: Tensor,
    /// Where they came from.
    pub origin: PreparedOrigin,
}

/// Which split.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Which {
    /// The 50,000 training images.
    Train,
    /// The 10,000 test images.
    Test,
}

impl Prepared {
    /// Both splits converted in memory (no cache).
    pub fn in_memory(data: &Cifar10, norm: &Normalization, why: String) -> Prepared {
        let (train, _) = data.train.to_tensors(norm, Device::Cpu);
        let (test, _) = data.test.to_tensors(norm, Device::Cpu);
        Prepared {
            train,
            test,
            origin: PreparedOrigin::InMemory { why },
        }
    }

    /// [`Prepared::open_or_write`] in the user cache's [`PREPARED_DIR`] (`$ECNP_CACHE/prepared`).
    pub fn open_in_cache(data: &Cifar10, norm: &Normalization, fingerprint: &str) -> Prepared {
        Prepared::open_or_write(
            &super::cache_root().join(PREPARED_DIR),
            data,
            norm,
            fingerprint,
        )
    }

    /// The cache file for `fingerprint` under `dir` mapped (written first if missing or failing a
    /// check), or, if the cache cannot be written, the same images built in memory.
    pub fn open_or_write(
        dir: &Path,
        data: &Cifar10,
        norm: &Normalization,
        fingerprint: &str,
    ) -> Prepared {
        let path = dir.join(format!("cifar10-{fingerprint}.f32"));
        let expected = Header {
            fingerprint: fingerprint.to_string(),
            normalization: *norm,
            train: data.train.len(),
            test: data.test.len(),
            source_xxh3: format!("{:016x}", source_hash(data)),
            body_xxh3: String::new(),
        };
        let rewritten = match map(&path, &expected) {
            Ok(p) => return p,
            Err(Missing) => None,
            Err(Failed(why)) => Some(why),
        };
        // A process killed while writing leaves a temporary as large as the cache (737 MB): the
        // dead ones' go before another is written.
        ecnp_core::io::remove_stale_temporaries(dir);
        let written = write(&path, data, norm, expected.clone())
            .map_err(|e| format!("writing {}: {e}", path.display()));
        let mapped = written.and_then(|()| map(&path, &expected).map_err(|e| e.why()));
        // After the mapping: another process's prune cannot take this file before it is mapped.
        prune(dir, &path);
        match mapped {
            Ok(mut p) => {
                p.origin = match rewritten {
                    None => PreparedOrigin::Written(path),
                    Some(why) => PreparedOrigin::Rewritten { path, why },
                };
                p
            }
            Err(why) => Prepared::in_memory(data, norm, why),
        }
    }

    /// The log's line on where the images came from when they were not simply mapped (written now,
    /// written again, or built in memory, and why).
    pub fn note(&self) -> Option<String> {
        (!matches!(self.origin, PreparedOrigin::Mapped(_))).then(|| self.origin.describe())
    }

    /// One split's images (a view of the mapping; read-only: no in-place operation may touch it).
    ///
    /// # Shapes
    /// → `[N, 3, 32, 32]`
    pub fn images(&self, which: Which) -> &Tensor {
        match which {
            Which::Train => &self.train,
            Which::Test => &self.test,
        }
    }

    /// The images of `split`'s `indices` (all of them: the split's own tensor, no copy) on
    /// `device`, with their labels.
    ///
    /// # Shapes
    /// → (`[n, 3, 32, 32]`, `[n]`)
    pub fn select(
        &self,
        which: Which,
        split: &Split,
        indices: Option<&[usize]>,
        device: Device,
    ) -> (Tensor, Tensor) {
        let all = self.images(which);
        let (images, labels) = match indices {
            None => (all.shallow_clone(), Tensor::from_slice(&split.labels)),
            Some(ix) => {
                let idx: Vec<i64> = ix.iter().map(|&i| i as i64).collect();
                let labels: Vec<u8> = ix.iter().map(|&i| split.labels[i]).collect();
                (
                    all.index_select(0, &Tensor::from_slice(&idx)),
                    Tensor::from_slice(&labels),
                )
            }
        };
        (
            images.to_device(device),
            labels.to_kind(Kind::Int64).to_device(device),
        )
    }
}

/// Cache files kept per machine (each 737 MB for CIFAR-10): the newest, so that tests on several
/// synthetic data sets do not fill the user cache.
const KEEP: usize = 3;

/// Remove all but the [`KEEP`] newest cache files in `dir` besides `keep` (a process that maps one
/// keeps its pages: the file goes only when it unmaps).
fn prune(dir: &Path, keep: &Path) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    let mut files: Vec<(std::time::SystemTime, PathBuf)> = entries
        .filter_map(|e| e.ok())
        .map(|e| e.path())
        .filter(|p| {
            p != keep
                && p.file_name().is_some_and(|n| {
                    n.to_string_lossy().starts_with("cifar10-")
                        && n.to_string_lossy().ends_with(".f32")
                })
        })
        .filter_map(|p| Some((std::fs::metadata(&p).ok()?.modified().ok()?, p)))
        .collect();
    files.sort_by_key(|f| std::cmp::Reverse(f.0));
    for (_, p) in files.into_iter().skip(KEEP - 1) {
        let _ = std::fs::remove_file(p);
    }
}

/// Why a cache file could not be mapped.
enum MapError {
    /// No file.
    Missing,
    /// A file that failed a check.
    Failed(String),
}
use MapError::{Failed, Missing};

impl MapError {
    fn why(self) -> String {
        match self {
            Missing => "the file written is gone".into(),
            Failed(why) => why,
        }
    }
}

/// XXH3-64 of every label and pixel of both splits.
fn source_hash(data: &Cifar10) -> u64 {
    let mut h = xxhash_rust::xxh3::Xxh3::new();
    for s in [&data.train, &data.test] {
        h.update(&s.labels);
        h.update(&s.pixels);
    }
    h.digest()
}

fn body_offset(header_line: &[u8]) -> usize {
    (MAGIC.len() + header_line.len()).div_ceil(ALIGN) * ALIGN
}

/// Map `path` and check it against `expected` (all but its body checksum, which the file holds).
fn map(path: &Path, expected: &Header) -> Result<Prepared, MapError> {
    let file = match std::fs::File::open(path) {
        Ok(f) => f,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Err(Missing),
        Err(e) => return Err(Failed(format!("unreadable: {e}"))),
    };
    // SAFETY: the cache is written whole to a temporary and renamed into place, never modified in
    // place; a file replaced by a later write keeps this mapping's inode alive.
    let mmap = unsafe { memmap2::Mmap::map(&file) }
        .map_err(|e| Failed(format!("cannot be mapped: {e}")))?;
    let bytes: &[u8] = &mmap;
    let rest = bytes
        .strip_prefix(MAGIC)
        .ok_or_else(|| Failed("not a prepared-cache file of this version".into()))?;
    let line_end = rest
        .iter()
        .position(|&b| b == b'\n')
        .ok_or_else(|| Failed("no header line".into()))?;
    let header: Header = serde_json::from_slice(&rest[..line_end])
        .map_err(|e| Failed(format!("unreadable header: {e}")))?;
    if (Header {
        body_xxh3: String::new(),
        ..header.clone()
    }) != *expected
    {
        return Err(Failed(
            "made from other data or another normalisation".into(),
        ));
    }
    let offset = body_offset(&rest[..=line_end]);
    let floats = IMAGE_BYTES * (header.train + header.test);
    if bytes.len() != offset + 4 * floats {
        return Err(Failed(format!(
            "{} bytes, expected {}",
            bytes.len(),
            offset + 4 * floats
        )));
    }
    let body = &bytes[offset..];
    if format!("{:016x}", xxhash_rust::xxh3::xxh3_64(body)) != header.body_xxh3 {
        return Err(Failed("its body fails its checksum".into()));
    }
    // The mapping lives as long as the process: the tensors below are views of it, and views of
    // them (a batch, a narrow) may be held anywhere. One mapping per file and process.
    let body: &'static [u8] = leak(path, mmap, offset);
    let view = |start: usize, n: usize| {
        let ptr = body[start..].as_ptr();
        // SAFETY: `ptr` points at `n` images of f32 inside a mapping that is never unmapped; the
        // offset is a multiple of 64 and every image 12,288 bytes, so the floats are aligned.
        unsafe { Tensor::from_blob(ptr, &[n as i64, 3, 32, 32], &[], Kind::Float, Device::Cpu) }
    };
    let train = view(0, header.train);
    let test = view(4 * IMAGE_BYTES * header.train, header.test);
    Ok(Prepared {
        train,
        test,
        origin: PreparedOrigin::Mapped(path.to_path_buf()),
    })
}

/// Keep `mmap` for the rest of the process and return its bytes from `offset`: a process maps each
/// cache file once (a second open of the same path, unchanged, reuses the first mapping). A file is
/// only ever replaced by a rename, so a kept mapping stays valid: it holds the old file.
fn leak(path: &Path, mmap: memmap2::Mmap, offset: usize) -> &'static [u8] {
    use std::collections::HashMap;
    use std::sync::{Mutex, OnceLock};
    static MAPS: OnceLock<Mutex<HashMap<(PathBuf, usize), &'static memmap2::Mmap>>> =
        OnceLock::new();
    let mut maps = MAPS
        .get_or_init(Default::default)
        .lock()
        .unwrap_or_else(|e| e.into_inner());
    let key = (path.to_path_buf(), mmap.len());
    let kept: &'static memmap2::Mmap = match maps.get(&key) {
        // The header holds both checksums: the same header is the same file.
        Some(m) if m[..offset] == mmap[..offset] => m,
        _ => {
            let m: &'static memmap2::Mmap = Box::leak(Box::new(mmap));
            maps.insert(key, m);
            m
        }
    };
    &kept[offset..]
}

/// Write the cache file for `data` (atomically: a temporary renamed into place).
fn write(
    path: &Path,
    data: &Cifar10,
    norm: &Normalization,
    mut header: Header,
) -> std::io::Result<()> {
    if cfg!(target_endian = "big") {
        return Err(std::io::Error::other(
            "the prepared cache is little-endian only",
        ));
    }
    let to_vec = |s: &Split| -> std::io::Result<Vec<f32>> {
        let (images, _) = s.to_tensors(norm, Device::Cpu);
        Vec::<f32>::try_from(images.contiguous().view(-1)).map_err(std::io::Error::other)
    };
    let (train, test) = (to_vec(&data.train)?, to_vec(&data.test)?);
    // SAFETY: any f32 is 4 plain bytes, and on this (little-endian) target they are already the
    // file's byte order: a view, not a second 737 MB copy.
    let as_bytes = |v: &[f32]| -> &[u8] {
        unsafe { std::slice::from_raw_parts(v.as_ptr().cast::<u8>(), std::mem::size_of_val(v)) }
    };
    let (train, test) = (as_bytes(&train), as_bytes(&test));
    let mut h = xxhash_rust::xxh3::Xxh3::new();
    h.update(train);
    h.update(test);
    header.body_xxh3 = format!("{:016x}", h.digest());
    let mut line = serde_json::to_vec(&header).map_err(std::io::Error::other)?;
    line.push(b'\n');
    let pad = body_offset(&line) - MAGIC.len() - line.len();
    ecnp_core::io::write_atomic_with(path, |f| {
        f.write_all(MAGIC)?;
        f.write_all(&line)?;
        f.write_all(&vec![0; pad])?;
        f.write_all(train)?;
        f.write_all(test)
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::synthetic;

    fn small() -> Cifar10 {
        let dir = tempfile::tempdir().unwrap();
        synthetic::write_dir(dir.path(), 5).unwrap();
        let full = crate::data::Source::find(dir.path(), "test")
            .unwrap()
            .load()
            .unwrap();
        Cifar10 {
            train: full.train.first_per_class(30),
            test: full.test.first_per_class(7),
        }
    }

    fn same_bits(a: &Tensor, b: &Tensor) -> bool {
        a.size() == b.size()
            && Vec::<f32>::try_from(a.view(-1))
                .unwrap()
                .iter()
                .zip(Vec::<f32>::try_from(b.view(-1)).unwrap())
                .all(|(x, y)| x.to_bits() == y.to_bits())
    }

    #[test]
    fn the_cache_holds_to_tensors_bits_and_is_written_once_then_mapped() {
        let data = small();
        let norm = data.train.channel_stats();
        let root = tempfile::tempdir().unwrap();
        let first = Prepared::open_or_write(root.path(), &data, &norm, "abc");
        assert!(
            matches!(first.origin, PreparedOrigin::Written(_)),
            "{:?}",
            first.origin
        );
        let second = Prepared::open_or_write(root.path(), &data, &norm, "abc");
        assert!(
            matches!(second.origin, PreparedOrigin::Mapped(_)),
            "{:?}",
            second.origin
        );
        // Only a cache not simply mapped has a line for the log.
        assert_eq!((first.note().is_some(), second.note()), (true, None));
        for (which, split) in [(Which::Train, &data.train), (Which::Test, &data.test)] {
            let (want, labels) = split.to_tensors(&norm, Device::Cpu);
            assert!(same_bits(second.images(which), &want));
            // A subset is the same bits as converting the subset itself.
            let ix = split.first_per_class_indices(3);
            let (sub, sub_labels) = second.select(which, split, Some(&ix), Device::Cpu);
            let (want_sub, want_labels) = split.first_per_class(3).to_tensors(&norm, Device::Cpu);
            assert!(same_bits(&sub, &want_sub));
            assert_eq!(sub_labels, want_labels);
            assert_eq!(second.select(which, split, None, Device::Cpu).1, labels);
        }
        // Files are written whole: no temporary is left.
        let names = || {
            let mut v: Vec<String> = std::fs::read_dir(root.path())
                .unwrap()
                .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
                .collect();
            v.sort();
            v
        };
        assert_eq!(names(), ["cifar10-abc.f32"]);
        // At most KEEP files: a fourth data set's file replaces the oldest.
        for (i, fp) in ["b", "c", "d"].into_iter().enumerate() {
            std::thread::sleep(std::time::Duration::from_millis(20));
            let mut other = data.clone();
            other.test.pixels[i] ^= 1;
            drop(Prepared::open_or_write(root.path(), &other, &norm, fp));
        }
        assert_eq!(names(), ["cifar10-b.f32", "cifar10-c.f32", "cifar10-d.f32"]);
    }

    #[test]
    fn a_dead_writers_temporary_is_removed_and_a_live_ones_kept() {
        // Once a SIGKILL while writing left a 737 MB temporary that nothing removed.
        let data = small();
        let norm = data.train.channel_stats();
        let root = tempfile::tempdir().unwrap();
        // No process has id 4,000,000,000 (Linux's pid_max is at most 2²²); process 1 is alive.
        let (dead, live) = (
            root.path().join(".cifar10-abc.f32.0.tmp.4000000000"),
            root.path().join(".cifar10-abc.f32.0.tmp.1"),
        );
        std::fs::write(&dead, vec![0u8; 4096]).unwrap();
        std::fs::write(&live, b"being written").unwrap();
        drop(Prepared::open_or_write(root.path(), &data, &norm, "abc"));
        assert!(!dead.exists(), "the dead writer's temporary is gone");
        assert!(live.exists(), "a live writer's is left alone");
    }

    /// Replace `path` as the cache itself does, by a rename (a mapping kept by this process keeps
    /// the old file).
    fn replace(path: &Path, bytes: &[u8]) {
        ecnp_core::io::write_atomic(path, bytes).unwrap();
    }

    #[test]
    fn a_damaged_file_or_other_data_is_never_read() {
        let data = small();
        let norm = data.train.channel_stats();
        let root = tempfile::tempdir().unwrap();
        let path = root.path().join("cifar10-abc.f32");
        drop(Prepared::open_or_write(root.path(), &data, &norm, "abc"));
        // One flipped byte in the body: written again.
        let mut bytes = std::fs::read(&path).unwrap();
        let last = bytes.len() - 1;
        bytes[last] ^= 0x40;
        replace(&path, &bytes);
        let p = Prepared::open_or_write(root.path(), &data, &norm, "abc");
        assert!(
            matches!(&p.origin, PreparedOrigin::Rewritten { why, .. } if why.contains("checksum")),
            "{:?}",
            p.origin
        );
        // Truncated: written again.
        replace(&path, &bytes[..bytes.len() / 2]);
        let p = Prepared::open_or_write(root.path(), &data, &norm, "abc");
        assert!(
            matches!(&p.origin, PreparedOrigin::Rewritten { why, .. } if why.contains("bytes, expected")),
            "{:?}",
            p.origin
        );
        // The same fingerprint from other pixels: not read as this data's.
        let mut other = data.clone();
        other.train.pixels[5] ^= 1;
        let p = Prepared::open_or_write(root.path(), &other, &norm, "abc");
        assert!(
            matches!(&p.origin, PreparedOrigin::Rewritten { why, .. } if why.contains("other data")),
            "{:?}",
            p.origin
        );
        let (want, _) = other.train.to_tensors(&norm, Device::Cpu);
        assert!(same_bits(p.images(Which::Train), &want));
        // A cache that cannot be written: the same images, built in memory, and why.
        let blocked = root.path().join("a-file");
        std::fs::write(&blocked, b"").unwrap();
        let p = Prepared::open_or_write(&blocked.join("below"), &data, &norm, "abc");
        assert!(
            matches!(&p.origin, PreparedOrigin::InMemory { why } if why.contains("writing")),
            "{:?}",
            p.origin
        );
        assert!(same_bits(
            p.images(Which::Test),
            &data.test.to_tensors(&norm, Device::Cpu).0
        ));
    }
}
