//! The CNN+FC pipeline of the paper's §3.1.
//!
//! * **Module A** (feature extractor): Conv(3→32, 3×3, pad 1) → BN → ReLU → MaxPool2 → Conv(32→64) →
//!   BN → ReLU → MaxPool2 → Conv(64→d) → BN → ReLU → global AvgPool → flatten.
//! * **K − 1 processing blocks** `f_k(x) = ReLU(BN(W_k x + b_k))`, `W_k ∈ R^{d×d}`.
//! * **Head** Linear(d → 10), never conserved.
//!
//! A depth-K pipeline has K module boundaries: after module A and after each block. Boundary 0 is
//! where Experiments 1 and 3 inject noise; Experiment 2 injects at all K.
//!
//! The forward pass is split so that evaluation can compute module A once per model and sweep the
//! noise through the tail only ([`Pipeline::features`] then [`Pipeline::tail`]).

use serde::{Deserialize, Serialize};
use tch::nn::{self, Module};
use tch::Tensor;

use crate::error::VisionError;
use crate::model::condition::Condition;
use crate::model::init::{self, InitScheme};
use crate::model::{BoundaryNet, Inject, TailOutput, cross};

/// Architecture settings.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct PipelineConfig {
    /// Pipeline depth K (module A + K − 1 blocks), ≥ 2 in the paper.
    pub depth: usize,
    /// Feature dimension d.
    pub d: i64,
}

impl PipelineConfig {
    /// Build the pipeline's parameters under `vs`, initialised by `scheme`.
    pub fn init(&self, vs: &nn::Path, scheme: InitScheme) -> Pipeline {
        // The paper's convolutions keep their biases although BN follows (PyTorch's default layer),
        // which is what makes Table 1's counts.
        let conv = |p: nn::Path, i, o| init::conv2d(p, i, o, 3, 1, true, scheme);
        let a = vs / "module_a";
        let module_a = ModuleA {
            conv1: conv(&a / "conv1", 3, 32),
            bn1: init::batch_norm2d(&a / "bn1", 32, scheme),
            conv2: conv(&a / "conv2", 32, 64),
            bn2: init::batch_norm2d(&a / "bn2", 64, scheme),
            conv3: conv(&a / "conv3", 64, self.d),
            bn3: init::batch_norm2d(&a / "bn3", self.d, scheme),
        };
        let blocks = (1..self.depth)
            .map(|k| {
                let p = vs / format!("block{k}");
                Block { linear: init::linear(&p / "linear", self.d, self.d, scheme), bn: init::batch_norm1d(&p / "bn", self.d, scheme) }
            })
            .collect();
        let head = init::linear(vs / "head", self.d, 10, scheme);
        Pipeline { config: *self, module_a, blocks, head }
    }
}

#[derive(Debug)]
struct ModuleA {
    conv1: nn::Conv2D,
    bn1: nn::BatchNorm,
    conv2: nn::Conv2D,
    bn2: nn::BatchNorm,
    conv3: nn::Conv2D,
    bn3: nn::BatchNorm,
}

#[derive(Debug)]
struct Block {
    linear: nn::Linear,
    bn: nn::BatchNorm,
}

/// The pipeline's layers.
#[derive(Debug)]
pub struct Pipeline {
    /// The architecture it was built from.
    pub config: PipelineConfig,
    module_a: ModuleA,
    blocks: Vec<Block>,
    head: nn::Linear,
}

impl BoundaryNet for Pipeline {
    /// K boundaries: after module A and after each of the K − 1 blocks.
    fn boundaries(&self) -> usize {
        self.blocks.len() + 1
    }

    /// Module A: images to features (it does not depend on the condition).
    ///
    /// # Shapes
    /// `images`: `[N, 3, 32, 32]` → `[N, d]`
    fn features(&self, images: &Tensor, _condition: &Condition, train: bool) -> Tensor {
        let m = &self.module_a;
        images
            .apply(&m.conv1)
            .apply_t(&m.bn1, train)
            .relu()
            .max_pool2d_default(2)
            .apply(&m.conv2)
            .apply_t(&m.bn2, train)
            .relu()
            .max_pool2d_default(2)
            .apply(&m.conv3)
            .apply_t(&m.bn3, train)
            .relu()
            .adaptive_avg_pool2d([1, 1])
            .flatten(1, -1)
    }

    /// Everything after module A, under `condition`. `inject(k, x)` is called at boundary k
    /// (0 = after module A, k = after block k) with the activation about to cross it, and returns it
    /// with noise (or unchanged); after a change the condition's `after_noise` hook runs.
    ///
    /// # Shapes
    /// `features`: `[N, d]` → logits `[N, 10]`
    fn tail(
        &self,
        features: &Tensor,
        condition: &Condition,
        train: bool,
        inject: Inject<'_>,
    ) -> Result<TailOutput, VisionError> {
        let mut x = cross(0, condition.entry(features), condition, inject)?;
        let mut boundaries = vec![x.shallow_clone()];
        for (k, block) in self.blocks.iter().enumerate() {
            let y = x.apply(&block.linear).apply_t(&block.bn, train).relu();
            let y = condition.after_block(&x, &y);
            x = cross(k + 1, y, condition, inject)?;
            boundaries.push(x.shallow_clone());
        }
        Ok(TailOutput { logits: self.head.forward(&x), boundaries })
    }
}

/// Number of trainable parameters in `vs` (BN weight and bias counted, running statistics not).
pub fn trainable_parameters(vs: &nn::VarStore) -> i64 {
    vs.trainable_variables().iter().map(|t| t.numel() as i64).sum()
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::{Device, Kind};

    #[test]
    fn parameter_counts_match_the_paper() {
        // Paper, Table 1: 61,578 at depth 2 and 74,442 at depth 5 for d = 64.
        for (depth, want) in [(2, 61_578), (5, 74_442)] {
            let vs = nn::VarStore::new(Device::Cpu);
            let _p = PipelineConfig { depth, d: 64 }.init(&vs.root(), InitScheme::Pytorch);
            assert_eq!(trainable_parameters(&vs), want, "depth {depth}");
        }
    }

    #[test]
    fn shapes_and_boundaries() {
        let vs = nn::VarStore::new(Device::Cpu);
        let p = PipelineConfig { depth: 4, d: 16 }.init(&vs.root(), InitScheme::Pytorch);
        let x = Tensor::randn([5, 3, 32, 32], (Kind::Float, Device::Cpu));
        let out = p.forward(&x, &Condition::Conservation { e0: 16.0 }, false).unwrap();
        assert_eq!(out.logits.size(), vec![5, 10]);
        assert_eq!(out.boundaries.len(), 4);
        // Under conservation every boundary activation has energy E0.
        for b in &out.boundaries {
            for e in crate::ops::to_vec_f32(&crate::ops::energy(b)) {
                assert!((e - 16.0).abs() < 1e-3, "{e}");
            }
        }
    }
}
