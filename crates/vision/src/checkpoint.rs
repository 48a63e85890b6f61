//! Trained models on disk: `models/<key>/` holds `model.safetensors` (every variable, BN running
//! statistics included; PyTorch's `safetensors` opens it), `config.toml` (the resolved run config)
//! and `meta.json` (normalisation, the epoch table, clean accuracy, threads, timing).
//!
//! A model folder is written under a temporary name and renamed into place whole, so a folder that
//! exists is complete and a killed training leaves nothing that looks finished.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use tch::{Device, nn};

use crate::data::Normalization;
use crate::error::VisionError;
use crate::model::BoundaryNet;
use crate::train::{EpochRecord, TrainConfig};

/// File name of the weights.
pub const WEIGHTS: &str = "model.safetensors";
/// File name of the resolved config.
pub const CONFIG: &str = "config.toml";
/// File name of the metadata.
pub const META: &str = "meta.json";

/// What is stored beside the weights.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ModelMeta {
    /// The model's key (hash of its config).
    pub key: String,
    /// The resolved training config.
    pub config: TrainConfig,
    /// The input normalisation it was trained with.
    pub normalization: Normalization,
    /// The per-epoch table.
    pub epochs: Vec<EpochRecord>,
    /// Clean accuracy on the evaluation test set (%).
    pub clean_test_acc: f64,
    /// Number of test images that accuracy is over.
    pub test_images: usize,
    /// Intra-op threads used.
    pub threads: i32,
    /// Device trained on.
    pub device: String,
    /// Total training seconds.
    pub train_seconds: f64,
    /// The preset whose run trained it (informational; not part of the key).
    pub preset: String,
    /// SHA-256 of `model.safetensors`, checked on every load (absent in folders saved before it
    /// was recorded, which load unchecked).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub weights_sha256: Option<String>,
}

/// SHA-256 of a file, lower-case hex.
fn sha256(path: &Path) -> Result<String, VisionError> {
    use sha2::{Digest, Sha256};
    let bytes = std::fs::read(path).map_err(VisionError::io(path))?;
    Ok(format!("{:x}", Sha256::digest(&bytes)))
}

/// Flush a file (or folder) to disk.
fn sync(path: &Path) -> Result<(), VisionError> {
    std::fs::File::open(path).and_then(|f| f.sync_all()).map_err(VisionError::io(path))
}

/// The folder of model `key` under `root`.
pub fn model_dir(root: &Path, key: &str) -> PathBuf {
    root.join("models").join(key)
}

/// Whether a finished model `key` exists under `root`.
pub fn exists(root: &Path, key: &str) -> bool {
    model_dir(root, key).join(META).is_file()
}

/// Write `bytes` to `path` atomically ([`ecnp_core::io::write_atomic`]), naming the path on error.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), VisionError> {
    ecnp_core::io::write_atomic(path, bytes).map_err(VisionError::io(path))
}

/// Save a trained model under `root`; returns its folder.
pub fn save(root: &Path, vs: &nn::VarStore, meta: &ModelMeta) -> Result<PathBuf, VisionError> {
    let dest = model_dir(root, &meta.key);
    let parent = dest.parent().expect("models/ has a parent");
    std::fs::create_dir_all(parent).map_err(VisionError::io(parent))?;
    let tmp = parent.join(format!(".{}.tmp.{}", meta.key, std::process::id()));
    let _ = std::fs::remove_dir_all(&tmp);
    let saved = (|| {
        std::fs::create_dir_all(&tmp).map_err(VisionError::io(&tmp))?;
        let weights = tmp.join(WEIGHTS);
        vs.save(&weights)?;
        let header =
            format!("# Resolved training config of model {} ({}).\n# Its key is the hash of this text below.\n", meta.key, meta.config.arch.describe());
        std::fs::write(tmp.join(CONFIG), header + &meta.config.to_toml()).map_err(VisionError::io(tmp.join(CONFIG)))?;
        let meta = ModelMeta { weights_sha256: Some(sha256(&weights)?), ..meta.clone() };
        let json = serde_json::to_vec_pretty(&meta).expect("meta serialises");
        std::fs::write(tmp.join(META), json).map_err(VisionError::io(tmp.join(META)))?;
        // Every file on disk before the folder appears under its name, and the rename on disk
        // before the model counts as finished.
        for f in [WEIGHTS, CONFIG, META] {
            sync(&tmp.join(f))?;
        }
        let _ = std::fs::remove_dir_all(&dest);
        std::fs::rename(&tmp, &dest).map_err(VisionError::io(&dest))?;
        sync(parent)
    })();
    if saved.is_err() {
        // A failed save (a full disk) leaves nothing behind.
        let _ = std::fs::remove_dir_all(&tmp);
    }
    saved.map(|()| dest)
}

/// Read a model's metadata.
pub fn load_meta(root: &Path, key: &str) -> Result<ModelMeta, VisionError> {
    let path = model_dir(root, key).join(META);
    let bytes = std::fs::read(&path).map_err(VisionError::io(&path))?;
    serde_json::from_slice(&bytes)
        .map_err(|e| VisionError::Config(format!("{}: unreadable model metadata ({e}); delete the folder to retrain", path.display())))
}

/// Load a model's weights into a freshly built network.
pub fn load(root: &Path, key: &str, device: Device) -> Result<(ModelMeta, nn::VarStore, Box<dyn BoundaryNet>), VisionError> {
    let meta = load_meta(root, key)?;
    let weights = model_dir(root, key).join(WEIGHTS);
    if let Some(expected) = &meta.weights_sha256 {
        let found = sha256(&weights)?;
        if &found != expected {
            return Err(VisionError::Config(format!(
                "{}: SHA-256 {found} does not match the {expected} recorded when it was saved; the weights changed on disk, delete the folder to retrain",
                weights.display()
            )));
        }
    }
    let mut vs = nn::VarStore::new(device);
    let net = meta.config.arch.init(&vs.root(), meta.config.init);
    vs.load(&weights)?;
    Ok((meta, vs, net))
}
