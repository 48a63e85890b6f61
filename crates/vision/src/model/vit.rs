//! A small vision transformer for CIFAR-10 (Experiment 8, beyond the paper: transformer seams).
//!
//! * **Front** (noise-independent): 4×4 patches embedded by a stride-4 convolution (64 tokens of
//!   `width`), a learned class token in front, learned position embeddings added: `[N, 65, width]`.
//! * **Blocks** (`depth`, pre-LN): `x + attn(LN₁(x))`, then `x + mlp(LN₂(x))`; multi-head
//!   self-attention (`heads`, scaled dot product, one fused qkv projection and an output
//!   projection) and an MLP of `mlp_ratio·width` with GELU (tanh-free, PyTorch's default).
//!   Without LN ([`Norm::None`]) the same block with the LayerNorms left out.
//! * **Head**: the final LN (pre-LN only) on the class token, then Linear(width → 10).
//! * **Behind a seam** ([`VitFront::Seam`], Experiment 8's modular case): no front; the input is
//!   another transformer's residual stream `[N, T, width]` (its class token first), so a
//!   transformer split at a block boundary is an upstream transformer of the first blocks (with
//!   a head of its own) and this one of the rest.
//!
//! The boundaries are the residual stream: after the front (boundary 0) and after each block,
//! where the condition's hooks act and noise can enter, as Experiment 2 does at every module
//! boundary. Not yet part of [`super::Arch`]: Experiment 8's grid wires it in.

use serde::{Deserialize, Serialize};
use tch::nn::{self, Module};
use tch::{Kind, Tensor};

use crate::error::VisionError;
use crate::model::condition::Condition;
use crate::model::init::{self, InitScheme};
use crate::model::{BoundaryNet, Inject, Norm, TailOutput, cross_density};

/// A transformer's shape, without its normalisation: what an experiment file's `[model.vit]`
/// says; each of the grid's `model.norms` (`pre_ln`, `none`) makes one [`VitConfig`] of it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VitShape {
    /// Patch side, pixels.
    pub patch: i64,
    /// Token width.
    pub width: i64,
    /// Blocks.
    pub depth: usize,
    /// Attention heads.
    pub heads: i64,
    /// MLP hidden width over `width`.
    pub mlp_ratio: i64,
}

impl VitShape {
    /// The transformer of this shape with normalisation `norm`.
    pub fn with_norm(self, norm: Norm) -> VitConfig {
        VitConfig {
            patch: self.patch,
            width: self.width,
            depth: self.depth,
            heads: self.heads,
            mlp_ratio: self.mlp_ratio,
            norm,
            front: VitFront::Images,
        }
    }

    /// What a preset changed from this shape to `small`, as a result lists it (every field that
    /// differs), or None where nothing did.
    pub fn change_to(&self, small: &VitShape) -> Option<String> {
        let fields = [
            ("width", self.width, small.width),
            ("depth", self.depth as i64, small.depth as i64),
            ("heads", self.heads, small.heads),
            ("mlp ratio", self.mlp_ratio, small.mlp_ratio),
            ("patch", self.patch, small.patch),
        ];
        let changed: Vec<String> = fields
            .iter()
            .filter(|(_, from, to)| from != to)
            .map(|(what, from, to)| format!("{what} {from} → {to}"))
            .collect();
        (!changed.is_empty()).then(|| format!("transformer {}", changed.join(", ")))
    }
}

/// What a transformer reads: images through its own front, or the residual stream another
/// transformer's blocks left (the downstream half of a split transformer).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum VitFront {
    /// Patch embedding, class token and positions: `[N, 3, 32, 32]` → `[N, T, W]`.
    #[default]
    Images,
    /// None: the input is already `[N, T, W]` tokens, the class token first.
    Seam,
}

impl VitFront {
    fn is_images(&self) -> bool {
        *self == VitFront::Images
    }
}

/// Architecture settings.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct VitConfig {
    /// Patch side, pixels (4: 64 tokens of a 32×32 image).
    pub patch: i64,
    /// Token width.
    pub width: i64,
    /// Blocks.
    pub depth: usize,
    /// Attention heads (dividing `width`).
    pub heads: i64,
    /// MLP hidden width over `width`.
    pub mlp_ratio: i64,
    /// LayerNorms or none.
    pub norm: Norm,
    /// Its input: images (every model but a split transformer's second half; left out of the
    /// file and of the model's key then, so keys made before the split existed stay valid).
    #[serde(default, skip_serializing_if = "VitFront::is_images")]
    pub front: VitFront,
}

impl VitConfig {
    /// The transformer: 4×4 patches, width 128, 6 blocks, 4 heads, MLP ×2, pre-LN.
    pub const fn small(norm: Norm) -> VitConfig {
        VitConfig {
            patch: 4,
            width: 128,
            depth: 6,
            heads: 4,
            mlp_ratio: 2,
            norm,
            front: VitFront::Images,
        }
    }

    /// The same blocks behind a seam: no front of its own.
    pub const fn behind_seam(self) -> VitConfig {
        VitConfig {
            front: VitFront::Seam,
            ..self
        }
    }

    /// Refuse a transformer that cannot be built: heads that do not divide the width, a patch
    /// that does not tile 32 pixels, BatchNorm (a ResNet's), an empty stack.
    pub fn check(&self) -> Result<(), VisionError> {
        let bad = |why: String| {
            Err(VisionError::TrainSetting {
                why: format!("vit: {why}"),
            })
        };
        if self.heads < 1 || self.width < 1 || self.width % self.heads != 0 {
            return bad(format!(
                "width {} must divide into {} heads",
                self.width, self.heads
            ));
        }
        if self.patch < 1 || 32 % self.patch != 0 {
            return bad(format!("the patch {} must tile 32 pixels", self.patch));
        }
        if self.depth < 1 || self.mlp_ratio < 1 {
            return bad(format!(
                "depth {} and mlp_ratio {} must be at least 1",
                self.depth, self.mlp_ratio
            ));
        }
        if self.norm == Norm::Bn {
            return bad("norm is pre_ln or none (BatchNorm is ResNet-18's)".into());
        }
        Ok(())
    }

    /// Tokens per image: the patches and the class token.
    pub fn tokens(&self) -> i64 {
        (32 / self.patch).pow(2) + 1
    }

    /// Build the transformer's parameters under `vs`: convolution and linear layers as PyTorch
    /// initialises them, LayerNorms at (1, 0), the class token and position embeddings N(0, 0.02²)
    /// (the ViT papers' choice), drawn in this order: embedding, tokens, blocks, head.
    pub fn init(&self, vs: &nn::Path, scheme: InitScheme) -> Result<Vit, VisionError> {
        self.check()?;
        let w = self.width;
        let front = (self.front == VitFront::Images).then(|| {
            let normal = nn::Init::Randn {
                mean: 0.0,
                stdev: 0.02,
            };
            Front {
                embed: init::patch_embedding(vs / "embed", 3, w, self.patch, scheme),
                cls: vs.var("cls", &[1, 1, w], normal),
                pos: vs.var("pos", &[1, self.tokens(), w], normal),
            }
        });
        let ln = |p: nn::Path| {
            (self.norm == Norm::PreLn).then(|| nn::layer_norm(p, vec![w], Default::default()))
        };
        let blocks = (0..self.depth)
            .map(|k| {
                let p = vs / format!("block{k}");
                Block {
                    ln1: ln(&p / "ln1"),
                    qkv: init::linear(&p / "qkv", w, 3 * w, scheme),
                    proj: init::linear(&p / "proj", w, w, scheme),
                    ln2: ln(&p / "ln2"),
                    fc1: init::linear(&p / "fc1", w, self.mlp_ratio * w, scheme),
                    fc2: init::linear(&p / "fc2", self.mlp_ratio * w, w, scheme),
                }
            })
            .collect();
        let ln_out = ln(vs / "ln");
        let head = init::linear(vs / "head", w, 10, scheme);
        Ok(Vit {
            config: *self,
            front,
            blocks,
            ln_out,
            head,
        })
    }
}

/// One pre-LN block.
#[derive(Debug)]
struct Block {
    ln1: Option<nn::LayerNorm>,
    qkv: nn::Linear,
    proj: nn::Linear,
    ln2: Option<nn::LayerNorm>,
    fc1: nn::Linear,
    fc2: nn::Linear,
}

/// `x` through `ln` where the block has one.
fn norm(ln: &Option<nn::LayerNorm>, x: &Tensor) -> Tensor {
    ln.as_ref()
        .map_or_else(|| x.shallow_clone(), |l| l.forward(x))
}

impl Block {
    /// # Shapes
    /// `x`: `[N, T, W]` → `[N, T, W]`
    fn forward(&self, x: &Tensor, heads: i64) -> Tensor {
        let (n, t, w) = x.size3().expect("tokens are [N, T, W]");
        let qkv = norm(&self.ln1, x)
            .apply(&self.qkv)
            .view([n, t, 3, heads, w / heads])
            .permute([2, 0, 3, 1, 4]);
        let (q, k, v) = (qkv.get(0), qkv.get(1), qkv.get(2));
        let scores = q.matmul(&k.transpose(-2, -1)) / ((w / heads) as f64).sqrt();
        let attn = scores
            .softmax(-1, Kind::Float)
            .matmul(&v)
            .transpose(1, 2)
            .reshape([n, t, w]);
        let x = x + attn.apply(&self.proj);
        let h = norm(&self.ln2, &x)
            .apply(&self.fc1)
            .gelu("none")
            .apply(&self.fc2);
        x + h
    }
}

/// Patch embedding, class token, positions.
#[derive(Debug)]
struct Front {
    embed: nn::Conv2D,
    cls: Tensor,
    pos: Tensor,
}

/// The transformer's layers.
#[derive(Debug)]
pub struct Vit {
    /// The architecture it was built from.
    pub config: VitConfig,
    /// None behind a seam.
    front: Option<Front>,
    blocks: Vec<Block>,
    ln_out: Option<nn::LayerNorm>,
    head: nn::Linear,
}

impl BoundaryNet for Vit {
    /// The residual stream after the front and after each block.
    fn boundaries(&self) -> usize {
        self.blocks.len() + 1
    }

    /// Patches embedded, the class token in front, positions added; behind a seam, the seam's
    /// tokens as they are.
    ///
    /// # Shapes
    /// `images`: `[N, 3, 32, 32]` (behind a seam `[N, T, W]`) → `[N, T, W]`
    fn features(&self, images: &Tensor, _condition: &Condition, _train: bool) -> Tensor {
        let Some(f) = &self.front else {
            return images.shallow_clone();
        };
        let n = images.size()[0];
        let patches = images.apply(&f.embed).flatten(2, -1).transpose(1, 2);
        Tensor::cat(&[f.cls.expand([n, 1, self.config.width], true), patches], 1) + &f.pos
    }

    /// The condition's entry hook on the embedded tokens, every block with the condition's hook on
    /// its output (the residual stream), noise at each boundary, then the head on the class token.
    /// The hooks are the density forms, as ResNet-18's: conservation's `E0` is a density per slot
    /// (ρ0 = 1: every slot at RMS 1), so one setting fits any width; per-token conservation is
    /// its own operator at every boundary either way.
    ///
    /// # Shapes
    /// `features`: `[N, T, W]` → logits `[N, 10]`
    fn tail(
        &self,
        features: &Tensor,
        condition: &Condition,
        _train: bool,
        inject: Inject<'_>,
    ) -> Result<TailOutput, VisionError> {
        let mut x = cross_density(0, condition.density_entry(features), condition, inject)?;
        let mut boundaries = vec![x.shallow_clone()];
        for (k, block) in self.blocks.iter().enumerate() {
            let y = condition.density_after_block(&x, &block.forward(&x, self.config.heads));
            x = cross_density(k + 1, y, condition, inject)?;
            boundaries.push(x.shallow_clone());
        }
        let cls = norm(&self.ln_out, &x).select(1, 0);
        Ok(TailOutput {
            logits: cls.apply(&self.head),
            boundaries,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::Device;

    #[test]
    fn the_small_vit_has_its_counted_parameters_and_shapes() {
        let _rng = crate::model::init::lock_global_generator();
        let vs = nn::VarStore::new(Device::Cpu);
        let vit = VitConfig::small(Norm::PreLn)
            .init(&vs.root(), InitScheme::Pytorch)
            .unwrap();
        // embed 3·16·128 + 128; cls 128; pos 65·128; per block 2 LNs (2·256), qkv 128·384 + 384,
        // proj 128² + 128, fc1 128·256 + 256, fc2 256·128 + 128; final LN 256; head 1290.
        let block =
            2 * 256 + (128 * 384 + 384) + (128 * 128 + 128) + (128 * 256 + 256) + (256 * 128 + 128);
        let want = (3 * 16 * 128 + 128) + 128 + 65 * 128 + 6 * block + 256 + 1290;
        assert_eq!(
            crate::model::pipeline::trainable_parameters(&vs),
            want as i64
        );
        let x = Tensor::randn([2, 3, 32, 32], (Kind::Float, Device::Cpu));
        let out = vit.forward(&x, &Condition::Baseline, false).unwrap();
        assert_eq!(
            (
                out.logits.size(),
                out.boundaries.len(),
                out.boundaries[3].size()
            ),
            (vec![2, 10], 7, vec![2, 65, 128])
        );
        // Without LN the same blocks lose their four LayerNorm vectors each, and the head its one.
        let vs2 = nn::VarStore::new(Device::Cpu);
        let _ = VitConfig::small(Norm::None)
            .init(&vs2.root(), InitScheme::Pytorch)
            .unwrap();
        assert_eq!(
            crate::model::pipeline::trainable_parameters(&vs2),
            want as i64 - 6 * 512 - 256
        );
        assert!(
            VitConfig {
                heads: 3,
                ..VitConfig::small(Norm::PreLn)
            }
            .init(&vs2.root(), InitScheme::Pytorch)
            .is_err()
        );
    }

    /// A transformer split at block 3 is the whole transformer: U (the front and the first three
    /// blocks) and D (the last three behind the seam, with the head) holding the whole one's
    /// weights compute its logits from U's last boundary, bit for bit (the same operations on
    /// the same tensors in the same order).
    #[test]
    fn a_split_transformer_composes_to_the_whole_one() {
        let _rng = crate::model::init::lock_global_generator();
        for norm in [Norm::PreLn, Norm::None] {
            let whole = VitConfig {
                width: 32,
                heads: 2,
                ..VitConfig::small(norm)
            };
            let half = VitConfig { depth: 3, ..whole };
            let (vw, vu, vd) = (
                nn::VarStore::new(Device::Cpu),
                nn::VarStore::new(Device::Cpu),
                nn::VarStore::new(Device::Cpu),
            );
            let w = whole.init(&vw.root(), InitScheme::Pytorch).unwrap();
            let u = half.init(&vu.root(), InitScheme::Pytorch).unwrap();
            let d = half
                .behind_seam()
                .init(&vd.root(), InitScheme::Pytorch)
                .unwrap();
            // D has no front: the whole one's parameters less the embedding, tokens, positions
            // and three blocks.
            assert!(!vd.variables().contains_key("pos") && !vd.variables().contains_key("cls"));
            let all = vw.variables();
            let _g = tch::no_grad_guard();
            for (name, mut v) in vu.variables() {
                if name.starts_with("block")
                    || name.starts_with("embed")
                    || name == "cls"
                    || name == "pos"
                {
                    v.copy_(&all[&name]);
                }
            }
            for (name, mut v) in vd.variables() {
                let from = match name.strip_prefix("block") {
                    Some(rest) => {
                        let (k, field) = rest.split_once('.').unwrap();
                        format!("block{}.{field}", k.parse::<usize>().unwrap() + 3)
                    }
                    None => name.clone(),
                };
                v.copy_(&all[&from]);
            }
            let x = Tensor::randn([3, 3, 32, 32], (Kind::Float, Device::Cpu));
            let want = w.forward(&x, &Condition::Baseline, false).unwrap().logits;
            let seam = u.forward(&x, &Condition::Baseline, false).unwrap();
            let seam = seam.boundaries.last().unwrap();
            assert_eq!(seam.size(), [3, 65, 32]);
            let got = d.forward(seam, &Condition::Baseline, false).unwrap().logits;
            assert!(got.equal(&want), "{norm:?}: {got} vs {want}");
        }
    }
}
