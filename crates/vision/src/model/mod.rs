//! Models: forward passes only. Losses, optimisers and steps live in [`crate::train`].
//!
//! Every model is a [`BoundaryNet`]: a front part whose output does not depend on the noise
//! ([`BoundaryNet::features`]) and a tail with numbered module boundaries where noise can enter and
//! where the condition's hooks act ([`BoundaryNet::tail`]).

pub mod condition;
pub mod downstream;
pub mod flops;
pub mod init;
pub mod memory_format;
pub mod pipeline;
pub mod resnet;
pub mod vit;

use serde::{Deserialize, Serialize};
use tch::{Tensor, nn};

pub use condition::{BoundaryAffine, Condition, PenaltyReduction};
pub use downstream::{Downstream, DownstreamConfig};
pub use init::InitScheme;
pub use memory_format::MemoryFormat;
pub use pipeline::{Pipeline, PipelineConfig};
pub use resnet::{Norm, ResnetConfig};

use crate::error::VisionError;

/// The noise hook: called with the boundary index and the activation about to cross it; returns the
/// noisy activation, or `None` to leave it unchanged.
pub type Inject<'a> = &'a mut dyn FnMut(usize, &Tensor) -> Result<Option<Tensor>, VisionError>;

/// What a tail forward pass returns.
pub struct TailOutput {
    /// Class logits `[N, 10]`.
    pub logits: Tensor,
    /// The activation at each boundary, as passed on (after the condition's hooks and any noise):
    /// what the energy penalty sums over.
    pub boundaries: Vec<Tensor>,
}

/// A network with module boundaries.
pub trait BoundaryNet {
    /// Number of module boundaries in the tail.
    fn boundaries(&self) -> usize;

    /// The noise-independent front: images to the activation that reaches boundary 0 (for
    /// architectures whose front carries the condition's operators, under `condition`).
    ///
    /// # Shapes
    /// `images`: `[N, 3, 32, 32]` → `[N, …]`
    fn features(&self, images: &Tensor, condition: &Condition, train: bool) -> Tensor;

    /// Everything after [`BoundaryNet::features`], under `condition`, with `inject` at each boundary.
    fn tail(
        &self,
        features: &Tensor,
        condition: &Condition,
        train: bool,
        inject: Inject<'_>,
    ) -> Result<TailOutput, VisionError>;

    /// Eq. 1's factor of each processing block: `σ_max(W)²` of its linear map with BatchNorm
    /// folded in evaluation mode (`diag(γ/√(var + eps))·W`), where the net has such blocks.
    fn block_gains(&self) -> Option<Vec<f64>> {
        None
    }

    /// The clean forward pass.
    fn forward(
        &self,
        images: &Tensor,
        condition: &Condition,
        train: bool,
    ) -> Result<TailOutput, VisionError> {
        let a = self.features(images, condition, train);
        self.tail(&a, condition, train, &mut |_, _| Ok(None))
    }
}

/// As [`cross`], with the condition's density form after the noise (`density_after_noise`): for
/// networks whose boundaries are read per slot (ResNet-18, the transformer).
pub(crate) fn cross_density(
    k: usize,
    x: Tensor,
    condition: &Condition,
    inject: Inject<'_>,
) -> Result<Tensor, VisionError> {
    Ok(match inject(k, &x)? {
        Some(noisy) => condition.density_after_noise(&x, &noisy),
        None => x,
    })
}

/// Cross boundary `k`: inject noise and, if anything changed, apply the condition's `after_noise`.
pub(crate) fn cross(
    k: usize,
    x: Tensor,
    condition: &Condition,
    inject: Inject<'_>,
) -> Result<Tensor, VisionError> {
    Ok(match inject(k, &x)? {
        Some(noisy) => condition.after_noise(&x, &noisy),
        None => x,
    })
}

/// Which architecture, without its settings (core's closed set).
pub use ecnp_core::arch::ArchKind;

/// Which architecture, with its settings.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "arch", rename_all = "snake_case")]
pub enum Arch {
    /// The CNN+FC pipeline of Experiments 1–3.
    Pipeline(PipelineConfig),
    /// CIFAR-ResNet-18 of Experiment 4.
    Resnet18(ResnetConfig),
    /// Experiment 6's downstream module (its input is the seam signal, not images).
    Downstream(DownstreamConfig),
    /// Experiment 8's small vision transformer.
    Vit(vit::VitConfig),
}

impl Arch {
    /// Build the network's parameters under `vs`, initialised by `scheme`.
    pub fn init(&self, vs: &nn::Path, scheme: InitScheme) -> Box<dyn BoundaryNet> {
        match self {
            Arch::Pipeline(c) => Box::new(c.init(vs, scheme)),
            Arch::Resnet18(c) => Box::new(c.init(vs, scheme)),
            Arch::Downstream(c) => Box::new(c.init(vs, scheme)),
            Arch::Vit(c) => Box::new(
                c.init(vs, scheme)
                    .expect("a transformer's settings are checked with its training config"),
            ),
        }
    }

    /// The architecture without its settings.
    pub fn kind(&self) -> ArchKind {
        match self {
            Arch::Pipeline(_) => ArchKind::Pipeline,
            Arch::Resnet18(_) => ArchKind::Resnet18,
            Arch::Downstream(_) => ArchKind::Downstream,
            Arch::Vit(c) => match c.front {
                vit::VitFront::Images => ArchKind::Vit,
                vit::VitFront::Seam => ArchKind::VitDownstream,
            },
        }
    }

    /// Its trainable parameter count (BatchNorm's weight and bias counted, running statistics not).
    pub fn parameters(&self) -> i64 {
        let vs = nn::VarStore::new(tch::Device::Cpu);
        let _net = self.init(&vs.root(), InitScheme::Pytorch);
        pipeline::trainable_parameters(&vs)
    }

    /// A short description for logs and tables.
    pub fn describe(&self) -> String {
        let format = |f: MemoryFormat| {
            if f.is_contiguous() {
                String::new()
            } else {
                format!(" {f}")
            }
        };
        match self {
            Arch::Pipeline(c) => {
                let gate = c
                    .gate_hidden
                    .map_or_else(String::new, |h| format!(" gate {h}"));
                let affine = match c.boundary_affine {
                    BoundaryAffine::None => "",
                    BoundaryAffine::Gain => " boundary gain",
                    BoundaryAffine::GainBias => " boundary affine",
                };
                format!(
                    "pipeline depth {} d {}{gate}{affine}{}",
                    c.depth,
                    c.d,
                    format(c.memory_format)
                )
            }
            Arch::Resnet18(c) => format!(
                "resnet18 norm {} width ×{}{}",
                c.norm.name(),
                c.width,
                format(c.memory_format)
            ),
            Arch::Downstream(c) => {
                format!(
                    "downstream {} block{} d {}{}",
                    c.blocks,
                    if c.blocks == 1 { "" } else { "s" },
                    c.d,
                    if c.seam_batchnorm { " seam BN" } else { "" }
                )
            }
            Arch::Vit(c) => format!(
                "vit {} width {} depth {} heads {} mlp ×{} patch {}{}",
                c.norm.name(),
                c.width,
                c.depth,
                c.heads,
                c.mlp_ratio,
                c.patch,
                match c.front {
                    vit::VitFront::Images => "",
                    vit::VitFront::Seam => " behind a seam",
                }
            ),
        }
    }
}
