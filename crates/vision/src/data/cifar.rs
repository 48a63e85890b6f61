//! CIFAR-10 in the official binary layout.
//!
//! A batch file holds 10,000 records of 3,073 bytes: one label byte (0..=9) and 3,072 pixel bytes in
//! CHW order (1,024 R, 1,024 G, 1,024 B, each 32×32 row-major). The training split is
//! `data_batch_1.bin` … `data_batch_5.bin`, the test split `test_batch.bin`. The same files are read
//! from an extracted folder or straight from the official `cifar-10-binary.tar.gz`.
//!
//! Every file is checked whole before anything is returned: a wrong size, a label above 9 or a
//! truncated archive is one [`VisionError`] naming the file, what was expected and what was found.

use std::fs::File;
use std::io::Read;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use tch::{Device, Kind, Tensor};

use crate::error::VisionError;

/// Bytes per image (3 × 32 × 32).
pub const IMAGE_BYTES: usize = 3 * 32 * 32;
/// Bytes per record (label + image).
pub const RECORD_BYTES: usize = 1 + IMAGE_BYTES;
/// Records per batch file.
pub const RECORDS_PER_FILE: usize = 10_000;
/// Number of classes.
pub const CLASSES: usize = 10;
/// The training batch files, in order.
pub const TRAIN_FILES: [&str; 5] = [
    "data_batch_1.bin",
    "data_batch_2.bin",
    "data_batch_3.bin",
    "data_batch_4.bin",
    "data_batch_5.bin",
];
/// The test batch file.
pub const TEST_FILE: &str = "test_batch.bin";
/// The folder name inside the official archive.
pub const ARCHIVE_DIR: &str = "cifar-10-batches-bin";
/// The official archive's file name.
pub const ARCHIVE_NAME: &str = "cifar-10-binary.tar.gz";

/// One split: labels and CHW pixel bytes, in file order.
#[derive(Clone, Debug, PartialEq)]
pub struct Split {
    /// One label per image, 0..=9.
    pub labels: Vec<u8>,
    /// `labels.len() × 3072` bytes.
    pub pixels: Vec<u8>,
}

impl Split {
    /// Number of images.
    pub fn len(&self) -> usize {
        self.labels.len()
    }

    /// Whether the split is empty.
    pub fn is_empty(&self) -> bool {
        self.labels.is_empty()
    }

    /// Images per class.
    pub fn class_counts(&self) -> [usize; CLASSES] {
        let mut c = [0; CLASSES];
        for &l in &self.labels {
            c[l as usize] += 1;
        }
        c
    }

    /// The first `per_class` images of each class (a preset's subset), or all of them for `None`.
    pub fn subset(&self, per_class: Option<usize>) -> Split {
        match per_class {
            Some(n) => self.first_per_class(n),
            None => self.clone(),
        }
    }

    /// The first `n` images of each class, in file order (the presets' subset).
    pub fn first_per_class(&self, n: usize) -> Split {
        let mut out = Split {
            labels: vec![],
            pixels: vec![],
        };
        for i in self.first_per_class_indices(n) {
            out.labels.push(self.labels[i]);
            out.pixels
                .extend_from_slice(&self.pixels[i * IMAGE_BYTES..(i + 1) * IMAGE_BYTES]);
        }
        out
    }

    /// Where [`Split::first_per_class`]'s images are in this split, in order.
    pub fn first_per_class_indices(&self, n: usize) -> Vec<usize> {
        let mut taken = [0usize; CLASSES];
        let mut out = vec![];
        for (i, &l) in self.labels.iter().enumerate() {
            if taken[l as usize] < n {
                taken[l as usize] += 1;
                out.push(i);
            }
        }
        out
    }

    /// Per-channel mean and (population) standard deviation of the pixels scaled to [0, 1].
    pub fn channel_stats(&self) -> Normalization {
        let mut sum = [0f64; 3];
        let mut sq = [0f64; 3];
        for img in self.pixels.chunks_exact(IMAGE_BYTES) {
            for (c, plane) in img.chunks_exact(1024).enumerate() {
                let mut s = 0u64;
                let mut q = 0u64;
                for &p in plane {
                    s += p as u64;
                    q += (p as u64) * (p as u64);
                }
                sum[c] += s as f64;
                sq[c] += q as f64;
            }
        }
        let n = (self.len() * 1024) as f64;
        let mut mean = [0f32; 3];
        let mut std = [0f32; 3];
        for c in 0..3 {
            let m = sum[c] / n / 255.0;
            let v = sq[c] / n / (255.0 * 255.0) - m * m;
            mean[c] = m as f32;
            std[c] = v.max(0.0).sqrt() as f32;
        }
        Normalization { mean, std }
    }

    /// The split as tensors: normalised images `[N, 3, 32, 32]` (`f32`) and labels `[N]` (`i64`).
    ///
    /// # Shapes
    /// → (`[N, 3, 32, 32]`, `[N]`)
    pub fn to_tensors(&self, norm: &Normalization, device: Device) -> (Tensor, Tensor) {
        let n = self.len() as i64;
        let raw = Tensor::from_slice(&self.pixels)
            .view([n, 3, 32, 32])
            .to_kind(Kind::Float)
            / 255.0;
        let mean = Tensor::from_slice(&norm.mean).view([1, 3, 1, 1]);
        let std = Tensor::from_slice(&norm.std).view([1, 3, 1, 1]);
        let images = ((raw - mean) / std).to_device(device);
        let labels = Tensor::from_slice(&self.labels)
            .to_kind(Kind::Int64)
            .to_device(device);
        (images, labels)
    }
}

/// Per-channel normalisation `(x/255 − mean)/std`, computed from the training split and stored with
/// every result that uses it.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Normalization {
    /// Channel means (R, G, B) of pixels in [0, 1].
    pub mean: [f32; 3],
    /// Channel standard deviations.
    pub std: [f32; 3],
}

/// CIFAR-10: both splits.
#[derive(Clone, Debug, PartialEq)]
pub struct Cifar10 {
    /// 50,000 training images.
    pub train: Split,
    /// 10,000 test images.
    pub test: Split,
}

/// Where the batch files are: an extracted folder or the official archive.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Source {
    /// A folder holding `data_batch_*.bin` and `test_batch.bin`.
    Dir(PathBuf),
    /// The official `.tar.gz`.
    Archive(PathBuf),
}

impl Source {
    /// Find CIFAR-10 at `path`: the archive itself, a folder of batch files, a folder holding
    /// `cifar-10-batches-bin/`, or a folder holding the archive. `origin` says where `path` came from,
    /// for the error message.
    pub fn find(path: &Path, origin: &str) -> Result<Source, VisionError> {
        let is_archive = |p: &Path| p.is_file() && p.to_string_lossy().ends_with(".tar.gz");
        if is_archive(path) {
            return Ok(Source::Archive(path.to_path_buf()));
        }
        if path.is_dir() {
            if path.join(TEST_FILE).exists() || path.join(TRAIN_FILES[0]).exists() {
                return Ok(Source::Dir(path.to_path_buf()));
            }
            let inner = path.join(ARCHIVE_DIR);
            if inner.join(TEST_FILE).exists() {
                return Ok(Source::Dir(inner));
            }
            let archive = path.join(ARCHIVE_NAME);
            if is_archive(&archive) {
                return Ok(Source::Archive(archive));
            }
        }
        Err(VisionError::NotFound {
            path: path.to_path_buf(),
            source_of_path: origin.to_string(),
        })
    }

    /// The path itself.
    pub fn path(&self) -> &Path {
        match self {
            Source::Dir(p) | Source::Archive(p) => p,
        }
    }

    /// Load and check both splits.
    pub fn load(&self) -> Result<Cifar10, VisionError> {
        match self {
            Source::Dir(dir) => load_dir(dir),
            Source::Archive(file) => load_archive(file),
        }
    }
}

/// Check one batch file's bytes and append its records to `split`.
pub fn parse_batch(file: &Path, bytes: &[u8], split: &mut Split) -> Result<(), VisionError> {
    let expected = (RECORDS_PER_FILE * RECORD_BYTES) as u64;
    if bytes.len() as u64 != expected {
        return Err(VisionError::BadSize {
            file: file.to_path_buf(),
            expected,
            found: bytes.len() as u64,
        });
    }
    for (record, rec) in bytes.chunks_exact(RECORD_BYTES).enumerate() {
        if rec[0] as usize >= CLASSES {
            return Err(VisionError::BadLabel {
                file: file.to_path_buf(),
                record,
                label: rec[0],
            });
        }
    }
    split.labels.reserve(RECORDS_PER_FILE);
    split.pixels.reserve(RECORDS_PER_FILE * IMAGE_BYTES);
    for rec in bytes.chunks_exact(RECORD_BYTES) {
        split.labels.push(rec[0]);
        split.pixels.extend_from_slice(&rec[1..]);
    }
    Ok(())
}

fn read_file(path: &Path) -> Result<Vec<u8>, VisionError> {
    if !path.exists() {
        return Err(VisionError::MissingFile {
            file: path.to_path_buf(),
        });
    }
    std::fs::read(path).map_err(VisionError::io(path))
}

fn load_dir(dir: &Path) -> Result<Cifar10, VisionError> {
    let mut train = Split {
        labels: vec![],
        pixels: vec![],
    };
    for name in TRAIN_FILES {
        let path = dir.join(name);
        parse_batch(&path, &read_file(&path)?, &mut train)?;
    }
    let mut test = Split {
        labels: vec![],
        pixels: vec![],
    };
    let path = dir.join(TEST_FILE);
    parse_batch(&path, &read_file(&path)?, &mut test)?;
    Ok(Cifar10 { train, test })
}

fn load_archive(file: &Path) -> Result<Cifar10, VisionError> {
    let archive_err = |why: String| VisionError::Archive {
        file: file.to_path_buf(),
        why,
    };
    let f = File::open(file).map_err(VisionError::io(file))?;
    let mut tar = tar::Archive::new(flate2::read::GzDecoder::new(f));
    let mut found: Vec<(String, Vec<u8>)> = vec![];
    for entry in tar.entries().map_err(|e| archive_err(e.to_string()))? {
        let mut entry = entry.map_err(|e| archive_err(e.to_string()))?;
        let name = entry
            .path()
            .map_err(|e| archive_err(e.to_string()))?
            .to_string_lossy()
            .into_owned();
        let base = name.rsplit('/').next().unwrap_or("").to_string();
        if base == TEST_FILE || TRAIN_FILES.contains(&base.as_str()) {
            let mut bytes = Vec::with_capacity(RECORDS_PER_FILE * RECORD_BYTES);
            entry
                .read_to_end(&mut bytes)
                .map_err(|e| archive_err(e.to_string()))?;
            found.push((base, bytes));
        }
    }
    let mut take = |name: &str| -> Result<Vec<u8>, VisionError> {
        let i = found
            .iter()
            .position(|(n, _)| n == name)
            .ok_or_else(|| archive_err(format!("it has no {ARCHIVE_DIR}/{name}")))?;
        Ok(found.swap_remove(i).1)
    };
    let inside = |name: &str| file.join(ARCHIVE_DIR).join(name);
    let mut train = Split {
        labels: vec![],
        pixels: vec![],
    };
    for name in TRAIN_FILES {
        parse_batch(&inside(name), &take(name)?, &mut train)?;
    }
    let mut test = Split {
        labels: vec![],
        pixels: vec![],
    };
    parse_batch(&inside(TEST_FILE), &take(TEST_FILE)?, &mut test)?;
    Ok(Cifar10 { train, test })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A valid batch file: label i % 10, pixel bytes derived from the record index.
    pub(crate) fn fake_batch(offset: u8) -> Vec<u8> {
        let mut v = Vec::with_capacity(RECORDS_PER_FILE * RECORD_BYTES);
        for r in 0..RECORDS_PER_FILE {
            v.push((r % CLASSES) as u8);
            v.extend(std::iter::repeat_n(
                ((r % 7) as u8).wrapping_add(offset),
                IMAGE_BYTES,
            ));
        }
        v
    }

    #[test]
    fn parse_checks_size_and_labels() {
        let mut s = Split {
            labels: vec![],
            pixels: vec![],
        };
        let good = fake_batch(0);
        parse_batch(Path::new("b.bin"), &good, &mut s).unwrap();
        assert_eq!(s.len(), 10_000);
        assert_eq!(s.class_counts(), [1000; 10]);

        let err = parse_batch(Path::new("short.bin"), &good[..good.len() - 5], &mut s).unwrap_err();
        assert_eq!(
            err.to_string(),
            "short.bin: expected 30730000 bytes (10,000 records of 3,073 bytes), found 30729995; \
             the file is truncated or not CIFAR-10 binary"
        );
        let mut bad = good.clone();
        bad[3 * RECORD_BYTES] = 11;
        let err = parse_batch(Path::new("bad.bin"), &bad, &mut s).unwrap_err();
        assert_eq!(
            err.to_string(),
            "bad.bin: record 3 has label 11, expected 0..=9; the file is corrupt"
        );
        assert_eq!(s.len(), 10_000, "a bad file adds nothing");
    }

    #[test]
    fn subset_and_stats() {
        let mut s = Split {
            labels: vec![],
            pixels: vec![],
        };
        parse_batch(Path::new("b.bin"), &fake_batch(10), &mut s).unwrap();
        let sub = s.first_per_class(3);
        assert_eq!(sub.len(), 30);
        assert_eq!(sub.class_counts(), [3; 10]);
        assert_eq!(&sub.labels[..10], &[0, 1, 2, 3, 4, 5, 6, 7, 8, 9]);
        // Constant images with value 10..16: check the mean against the direct formula.
        let stats = s.channel_stats();
        let want: f64 = (0..10_000).map(|r| (10 + r % 7) as f64).sum::<f64>() / 10_000.0 / 255.0;
        assert!((stats.mean[0] as f64 - want).abs() < 1e-6);
        assert_eq!(stats.mean[0], stats.mean[2]);
        let (x, y) = sub.to_tensors(&stats, Device::Cpu);
        assert_eq!(x.size(), vec![30, 3, 32, 32]);
        assert_eq!(y.size(), vec![30]);
    }
}
