//! A synthetic data set in the exact CIFAR-10 binary layout, for tests and for trying the tools
//! without the real download. Each class is a fixed colour gradient plus seeded pixel noise, so a
//! model can learn it; it says nothing about CIFAR-10 accuracy.

use std::path::Path;

use ecnp_core::rng::seeded;
use rand::Rng;

use crate::data::cifar::{CLASSES, IMAGE_BYTES, RECORDS_PER_FILE, TEST_FILE, TRAIN_FILES};
use crate::error::VisionError;

/// The bytes of one synthetic batch file (10,000 records, labels cycling 0..9).
pub fn batch_bytes(seed: u64) -> Vec<u8> {
    let mut rng = seeded(seed);
    let mut v = Vec::with_capacity(RECORDS_PER_FILE * (1 + IMAGE_BYTES));
    for r in 0..RECORDS_PER_FILE {
        let label = (r % CLASSES) as u8;
        v.push(label);
        for c in 0..3usize {
            for y in 0..32usize {
                for x in 0..32usize {
                    let phase = (label as usize * 37 + c * 71) % 256;
                    let base = (phase + x * (label as usize + 1) + y * (c + 1) * 2) % 256;
                    let noise: i32 = rng.random_range(-40..=40);
                    v.push((base as i32 + noise).clamp(0, 255) as u8);
                }
            }
        }
    }
    v
}

/// The CIFAR-10 folder a test runs on: `$ECNP_DATA_DIR` when set (the real copy, as CI sets it),
/// else synthetic batch files written under `tmp`.
pub fn test_data_dir(tmp: &Path) -> std::path::PathBuf {
    match std::env::var_os(crate::data::DATA_DIR_ENV).filter(|d| !d.is_empty()) {
        Some(d) => std::path::PathBuf::from(d),
        None => {
            let d = tmp.join("synthetic-cifar");
            write_dir(&d, 3).expect("synthetic CIFAR-10 is written");
            d
        }
    }
}

/// Write the six batch files into `dir` (created if needed).
pub fn write_dir(dir: &Path, seed: u64) -> Result<(), VisionError> {
    std::fs::create_dir_all(dir).map_err(VisionError::io(dir))?;
    for (i, name) in TRAIN_FILES.iter().chain([TEST_FILE].iter()).enumerate() {
        let path = dir.join(name);
        std::fs::write(&path, batch_bytes(seed.wrapping_add(i as u64)))
            .map_err(VisionError::io(&path))?;
    }
    Ok(())
}
