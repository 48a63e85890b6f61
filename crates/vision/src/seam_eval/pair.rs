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
            why: format!(
                "not a readable safetensors file ({e}); write it with safetensors' save_file"
            ),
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
        for (name, t) in [("inputs", &inputs), ("labels", &labels)] {
            if t.dim() == 0 {
                return Err(VisionError::SeamInput {
                    file: path.display().to_string(),
                    why: format!(
                        "{name} is a 0-dimensional tensor (one number); it must be [N, …], one entry per sample"
                    ),
                });
            }
        }
        if inputs.size().first() != labels.size().first() {
            return Err(VisionError::SeamInput {
                file: path.display().to_string(),
                why: format!(
                    "{} inputs but {} labels; they must be one per sample",
                    inputs.size().first().unwrap_or(&0),
                    labels.size().first().unwrap_or(&0)
                ),
            });
        }
        Ok(SeamData {
            inputs,
            labels,
            origin: path.display().to_string(),
        })
    }

    /// Samples (0 for a tensor without a sample dimension, which [`SeamData::checked`] refuses).
    pub fn len(&self) -> i64 {
        self.inputs.size().first().copied().unwrap_or(0)
    }

    /// The inputs and labels as a sweep takes them, each checked where it enters: one entry per
    /// sample on both (rank ≥ 1, the same count, at least one), real-valued inputs without NaN or
    /// ±inf (taken as float32), and labels that fit `metric`: class indices of an integer type
    /// (taken as int64, what every loss and gather needs) for accuracy, finite real targets for MSE.
    pub fn checked(&self, metric: Metric) -> Result<(Tensor, Tensor), VisionError> {
        let bad = |why: String| {
            Err(VisionError::SeamInput {
                file: self.origin.clone(),
                why,
            })
        };
        let (x, y) = (&self.inputs, &self.labels);
        if x.dim() == 0 || y.dim() == 0 {
            return bad(format!(
                "inputs {:?} and labels {:?}: each needs a sample dimension [N, …]",
                x.size(),
                y.size()
            ));
        }
        if x.size()[0] != y.size()[0] {
            return bad(format!(
                "{} inputs but {} labels; they must be one per sample",
                x.size()[0],
                y.size()[0]
            ));
        }
        if x.size()[0] == 0 {
            return bad("no samples".into());
        }
        let real = |t: &Tensor| t.is_floating_point() || is_integer(t.kind());
        if !real(x) {
            return bad(format!(
                "inputs are {:?}; the seam takes real numbers (a floating-point or integer tensor)",
                x.kind()
            ));
        }
        let inputs = x.to_kind(Kind::Float);
        if let Some((count, first)) = non_finite_count(&non_finite_rows(&inputs)) {
            return bad(format!(
                "{count} of {} inputs hold NaN or ±inf (the first: sample {first}); the seam is evaluated on finite inputs only",
                x.size()[0]
            ));
        }
        let labels = match metric {
            Metric::Accuracy => {
                if !is_integer(y.kind()) || y.dim() != 1 {
                    return Err(VisionError::ExperimentFile {
                        origin: self.origin.clone(),
                        why: format!(
                            "accuracy needs one integer class label per sample, got {:?} of shape {:?} (use --metric mse for targets)",
                            y.kind(),
                            y.size()
                        ),
                    });
                }
                y.to_kind(Kind::Int64)
            }
            Metric::Mse => {
                if !real(y) {
                    return bad(format!(
                        "targets are {:?}; --metric mse needs real-valued targets",
                        y.kind()
                    ));
                }
                let t = y.to_kind(Kind::Float);
                if let Some((count, first)) = non_finite_count(&non_finite_rows(&t)) {
                    return bad(format!(
                        "{count} of {} targets hold NaN or ±inf (the first: sample {first})",
                        y.size()[0]
                    ));
                }
                t
            }
        };
        Ok((inputs, labels))
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// Whether `kind` holds integers (a class index can be any of them; bool cannot).
fn is_integer(kind: Kind) -> bool {
    matches!(
        kind,
        Kind::Int64 | Kind::Int | Kind::Int16 | Kind::Int8 | Kind::Uint8
    )
}

/// Which samples of `x` (`[N, …]`) hold a NaN or ±inf anywhere: a bool mask `[N]` (all false for
/// an integer tensor, which cannot).
pub(crate) fn non_finite_rows(x: &Tensor) -> Tensor {
    let n = x.size().first().copied().unwrap_or(0);
    if !x.is_floating_point() || n == 0 {
        return Tensor::zeros([n], (Kind::Bool, x.device()));
    }
    x.isfinite()
        .logical_not()
        .reshape([n, -1])
        .any_dim(1, false)
}

/// How many samples a mask of [`non_finite_rows`] marks, and the first; `None` when none.
pub(crate) fn non_finite_count(mask: &Tensor) -> Option<(i64, i64)> {
    let count = mask.sum(Kind::Int64).int64_value(&[]);
    (count > 0).then(|| {
        (
            count,
            mask.to_kind(Kind::Int64).argmax(0, false).int64_value(&[]),
        )
    })
}

/// Two TorchScript modules meeting at a seam.
pub struct ScriptedPair {
    upstream: CModule,
    downstream: CModule,
    /// The two files, for the result.
    pub names: (String, String),
    /// SHA-256 of the upstream module's file: what a calibration of its outputs names.
    pub upstream_sha256: String,
}

impl ScriptedPair {
    /// Load both modules on `device`, in evaluation mode. A file that is not TorchScript is named.
    pub fn load(
        upstream: &Path,
        downstream: &Path,
        device: Device,
    ) -> Result<ScriptedPair, VisionError> {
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
        let names = (
            upstream.display().to_string(),
            downstream.display().to_string(),
        );
        let (up, down) = (load(upstream, "upstream")?, load(downstream, "downstream")?);
        Ok(ScriptedPair {
            upstream: up,
            downstream: down,
            names,
            upstream_sha256: crate::checkpoint::sha256(upstream)?,
        })
    }

    /// The upstream module on a batch.
    pub fn upstream(&self, x: &Tensor) -> Result<Tensor, VisionError> {
        self.upstream
            .forward_ts(&[x])
            .map_err(|e| self.misfit("upstream", "the inputs", x, e))
    }

    /// The downstream module on a batch of seam signals.
    pub fn downstream(&self, x: &Tensor) -> Result<Tensor, VisionError> {
        self.downstream
            .forward_ts(&[x])
            .map_err(|e| self.misfit("downstream", "the upstream module's outputs", x, e))
    }

    fn misfit(&self, which: &str, what: &str, x: &Tensor, e: tch::TchError) -> VisionError {
        let file = if which == "upstream" {
            &self.names.0
        } else {
            &self.names.1
        };
        let first = e
            .to_string()
            .lines()
            .find(|l| !l.trim().is_empty())
            .unwrap_or_default()
            .trim()
            .to_string();
        VisionError::SeamInput {
            file: file.clone(),
            why: format!(
                "the {which} module does not take {what} of shape {:?} ({first})",
                x.size()
            ),
        }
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
pub(crate) fn check_downstream(
    metric: Metric,
    out: &Tensor,
    n: i64,
    labels: &Tensor,
    module: &str,
    origin: &str,
) -> Result<(), VisionError> {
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
    let bad = |why: String| {
        Err(VisionError::ExperimentFile {
            origin: origin.to_string(),
            why,
        })
    };
    match metric {
        Metric::Accuracy => {
            if !is_integer(labels.kind()) || labels.dim() != 1 {
                return bad(format!(
                    "accuracy needs one integer class label per sample, got {:?} of shape {:?} (use --metric mse for targets)",
                    labels.kind(),
                    labels.size()
                ));
            }
            if shape.len() != 2 || shape[0] != n || shape[1] < 2 {
                return misfit(format!(
                    "[{n}, classes] (one score per class, at least 2 classes)"
                ));
            }
            let classes = shape[1];
            let (lo, hi) = (labels.min().int64_value(&[]), labels.max().int64_value(&[]));
            if lo < 0 || hi >= classes {
                return bad(format!(
                    "labels range over {lo}..={hi}, but the downstream module has {classes} outputs (classes 0..={})",
                    classes - 1
                ));
            }
        }
        Metric::Mse => {
            let mut want = labels.size();
            want[0] = n;
            if shape != want {
                return misfit(format!(
                    "the targets' shape {want:?} (the targets of {origin} are {:?})",
                    labels.size()
                ));
            }
        }
    }
    Ok(())
}
