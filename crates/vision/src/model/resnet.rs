//! CIFAR-ResNet-18 (paper §4.4): a 3×3 stem conv 3→64 + BN + ReLU; four stages of two BasicBlocks of
//! widths 64, 128, 256, 512, stride 2 in the first block of stages 2–4 with 1×1 projection shortcuts;
//! global average pool; Linear 512→10. `norm = none` replaces every BN by the identity and gives the
//! convolutions biases. `width` scales every channel count (reduced presets).
//!
//! The three inter-stage transitions (stage 1→2, 2→3, 3→4) are the module boundaries 0, 1, 2.
//! Under conservation (density form, §2.6): `B_ρ(stem, ρ0)` sets every slot to density ρ0; each of
//! stages 1–3 is followed by `C_ρ(stage input, stage output)`, so every activation that crosses a
//! boundary carries the density ρ0; after a noise injection `B_ρ` restores the pre-noise density.
//! Stage 4 feeds the pooled head unconstrained, as the pipeline's head is.
//! [`BoundaryNet::features`] is the stem and stage 1 (with their conservation operators), which the
//! noise never reaches.

use serde::{Deserialize, Serialize};
use tch::Tensor;
use tch::nn::{self, Module};

use crate::error::VisionError;
use crate::model::condition::Condition;
use crate::model::init::{self, InitScheme};
use crate::model::memory_format::{self, MemoryFormat};
use crate::model::{BoundaryNet, Inject, TailOutput, cross_density};

/// Normalisation inside the blocks (core's closed set).
pub use ecnp_core::arch::Norm;

/// Architecture settings.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ResnetConfig {
    /// BN or none.
    pub norm: Norm,
    /// Channel multiplier (1 = the paper's 64…512).
    pub width: f64,
    /// The memory format every convolution computes in. Absent from the serialised config when
    /// contiguous (the default), so the keys of models made before it do not move.
    #[serde(default, skip_serializing_if = "MemoryFormat::is_contiguous")]
    pub memory_format: MemoryFormat,
}

/// A convolution followed by BN (or nothing).
#[derive(Debug)]
struct ConvNorm {
    conv: nn::Conv2D,
    bn: Option<nn::BatchNorm>,
}

impl ConvNorm {
    fn new(
        p: nn::Path,
        i: i64,
        o: i64,
        k: i64,
        stride: i64,
        norm: Norm,
        scheme: InitScheme,
    ) -> ConvNorm {
        // With BN a bias before it is redundant (torchvision's ResNet has none); without BN the
        // paper adds biases to compensate.
        let conv = init::conv2d(&p / "conv", i, o, k, stride, norm == Norm::None, scheme);
        let bn = (norm == Norm::Bn).then(|| init::batch_norm2d(&p / "bn", o, scheme));
        ConvNorm { conv, bn }
    }

    fn forward(&self, x: &Tensor, train: bool) -> Tensor {
        let y = x.apply(&self.conv);
        match &self.bn {
            Some(bn) => y.apply_t(bn, train),
            None => y,
        }
    }
}

#[derive(Debug)]
struct BasicBlock {
    a: ConvNorm,
    b: ConvNorm,
    shortcut: Option<ConvNorm>,
}

impl BasicBlock {
    fn new(p: nn::Path, i: i64, o: i64, stride: i64, norm: Norm, scheme: InitScheme) -> BasicBlock {
        let shortcut = (stride != 1 || i != o)
            .then(|| ConvNorm::new(&p / "shortcut", i, o, 1, stride, norm, scheme));
        BasicBlock {
            a: ConvNorm::new(&p / "a", i, o, 3, stride, norm, scheme),
            b: ConvNorm::new(&p / "b", o, o, 3, 1, norm, scheme),
            shortcut,
        }
    }

    fn forward(&self, x: &Tensor, train: bool) -> Tensor {
        let y = self.b.forward(&self.a.forward(x, train).relu(), train);
        let s = match &self.shortcut {
            Some(c) => c.forward(x, train),
            None => x.shallow_clone(),
        };
        (y + s).relu()
    }
}

/// The network.
#[derive(Debug)]
pub struct Resnet18 {
    /// Its settings.
    pub config: ResnetConfig,
    stem: ConvNorm,
    stages: Vec<[BasicBlock; 2]>,
    head: nn::Linear,
}

impl ResnetConfig {
    /// The network with normalisation `norm` at channel multiplier `width`, contiguous.
    pub const fn new(norm: Norm, width: f64) -> ResnetConfig {
        ResnetConfig {
            norm,
            width,
            memory_format: MemoryFormat::Contiguous,
        }
    }

    /// Channel counts of the four stages.
    pub fn widths(&self) -> [i64; 4] {
        [64, 128, 256, 512].map(|w| ((w as f64 * self.width).round() as i64).max(1))
    }

    /// Build the parameters under `vs`, initialised by `scheme` (drawn in the same order whatever
    /// the memory format, then laid out in it).
    pub fn init(&self, vs: &nn::Path, scheme: InitScheme) -> Resnet18 {
        let w = self.widths();
        let stem = ConvNorm::new(vs / "stem", 3, w[0], 3, 1, self.norm, scheme);
        let mut stages = vec![];
        let mut inp = w[0];
        for (s, &o) in w.iter().enumerate() {
            let stride = if s == 0 { 1 } else { 2 };
            let p = vs / format!("stage{}", s + 1);
            stages.push([
                BasicBlock::new(&p / "block1", inp, o, stride, self.norm, scheme),
                BasicBlock::new(&p / "block2", o, o, 1, self.norm, scheme),
            ]);
            inp = o;
        }
        let head = init::linear(vs / "head", w[3], 10, scheme);
        let mut net = Resnet18 {
            config: *self,
            stem,
            stages,
            head,
        };
        let convs = std::iter::once(&mut net.stem).chain(
            net.stages
                .iter_mut()
                .flatten()
                .flat_map(|b| [&mut b.a, &mut b.b].into_iter().chain(b.shortcut.as_mut())),
        );
        memory_format::set_conv_format(convs.map(|c| &mut c.conv), self.memory_format);
        net
    }
}

impl Resnet18 {
    fn stage(&self, s: usize, x: &Tensor, train: bool) -> Tensor {
        let [b1, b2] = &self.stages[s];
        b2.forward(&b1.forward(x, train), train)
    }
}

impl BoundaryNet for Resnet18 {
    fn boundaries(&self) -> usize {
        3
    }

    fn features(&self, images: &Tensor, condition: &Condition, train: bool) -> Tensor {
        let images = memory_format::lay_out(images, self.config.memory_format);
        let stem = condition.density_entry(&self.stem.forward(&images, train).relu());
        condition.density_after_block(&stem, &self.stage(0, &stem, train))
    }

    fn tail(
        &self,
        features: &Tensor,
        condition: &Condition,
        train: bool,
        inject: Inject<'_>,
    ) -> Result<TailOutput, VisionError> {
        let mut x = features.shallow_clone();
        let mut boundaries = vec![];
        for s in 1..4 {
            // Boundary s − 1: stage s's output crosses into stage s + 1.
            x = cross_density(s - 1, x, condition, inject)?;
            boundaries.push(x.shallow_clone());
            let y = self.stage(s, &x, train);
            x = if s < 3 {
                condition.density_after_block(&x, &y)
            } else {
                y
            };
        }
        let pooled = x.adaptive_avg_pool2d([1, 1]).flatten(1, -1);
        Ok(TailOutput {
            logits: self.head.forward(&pooled),
            boundaries,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::pipeline::trainable_parameters;
    use crate::ops;
    use tch::{Device, Kind};

    #[test]
    fn parameter_count_matches_the_reference() {
        let _rng = crate::model::init::lock_global_generator();
        // The standard CIFAR ResNet-18 with BN: 11,173,962 trainable parameters.
        let vs = nn::VarStore::new(Device::Cpu);
        let _ = ResnetConfig::new(Norm::Bn, 1.0).init(&vs.root(), InitScheme::Pytorch);
        assert_eq!(trainable_parameters(&vs), 11_173_962);
    }

    #[test]
    fn density_is_one_at_every_boundary_under_conservation() {
        let _rng = crate::model::init::lock_global_generator();
        let vs = nn::VarStore::new(Device::Cpu);
        let net = ResnetConfig::new(Norm::None, 0.125).init(&vs.root(), InitScheme::Pytorch);
        let x = Tensor::randn([3, 3, 32, 32], (Kind::Float, Device::Cpu));
        let c = Condition::Conservation { e0: 1.0 };
        let out = net.forward(&x, &c, false).unwrap();
        assert_eq!(out.logits.size(), vec![3, 10]);
        assert_eq!(out.boundaries.len(), 3);
        for b in &out.boundaries {
            let d = ops::slots(b) as f32;
            for e in ops::to_vec_f32(&ops::energy(b)) {
                assert!((e / d - 1.0).abs() < 1e-4, "density {}", e / d);
            }
        }
        assert_eq!(out.boundaries[0].size(), vec![3, 8, 32, 32]);
        assert_eq!(out.boundaries[2].size(), vec![3, 32, 8, 8]);
    }
}
