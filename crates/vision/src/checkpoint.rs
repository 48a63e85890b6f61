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
    std::fs::create_dir_all(&tmp).map_err(VisionError::io(&tmp))?;
    vs.save(tmp.join(WEIGHTS))?;
    let header = format!("# Resolved training config of model {} ({}).\n# Its key is the hash of this text below.\n", meta.key, meta.config.arch.describe());
    std::fs::write(tmp.join(CONFIG), header + &meta.config.to_toml()).map_err(VisionError::io(&tmp))?;
    let json = serde_json::to_vec_pretty(meta).expect("meta serialises");
    std::fs::write(tmp.join(META), json).map_err(VisionError::io(&tmp))?;
    let _ = std::fs::remove_dir_all(&dest);
    std::fs::rename(&tmp, &dest).map_err(VisionError::io(&dest))?;
    Ok(dest)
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
    let mut vs = nn::VarStore::new(device);
    let net = meta.config.arch.init(&vs.root(), meta.config.init);
    vs.load(model_dir(root, key).join(WEIGHTS))?;
    Ok((meta, vs, net))
}
