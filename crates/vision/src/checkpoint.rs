//! Trained models on disk: `models/<key>/` holds `model.safetensors` (every variable, BN running
//! statistics included; PyTorch's `safetensors` opens it), `config.toml` (the resolved run config)
//! and `meta.json` (normalisation, the epoch table, clean accuracy, threads, timing).
//!
//! A model folder is written under a temporary name and renamed into place whole, so a folder that
//! exists is complete and a killed training leaves nothing that looks finished.
//!
//! While a model trains, the snapshot after its latest finished epoch lives in
//! `models/.<key>.partial/epoch-<n>/` (the weights, Adam's state, and `state.json` with the epoch
//! table, the augmentation stream's position and the two files' SHA-256), written the same way; a
//! run started again resumes from it bit for bit, and the folder goes once the model is saved.

use std::path::{Path, PathBuf};

use ecnp_core::RunDir;
use serde::{Deserialize, Serialize};
use tch::{Device, Tensor, nn};

use crate::data::Normalization;
use crate::error::VisionError;
use crate::model::BoundaryNet;
use crate::model::memory_format::contiguous_named;
use crate::train::{EpochRecord, Snapshot, TrainConfig};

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
    /// The optimizer implementation that trained it ([`crate::optim::NAME`]); absent in folders
    /// saved before ecnp had its own, trained with libtorch's Adam (the same algorithm).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub optimizer: Option<String>,
}

/// SHA-256 of a file, lower-case hex.
pub(crate) fn sha256(path: &Path) -> Result<String, VisionError> {
    use sha2::{Digest, Sha256};
    let bytes = std::fs::read(path).map_err(VisionError::io(path))?;
    Ok(format!("{:x}", Sha256::digest(&bytes)))
}

/// Flush a file (or folder) to disk.
fn sync(path: &Path) -> Result<(), VisionError> {
    std::fs::File::open(path)
        .and_then(|f| f.sync_all())
        .map_err(VisionError::io(path))
}

/// Whether a finished model `key` exists under `run`.
pub fn exists(run: &RunDir, key: &str) -> bool {
    run.model(key).join(META).is_file()
}

/// Write `bytes` to `path` atomically ([`ecnp_core::io::write_atomic`]), naming the path on error.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), VisionError> {
    ecnp_core::io::write_atomic(path, bytes).map_err(VisionError::io(path))
}

/// Install the folder `dest` whole: `write` fills a temporary folder beside it (named after
/// `dest`, `.tmp.<pid>`), every file in `files` is flushed, then the folder is renamed into place
/// and the rename flushed, so a folder that exists is complete. On any failure (a full disk)
/// nothing is left behind.
fn install_folder(
    dest: &Path,
    files: &[&str],
    write: impl FnOnce(&Path) -> Result<(), VisionError>,
) -> Result<(), VisionError> {
    let parent = dest.parent().expect("an installed folder has a parent");
    std::fs::create_dir_all(parent).map_err(VisionError::io(parent))?;
    let name = dest
        .file_name()
        .expect("an installed folder has a name")
        .to_string_lossy();
    let tmp = parent.join(format!(".{name}.tmp.{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&tmp);
    let installed = (|| {
        std::fs::create_dir_all(&tmp).map_err(VisionError::io(&tmp))?;
        write(&tmp)?;
        // Every file on disk before the folder appears under its name, and the rename on disk
        // before it counts as finished.
        for f in files {
            sync(&tmp.join(f))?;
        }
        let _ = std::fs::remove_dir_all(dest);
        std::fs::rename(&tmp, dest).map_err(VisionError::io(dest))?;
        sync(parent)
    })();
    if installed.is_err() {
        let _ = std::fs::remove_dir_all(&tmp);
    }
    installed
}

/// Save a trained model under `run`; returns its folder.
pub fn save(run: &RunDir, vs: &nn::VarStore, meta: &ModelMeta) -> Result<PathBuf, VisionError> {
    let dest = run.model(&meta.key);
    install_folder(&dest, &[WEIGHTS, CONFIG, META], |tmp| {
        let weights = tmp.join(WEIGHTS);
        // Row-major bytes whatever the layout the model computes in (a channels-last weight is
        // written as its values, which is what a reader, PyTorch's included, expects).
        Tensor::write_safetensors(&contiguous_named(vs.variables()), &weights)?;
        let header = format!(
            "# Resolved training config of model {} ({}).\n# Its key is the hash of this text below.\n",
            meta.key,
            meta.config.arch.describe()
        );
        std::fs::write(tmp.join(CONFIG), header + &meta.config.to_toml())
            .map_err(VisionError::io(tmp.join(CONFIG)))?;
        let meta = ModelMeta {
            weights_sha256: Some(sha256(&weights)?),
            ..meta.clone()
        };
        let json = serde_json::to_vec_pretty(&meta).expect("meta serialises");
        std::fs::write(tmp.join(META), json).map_err(VisionError::io(tmp.join(META)))
    })?;
    Ok(dest)
}

/// Read a model's metadata.
pub fn load_meta(run: &RunDir, key: &str) -> Result<ModelMeta, VisionError> {
    let path = run.model(key).join(META);
    let bytes = std::fs::read(&path).map_err(VisionError::io(&path))?;
    serde_json::from_slice(&bytes).map_err(|e| VisionError::ModelFile {
        why: format!("unreadable model metadata ({e}); delete the folder to retrain"),
        path,
    })
}

/// Load a model's weights into a freshly built network.
pub fn load(
    run: &RunDir,
    key: &str,
    device: Device,
) -> Result<(ModelMeta, nn::VarStore, Box<dyn BoundaryNet>), VisionError> {
    let meta = load_meta(run, key)?;
    let weights = run.model(key).join(WEIGHTS);
    if let Some(expected) = &meta.weights_sha256 {
        let found = sha256(&weights)?;
        if &found != expected {
            let why = format!(
                "SHA-256 {found} does not match the {expected} recorded when it was saved; the weights changed on disk, delete the folder to retrain"
            );
            return Err(VisionError::ModelFile { path: weights, why });
        }
    }
    let mut vs = nn::VarStore::new(device);
    let net = meta.config.arch.init(&vs.root(), meta.config.init);
    vs.load(&weights)?;
    Ok((meta, vs, net))
}

/// Schema of a snapshot's `state.json`.
pub const SNAPSHOT_SCHEMA: u32 = 1;
const SNAPSHOT_WEIGHTS: &str = "weights.safetensors";
const SNAPSHOT_ADAM: &str = "adam.safetensors";
const SNAPSHOT_STATE: &str = "state.json";

/// `state.json` of a snapshot.
#[derive(Serialize, Deserialize)]
struct SnapshotState {
    schema: u32,
    key: String,
    /// The config's canonical TOML: a snapshot resumes exactly the run it came from.
    config: String,
    epochs: Vec<EpochRecord>,
    /// ChaCha's word position, as decimal text (JSON numbers stop at 2⁵³).
    augment_position: String,
    seconds: f64,
    threads: i32,
    weights_sha256: String,
    adam_sha256: String,
}

/// Keep `snapshot` of the model `config` trains as its latest, atomically; older ones go.
pub fn save_snapshot(
    run: &RunDir,
    config: &TrainConfig,
    snapshot: &Snapshot,
    threads: i32,
) -> Result<(), VisionError> {
    let key = config.key();
    let dir = run.snapshots(&key);
    let name = format!("epoch-{:04}", snapshot.epochs.len());
    install_folder(
        &dir.join(&name),
        &[SNAPSHOT_WEIGHTS, SNAPSHOT_ADAM, SNAPSHOT_STATE],
        |tmp| {
            let named = |n: &[(String, Tensor)]| {
                contiguous_named(n.iter().map(|(k, t)| (k.clone(), t.shallow_clone())))
            };
            Tensor::write_safetensors(&named(&snapshot.weights), tmp.join(SNAPSHOT_WEIGHTS))?;
            Tensor::write_safetensors(&named(&snapshot.adam), tmp.join(SNAPSHOT_ADAM))?;
            let state = SnapshotState {
                schema: SNAPSHOT_SCHEMA,
                key: key.clone(),
                config: config.to_toml(),
                epochs: snapshot.epochs.clone(),
                augment_position: snapshot.augment_position.to_string(),
                seconds: snapshot.seconds,
                threads,
                weights_sha256: sha256(&tmp.join(SNAPSHOT_WEIGHTS))?,
                adam_sha256: sha256(&tmp.join(SNAPSHOT_ADAM))?,
            };
            std::fs::write(
                tmp.join(SNAPSHOT_STATE),
                serde_json::to_vec_pretty(&state).expect("state serialises"),
            )
            .map_err(VisionError::io(tmp.join(SNAPSHOT_STATE)))
        },
    )?;
    // Only now may the older snapshots go.
    for old in snapshot_names(&dir).into_iter().filter(|n| *n != name) {
        let _ = std::fs::remove_dir_all(dir.join(old));
    }
    Ok(())
}

/// The epochs the latest snapshot of model `key` under `run` holds, from its folder's name (0
/// when there is none): for a run's plan. Not checked here: a snapshot that the run then finds
/// unusable ([`Resumable::Unusable`]) trains from the start.
pub fn snapshot_epochs(run: &RunDir, key: &str) -> usize {
    snapshot_names(&run.snapshots(key))
        .first()
        .and_then(|n| n.strip_prefix("epoch-")?.parse().ok())
        .unwrap_or(0)
}

/// The `epoch-<n>` folders in `dir`, latest first.
fn snapshot_names(dir: &Path) -> Vec<String> {
    let mut names: Vec<String> = std::fs::read_dir(dir)
        .into_iter()
        .flatten()
        .flatten()
        .filter_map(|e| e.file_name().to_str().map(str::to_string))
        .filter(|n| {
            n.strip_prefix("epoch-")
                .is_some_and(|d| !d.is_empty() && d.bytes().all(|b| b.is_ascii_digit()))
        })
        .collect();
    names.sort_by(|a, b| b.cmp(a));
    names
}

/// What a model's snapshot folder holds for a run of `config`.
pub enum Resumable {
    /// Nothing to resume from.
    Nothing,
    /// The latest snapshot, and the intra-op threads it was trained with.
    From(Snapshot, i32),
    /// A snapshot that cannot be used (torn, changed on disk, of another run), and why: the model
    /// trains from the start.
    Unusable(String),
}

/// The latest snapshot of the model `config` trains, checked against the config and its checksums.
pub fn load_snapshot(run: &RunDir, config: &TrainConfig) -> Resumable {
    let key = config.key();
    let dir = run.snapshots(&key);
    ecnp_core::io::remove_stale_temporaries(&dir);
    let Some(name) = snapshot_names(&dir).into_iter().next() else {
        return Resumable::Nothing;
    };
    let at = dir.join(&name);
    let read = || -> Result<(Snapshot, i32), String> {
        let path = at.join(SNAPSHOT_STATE);
        let bytes = std::fs::read(&path).map_err(|e| format!("{}: {e}", path.display()))?;
        let state: SnapshotState = serde_json::from_slice(&bytes)
            .map_err(|e| format!("{}: unreadable ({e})", path.display()))?;
        if state.schema != SNAPSHOT_SCHEMA {
            return Err(format!(
                "{}: schema {}, this ecnp writes {SNAPSHOT_SCHEMA}",
                path.display(),
                state.schema
            ));
        }
        if state.key != key || state.config != config.to_toml() {
            return Err(format!(
                "{}: made for another configuration",
                path.display()
            ));
        }
        let tensors = |file: &str, want: &str| -> Result<Vec<(String, Tensor)>, String> {
            let p = at.join(file);
            let found = sha256(&p).map_err(|e| e.to_string())?;
            if found != want {
                return Err(format!(
                    "{}: SHA-256 {found}, {want} when it was written",
                    p.display()
                ));
            }
            Tensor::read_safetensors(&p).map_err(|e| format!("{}: {e}", p.display()))
        };
        let snapshot = Snapshot {
            weights: tensors(SNAPSHOT_WEIGHTS, &state.weights_sha256)?,
            adam: tensors(SNAPSHOT_ADAM, &state.adam_sha256)?,
            augment_position: state
                .augment_position
                .parse()
                .map_err(|e| format!("{}: augment_position: {e}", path.display()))?,
            seconds: state.seconds,
            epochs: state.epochs,
        };
        Ok((snapshot, state.threads))
    };
    match read() {
        Ok((s, threads)) => Resumable::From(s, threads),
        Err(why) => Resumable::Unusable(why),
    }
}

/// Remove model `key`'s snapshots (once the model itself is saved, or to start it afresh).
pub fn remove_snapshots(run: &RunDir, key: &str) -> Result<(), VisionError> {
    let dir = run.snapshots(key);
    match std::fs::remove_dir_all(&dir) {
        Err(e) if e.kind() != std::io::ErrorKind::NotFound => Err(VisionError::io(&dir)(e)),
        _ => Ok(()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_plan_reads_the_epochs_of_the_latest_snapshot_from_its_name() {
        let tmp = tempfile::tempdir().unwrap();
        let root = RunDir::new(tmp.path());
        assert_eq!(snapshot_epochs(&root, "k"), 0, "no snapshot folder");
        let dir = root.snapshots("k");
        // A torn temporary and a stray name are not snapshots; of two snapshots the latest counts.
        for name in [
            "epoch-0003",
            "epoch-0013",
            ".epoch-0014.tmp.1",
            "epoch-",
            "notes",
        ] {
            std::fs::create_dir_all(dir.join(name)).unwrap();
        }
        assert_eq!(snapshot_epochs(&root, "k"), 13);
        assert_eq!(snapshot_epochs(&root, "other"), 0);
        remove_snapshots(&root, "k").unwrap();
        assert_eq!(snapshot_epochs(&root, "k"), 0);
    }
}
