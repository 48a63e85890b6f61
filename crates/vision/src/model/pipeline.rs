//! The CNN+FC pipeline of the paper's §3.1.
//!
//! * **Module A** (feature extractor): Conv(3→32, 3×3, pad 1) → BN → ReLU → MaxPool2 → Conv(32→64) →
//!   BN → ReLU → MaxPool2 → Conv(64→d) → BN → ReLU → global AvgPool → flatten.
//! * **K − 1 processing blocks** `f_k(x) = ReLU(BN(W_k x + b_k))`, `W_k ∈ R^{d×d}`.
//! * **Head** Linear(d → 10), never conserved.
//!
//! * **Gate** (only with `gate_hidden`, for §5.2's Conservation V2 and its parameter-matched
//!   BiggerBaseline): each block's raw output is multiplied by a learned per-dimension gate
//!   `g = sigmoid(W₂·ReLU(W₁·[x_prev; y] + b₁) + b₂) ∈ (0, 1)^d` before the condition's hook, so
//!   under conservation the block's energy is redistributed non-uniformly across neurons.
//!
//! A depth-K pipeline has K module boundaries: after module A and after each block. Boundary 0 is
//! where Experiments 1 and 3 inject noise; Experiment 2 injects at all K.
//!
//! The forward pass is split so that evaluation can compute module A once per model and sweep the
//! noise through the tail only ([`Pipeline::features`] then [`Pipeline::tail`]).

use serde::{Deserialize, Serialize};
use tch::nn::{self, Module};
use tch::{Kind, Tensor};

use crate::error::VisionError;
use crate::levers::Levers;
use crate::model::condition::{BoundaryAffine, Condition};
use crate::model::init::{self, InitScheme};
use crate::model::memory_format::{self, MemoryFormat};
use crate::model::{BoundaryNet, Inject, TailOutput, cross};

/// Architecture settings.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct PipelineConfig {
    /// Pipeline depth K (module A + K − 1 blocks), ≥ 2 in the paper.
    pub depth: usize,
    /// Feature dimension d.
    pub d: i64,
    /// Hidden width of each block's learned gate (None: no gate, the paper's pipeline). Absent
    /// from the serialised config when None, so gate-less model keys do not depend on it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gate_hidden: Option<i64>,
    /// The memory format module A's convolutions compute in. Absent from the serialised config
    /// when contiguous (the default), so the keys of models made before it do not move.
    #[serde(default, skip_serializing_if = "MemoryFormat::is_contiguous")]
    pub memory_format: MemoryFormat,
    /// The learnable affine read at every boundary (the affine RMSNorm / LayerNorm controls).
    /// Absent from the serialised config when none, so the keys of other models do not move.
    #[serde(default, skip_serializing_if = "BoundaryAffine::is_none")]
    pub boundary_affine: BoundaryAffine,
}

impl PipelineConfig {
    /// The paper's pipeline of depth `depth` and feature dimension `d`: no gate, contiguous.
    pub const fn plain(depth: usize, d: i64) -> PipelineConfig {
        PipelineConfig {
            depth,
            d,
            gate_hidden: None,
            memory_format: MemoryFormat::Contiguous,
            boundary_affine: BoundaryAffine::None,
        }
    }

    /// This architecture as `condition` trains it: the gated pipeline (gate width `gate_hidden`)
    /// for the conditions that run on one, the boundary affine for the conditions that carry one.
    pub fn under(self, condition: &Condition, gate_hidden: Option<i64>) -> PipelineConfig {
        PipelineConfig {
            gate_hidden: if condition.gated() { gate_hidden } else { None },
            boundary_affine: condition.boundary_affine(),
            ..self
        }
    }

    /// Build the pipeline's parameters under `vs`, initialised by `scheme` (drawn in the same
    /// order whatever the memory format, then laid out in it).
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
        let tail = Tail::init(vs, self.depth - 1, self.d, self.gate_hidden, scheme)
            .with_affine(vs, self.boundary_affine);
        let mut p = Pipeline {
            config: *self,
            module_a,
            tail,
            levers: Levers::NONE,
            format: MemoryFormat::Contiguous,
        };
        p.set_format(self.memory_format);
        p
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
    gate: Option<Gate>,
}

/// A block's learned gate: `[x_prev; y]` (2d) → hidden → d, sigmoid.
#[derive(Debug)]
struct Gate {
    hidden: nn::Linear,
    out: nn::Linear,
}

impl Gate {
    /// # Shapes
    /// `x_prev`, `y`: `[N, d]` → `[N, d]` in (0, 1)
    fn forward(&self, x_prev: &Tensor, y: &Tensor) -> Tensor {
        Tensor::cat(&[x_prev, y], 1)
            .apply(&self.hidden)
            .relu()
            .apply(&self.out)
            .sigmoid()
    }
}

/// The pipeline's layers.
#[derive(Debug)]
pub struct Pipeline {
    /// The architecture it was built from.
    pub config: PipelineConfig,
    module_a: ModuleA,
    tail: Tail,
    /// How module A computes (the bench's levers; [`Levers::NONE`] unless set).
    levers: Levers,
    /// The memory format module A computes in now: the config's, or channels-last by the lever.
    format: MemoryFormat,
}

impl Pipeline {
    /// Compute module A with the levers `chosen` from now on (its Adam lever is the optimiser's);
    /// the channels-last lever off, in the config's memory format. Build the optimiser after this,
    /// so that its moments take the weights' layout.
    pub fn set_levers(&mut self, chosen: Levers) {
        self.levers = chosen;
        self.set_format(if chosen.channels_last {
            MemoryFormat::ChannelsLast
        } else {
            self.config.memory_format
        });
    }

    /// Lay module A's convolution weights out in `format` (in place: same values, same variables).
    fn set_format(&mut self, format: MemoryFormat) {
        if format != self.format {
            let m = &mut self.module_a;
            memory_format::set_conv_format([&mut m.conv1, &mut m.conv2, &mut m.conv3], format);
            self.format = format;
        }
    }
}

/// The learnable affine of one boundary's normaliser, named as PyTorch's `nn.RMSNorm` /
/// `nn.LayerNorm` name theirs (`norm<k>.weight`, `norm<k>.bias`).
#[derive(Debug)]
struct Affine {
    weight: Tensor,
    bias: Option<Tensor>,
}

impl Affine {
    /// # Shapes
    /// `s`: `[N, d]` → `[N, d]`
    fn forward(&self, s: &Tensor) -> Tensor {
        match &self.bias {
            Some(b) => s * &self.weight + b,
            None => s * &self.weight,
        }
    }
}

/// The pipeline after module A: the processing blocks and the head, with the condition's hooks at
/// every boundary. A pipeline's tail, and on its own Experiment 6's downstream module.
#[derive(Debug)]
pub(crate) struct Tail {
    blocks: Vec<Block>,
    head: nn::Linear,
    /// One per boundary where the config carries an affine (else empty): what the next layer
    /// reads the boundary's signal through.
    affines: Vec<Affine>,
}

impl Tail {
    /// `blocks` processing blocks of width `d` (each gated when `gate_hidden` is set) and the head,
    /// under `vs` as `block<k>` and `head`: the names a whole pipeline's checkpoint uses.
    pub(crate) fn init(
        vs: &nn::Path,
        blocks: usize,
        d: i64,
        gate_hidden: Option<i64>,
        scheme: InitScheme,
    ) -> Tail {
        let blocks = (1..=blocks)
            .map(|k| {
                let p = vs / format!("block{k}");
                let gate = gate_hidden.map(|h| Gate {
                    hidden: init::linear(&p / "gate" / "hidden", 2 * d, h, scheme),
                    out: init::linear(&p / "gate" / "out", h, d, scheme),
                });
                Block {
                    linear: init::linear(&p / "linear", d, d, scheme),
                    bn: init::batch_norm1d(&p / "bn", d, scheme),
                    gate,
                }
            })
            .collect();
        Tail {
            blocks,
            head: init::linear(vs / "head", d, 10, scheme),
            affines: Vec::new(),
        }
    }

    /// This tail with `affine` at every boundary, under `vs` as `norm<k>` (k = the boundary),
    /// initialised as PyTorch initialises its norms' affines (weight 1, bias 0: no random draw, so
    /// the other layers' initial weights do not move).
    fn with_affine(mut self, vs: &nn::Path, affine: BoundaryAffine) -> Tail {
        let d = self.head.ws.size()[1];
        if affine != BoundaryAffine::None {
            self.affines = (0..self.boundaries())
                .map(|k| {
                    let p = vs / format!("norm{k}");
                    Affine {
                        weight: p.ones("weight", &[d]),
                        bias: (affine == BoundaryAffine::GainBias).then(|| p.zeros("bias", &[d])),
                    }
                })
                .collect();
        }
        self
    }

    /// Boundary `k`'s signal as the next layer reads it: through the boundary's affine, if any.
    fn read(&self, k: usize, x: &Tensor) -> Tensor {
        match self.affines.get(k) {
            Some(a) => a.forward(x),
            None => x.shallow_clone(),
        }
    }

    /// The boundaries it has: its input's and one after each block.
    pub(crate) fn boundaries(&self) -> usize {
        self.blocks.len() + 1
    }

    /// The condition's entry hook on `features`, then every block and the head. `inject(k, x)` is
    /// called at boundary k (0 = the input, k = after block k) with the activation about to cross
    /// it, and returns it with noise (or unchanged); after a change the condition's `after_noise`
    /// hook runs.
    ///
    /// # Shapes
    /// `features`: `[N, d]` → logits `[N, 10]`
    pub(crate) fn forward(
        &self,
        features: &Tensor,
        condition: &Condition,
        train: bool,
        inject: Inject<'_>,
    ) -> Result<TailOutput, VisionError> {
        let mut x = cross(0, condition.entry(features), condition, inject)?;
        let mut boundaries = vec![x.shallow_clone()];
        for (k, block) in self.blocks.iter().enumerate() {
            let y = self
                .read(k, &x)
                .apply(&block.linear)
                .apply_t(&block.bn, train)
                .relu();
            let y = match &block.gate {
                Some(g) => g.forward(&x, &y) * y,
                None => y,
            };
            let y = condition.after_block(&x, &y);
            x = cross(k + 1, y, condition, inject)?;
            boundaries.push(x.shallow_clone());
        }
        Ok(TailOutput {
            logits: self.head.forward(&self.read(self.blocks.len(), &x)),
            boundaries,
        })
    }

    /// The squared spectral norm of each block's BN-folded linear map; None for gated blocks (the
    /// gate makes the block's map depend on its input).
    pub(crate) fn block_gains(&self) -> Option<Vec<f64>> {
        let _g = tch::no_grad_guard();
        self.blocks
            .iter()
            .map(|b| {
                if b.gate.is_some() {
                    return None;
                }
                let gamma =
                    b.bn.ws
                        .as_ref()
                        .map(|w| w.to_kind(Kind::Double))
                        .unwrap_or_else(|| b.bn.running_var.ones_like().to_kind(Kind::Double));
                let scale = gamma / (b.bn.running_var.to_kind(Kind::Double) + init::BN_EPS).sqrt();
                let w = b.linear.ws.to_kind(Kind::Double) * scale.unsqueeze(1);
                // σ_max(W)² is the largest eigenvalue of Wᵀ·W.
                Some(
                    w.tr()
                        .matmul(&w)
                        .linalg_eigvalsh("L")
                        .max()
                        .double_value(&[]),
                )
            })
            .collect()
    }
}

impl BoundaryNet for Pipeline {
    /// K boundaries: after module A and after each of the K − 1 blocks.
    fn boundaries(&self) -> usize {
        self.tail.boundaries()
    }

    /// Module A: images to features (it does not depend on the condition).
    ///
    /// # Shapes
    /// `images`: `[N, 3, 32, 32]` → `[N, d]`
    fn features(&self, images: &Tensor, _condition: &Condition, train: bool) -> Tensor {
        let m = &self.module_a;
        let relu = |mut t: Tensor| {
            if self.levers.inplace_relu {
                t.relu_()
            } else {
                t.relu()
            }
        };
        let images = memory_format::lay_out(images, self.format);
        let x = relu(images.apply(&m.conv1).apply_t(&m.bn1, train)).max_pool2d_default(2);
        let x = relu(x.apply(&m.conv2).apply_t(&m.bn2, train)).max_pool2d_default(2);
        relu(x.apply(&m.conv3).apply_t(&m.bn3, train))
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
        self.tail.forward(features, condition, train, inject)
    }

    /// The squared spectral norm of each block's BN-folded linear map; None for gated blocks (the
    /// gate makes the block's map depend on its input).
    fn block_gains(&self) -> Option<Vec<f64>> {
        self.tail.block_gains()
    }
}

/// Number of trainable parameters in `vs` (BN weight and bias counted, running statistics not).
pub fn trainable_parameters(vs: &nn::VarStore) -> i64 {
    vs.trainable_variables()
        .iter()
        .map(|t| t.numel() as i64)
        .sum()
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::{Device, Kind};

    #[test]
    fn parameter_counts_match_the_paper() {
        let _rng = crate::model::init::lock_global_generator();
        // Paper, Table 1: 61,578 at depth 2 and 74,442 at depth 5 for d = 64.
        for (depth, want) in [(2, 61_578), (5, 74_442)] {
            let vs = nn::VarStore::new(Device::Cpu);
            let _p = PipelineConfig::plain(depth, 64).init(&vs.root(), InitScheme::Pytorch);
            assert_eq!(trainable_parameters(&vs), want, "depth {depth}");
        }
    }

    #[test]
    fn the_gated_pipeline_has_the_papers_v2_parameter_count() {
        let _rng = crate::model::init::lock_global_generator();
        // §5.2: Conservation V2 (and BiggerBaseline, parameter-matched) has 98,698 parameters at
        // depth 2; a gate of hidden width 3d = 192 gives exactly that.
        let vs = nn::VarStore::new(Device::Cpu);
        let _p = PipelineConfig {
            gate_hidden: Some(192),
            ..PipelineConfig::plain(2, 64)
        }
        .init(&vs.root(), InitScheme::Pytorch);
        assert_eq!(trainable_parameters(&vs), 98_698);
    }

    #[test]
    fn gated_conservation_still_conserves() {
        let _rng = crate::model::init::lock_global_generator();
        let vs = nn::VarStore::new(Device::Cpu);
        let p = PipelineConfig {
            gate_hidden: Some(48),
            ..PipelineConfig::plain(3, 16)
        }
        .init(&vs.root(), InitScheme::Pytorch);
        let x = Tensor::randn([5, 3, 32, 32], (Kind::Float, Device::Cpu));
        let out = p
            .forward(&x, &Condition::ConservationV2 { e0: 16.0 }, false)
            .unwrap();
        for b in &out.boundaries {
            for e in crate::ops::to_vec_f32(&crate::ops::energy(b)) {
                assert!((e - 16.0).abs() < 1e-3, "{e}");
            }
        }
        // BiggerBaseline is the same network without the operators: same weights, other logits,
        // and its boundary energies are whatever the layers make.
        let big = p.forward(&x, &Condition::BiggerBaseline, false).unwrap();
        assert!(!big.logits.allclose(&out.logits, 1e-4, 1e-4, false));
        assert!(
            crate::ops::to_vec_f32(&crate::ops::energy(&big.boundaries[1]))
                .iter()
                .any(|e| (e - 16.0).abs() > 0.1)
        );
    }

    /// Module A's output and every gradient after one training step, under `levers`.
    fn one_step(levers: Levers) -> (Tensor, Vec<Tensor>) {
        let _rng = crate::model::init::seed_global_generator(6);
        let vs = nn::VarStore::new(Device::Cpu);
        let mut p = PipelineConfig::plain(2, 16).init(&vs.root(), InitScheme::Pytorch);
        p.set_levers(levers);
        let x = Tensor::randn([8, 3, 32, 32], (Kind::Float, Device::Cpu));
        let features = p.features(&x, &Condition::Baseline, true);
        let out = p
            .tail(&features, &Condition::Baseline, true, &mut |_, _| Ok(None))
            .unwrap();
        out.logits.sum(Kind::Float).backward();
        let grads = vs
            .trainable_variables()
            .iter()
            .map(|v| v.grad().copy())
            .collect();
        (features.detach().copy(), grads)
    }

    #[test]
    fn inplace_relu_is_bit_identical_and_channels_last_is_the_same_function() {
        let (f0, g0) = one_step(Levers::NONE);
        let (f1, g1) = one_step(Levers {
            inplace_relu: true,
            ..Levers::NONE
        });
        assert!(f0.equal(&f1));
        assert!(
            g0.iter().zip(&g1).all(|(a, b)| a.equal(b)),
            "in-place ReLU changes no gradient bit"
        );
        // Other kernels, the same function. Features: the convolutions' sums (≤ 576 terms each)
        // rounded in another order, relative ~1e-6 measured; 1e-4 leaves room for BatchNorm.
        let (f2, g2) = one_step(Levers {
            channels_last: true,
            ..Levers::NONE
        });
        assert!(f0.allclose(&f2, 1e-4, 1e-5, false));
        // Gradients: a weight's gradient sums 8 · 32 · 32 = 8,192 terms, whose rounding in another
        // order is bounded by n·ε ≈ 4.9e-4 of their summed size; the convolutions' biases (before
        // BatchNorm, so their true gradient is 0) are nothing but that rounding. So each gradient
        // is compared with the step's largest one: at most 3.7e-5 of it measured at 1, 2 and 4 threads.
        let scale = g0
            .iter()
            .map(|g| g.abs().max().double_value(&[]))
            .fold(0.0, f64::max);
        for (a, b) in g0.iter().zip(&g2) {
            let diff = (a - b).abs().max().double_value(&[]);
            assert!(
                diff <= 1e-3 * scale,
                "{diff} against the largest gradient {scale}"
            );
        }
    }

    #[test]
    fn the_memory_format_lays_out_the_same_initial_weights() {
        let init = |memory_format| {
            let _rng = crate::model::init::seed_global_generator(3);
            let vs = nn::VarStore::new(Device::Cpu);
            let _p = PipelineConfig {
                memory_format,
                ..PipelineConfig::plain(2, 16)
            }
            .init(&vs.root(), InitScheme::Pytorch);
            vs
        };
        let (a, b) = (
            init(MemoryFormat::Contiguous),
            init(MemoryFormat::ChannelsLast),
        );
        let (a, b) = (a.variables(), b.variables());
        for (name, v) in &a {
            assert!(v.equal(&b[name]), "{name}: the same values");
            // Only the convolutions' 4-d weights change layout.
            let channels_last = name.starts_with("module_a.conv") && name.ends_with(".weight");
            assert_eq!(!b[name].is_contiguous(), channels_last, "{name}");
        }
    }

    #[test]
    fn block_gains_are_the_folded_spectral_norms() {
        let _rng = crate::model::init::lock_global_generator();
        // At init (BN weight 1, var 1) the folded map is W/√(1 + eps): its σ_max² is that of W.
        let vs = nn::VarStore::new(Device::Cpu);
        let p = PipelineConfig::plain(3, 16).init(&vs.root(), InitScheme::Pytorch);
        let g = p.block_gains().unwrap();
        assert_eq!(g.len(), 2);
        let w = vs.variables()["block1.linear.weight"].to_kind(Kind::Double);
        let (_, s, _) = w.svd(true, false);
        let want = s.max().double_value(&[]).powi(2) / (1.0 + init::BN_EPS);
        assert!((g[0] / want - 1.0).abs() < 1e-9, "{} vs {want}", g[0]);
        let gated = PipelineConfig {
            gate_hidden: Some(8),
            ..PipelineConfig::plain(2, 16)
        }
        .init(&(&vs.root() / "g"), InitScheme::Pytorch);
        assert!(gated.block_gains().is_none());
    }

    #[test]
    fn shapes_and_boundaries() {
        let _rng = crate::model::init::lock_global_generator();
        let vs = nn::VarStore::new(Device::Cpu);
        let p = PipelineConfig::plain(4, 16).init(&vs.root(), InitScheme::Pytorch);
        let x = Tensor::randn([5, 3, 32, 32], (Kind::Float, Device::Cpu));
        let out = p
            .forward(&x, &Condition::Conservation { e0: 16.0 }, false)
            .unwrap();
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
