//! Anyone's two modules as TorchScript files, checked against each other (shapes, batch
//! independence), and the data the seam is evaluated on.

use crate::error::VisionError;
/// How the downstream module's outputs are scored (the result records it).
pub use ecnp_core::results::Metric;
use std::path::Path;
use tch::{CModule, Device, Kind, Tensor};

/// Inputs and labels (or regression targets).
pub struct SeamData {
    /// What the upstream module takes, `[N, …]`.
    pub inputs: Tensor,
    /// Class indices `[N]` (accuracy) or targets `[N, …]` (MSE).
    pub labels: Tensor,
    /// Where they came from, for the result's title.
    pub origin: String,
}

impl SeamData {
    /// Read `inputs` and `labels` from a safetensors file; a missing tensor is named.
    pub fn from_safetensors(path: &Path) -> Result<SeamData, VisionError> {
        let tensors = Tensor::read_safetensors(path).map_err(|e| VisionError::SeamInput {
            file: path.display().to_string(),
            why: format!("not a readable safetensors file ({e}); write it with safetensors' save_file"),
        })?;
        let take = |name: &str| {
            tensors.iter().find(|(n, _)| n == name).map(|(_, t)| t.shallow_clone()).ok_or_else(|| {
                let names: Vec<&str> = tensors.iter().map(|(n, _)| n.as_str()).collect();
                VisionError::SeamInput {
                    file: path.display().to_string(),
                    why: format!("no tensor named {name:?} (it has {names:?}); save the inputs as \"inputs\" and the labels as \"labels\""),
                }
            })
        };
        let (inputs, labels) = (take("inputs")?, take("labels")?);
        if inputs.size().first() != labels.size().first() {
            return Err(VisionError::SeamInput {
                file: path.display().to_string(),
                why: format!("{} inputs but {} labels; they must be one per sample", inputs.size().first().unwrap_or(&0), labels.size().first().unwrap_or(&0)),
            });
        }
        Ok(SeamData { inputs: inputs.to_kind(Kind::Float), labels, origin: path.display().to_string() })
    }

    /// Samples.
    pub fn len(&self) -> i64 {
        self.inputs.size()[0]
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// Two TorchScript modules meeting at a seam.
pub struct ScriptedPair {
    upstream: CModule,
    downstream: CModule,
    /// The two files, for the result.
    pub names: (String, String),
}

impl ScriptedPair {
    /// Load both modules on `device`, in evaluation mode. A file that is not TorchScript is named.
    pub fn load(upstream: &Path, downstream: &Path, device: Device) -> Result<ScriptedPair, VisionError> {
        let load = |p: &Path, which: &str| {
            let mut m = CModule::load_on_device(p, device).map_err(|e| {
                let first = e.to_string().lines().next().unwrap_or_default().to_string();
                VisionError::SeamInput {
                    file: p.display().to_string(),
                    why: format!("the {which} module is not a TorchScript file ({first}); save it with torch.jit.script(module).save(path) or torch.jit.trace"),
                }
            })?;
            m.set_eval();
            Ok::<_, VisionError>(m)
        };
        let names = (upstream.display().to_string(), downstream.display().to_string());
        Ok(ScriptedPair { upstream: load(upstream, "upstream")?, downstream: load(downstream, "downstream")?, names })
    }

    /// The upstream module on a batch.
    pub fn upstream(&self, x: &Tensor) -> Result<Tensor, VisionError> {
        self.upstream.forward_ts(&[x]).map_err(|e| self.misfit("upstream", "the inputs", x, e))
    }

    /// The downstream module on a batch of seam signals.
    pub fn downstream(&self, x: &Tensor) -> Result<Tensor, VisionError> {
        self.downstream.forward_ts(&[x]).map_err(|e| self.misfit("downstream", "the upstream module's outputs", x, e))
    }

    fn misfit(&self, which: &str, what: &str, x: &Tensor, e: tch::TchError) -> VisionError {
        let file = if which == "upstream" { &self.names.0 } else { &self.names.1 };
        let first = e.to_string().lines().find(|l| !l.trim().is_empty()).unwrap_or_default().trim().to_string();
        VisionError::SeamInput { file: file.clone(), why: format!("the {which} module does not take {what} of shape {:?} ({first})", x.size()) }
    }

    /// The upstream module's outputs on every input, in batches of `batch`, computed once.
    ///
    /// # Shapes
    /// `inputs`: `[N, …]` → `[N, …]` (the upstream module's output shape)
    pub fn seam_signals(&self, inputs: &Tensor, batch: i64) -> Result<Tensor, VisionError> {
        let _g = tch::no_grad_guard();
        crate::eval::map_batches(inputs, batch, |x| self.upstream(x))
    }
}

/// Check what the downstream module returned for a probe batch of `n` samples against what
/// `metric` scores, and that `labels` fit it: accuracy needs `[n, classes]` outputs and one integer
/// label in `0..classes` per sample, MSE outputs of the targets' shape. A misfit names `module`,
/// the shape it returned and the shape expected.
pub(crate) fn check_downstream(metric: Metric, out: &Tensor, n: i64, labels: &Tensor, module: &str, origin: &str) -> Result<(), VisionError> {
    let shape = out.size();
    let misfit = |expected: String| {
        Err(VisionError::SeamInput {
            file: module.to_string(),
            why: format!(
                "the downstream module returned shape {shape:?} for {n} sample{}; --metric {} needs {expected}",
                if n == 1 { "" } else { "s" },
                metric.name()
            ),
        })
    };
    let bad = |why: String| Err(VisionError::ExperimentFile { origin: origin.to_string(), why });
    match metric {
        Metric::Accuracy => {
            if !matches!(labels.kind(), Kind::Int64 | Kind::Int | Kind::Int16 | Kind::Int8 | Kind::Uint8) || labels.dim() != 1 {
                return bad(format!(
                    "accuracy needs one integer class label per sample, got {:?} of shape {:?} (use --metric mse for targets)",
                    labels.kind(),
                    labels.size()
                ));
            }
            if shape.len() != 2 || shape[0] != n || shape[1] < 2 {
                return misfit(format!("[{n}, classes] (one score per class, at least 2 classes)"));
            }
            let classes = shape[1];
            let (lo, hi) = (labels.min().int64_value(&[]), labels.max().int64_value(&[]));
            if lo < 0 || hi >= classes {
                return bad(format!("labels range over {lo}..={hi}, but the downstream module has {classes} outputs (classes 0..={})", classes - 1));
            }
        }
        Metric::Mse => {
            let mut want = labels.size();
            want[0] = n;
            if shape != want {
                return misfit(format!("the targets' shape {want:?} (the targets of {origin} are {:?})", labels.size()));
            }
        }
    }
    Ok(())
}
