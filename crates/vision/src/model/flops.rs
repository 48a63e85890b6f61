//! How much arithmetic a model does per image: the multiply-accumulates of its convolutions and
//! linear maps in one forward pass (the GEMM work; BatchNorm, ReLU, pooling and the conditions'
//! operators are elementwise and left out, a few per cent at most). A training step is counted as
//! three forward passes (the forward, and the backward's two products per layer: the gradient of
//! the input and of the weight), the usual convention; a FLOP is half a multiply-accumulate.
//! `ecnp bench` divides the achieved rate by the machine's measured dense-GEMM rate.

use super::{Arch, PipelineConfig, ResnetConfig};

/// Multiply-accumulates of a `k × k` convolution from `i` to `o` channels over an `h × w` output.
fn conv(i: i64, o: i64, k: i64, h: i64, w: i64) -> u64 {
    (i * o * k * k * h * w) as u64
}

/// The processing blocks' and the head's linear maps of a pipeline tail (its gates included).
fn tail(blocks: usize, d: i64, gate_hidden: Option<i64>) -> u64 {
    let gate = gate_hidden.map_or(0, |h| 2 * d * h + h * d);
    blocks as u64 * (d * d + gate) as u64 + (d * 10) as u64
}

fn pipeline(c: &PipelineConfig) -> u64 {
    // Module A at 32×32 input: conv 3→32 at 32², pool; 32→64 at 16², pool; 64→d at 8².
    conv(3, 32, 3, 32, 32)
        + conv(32, 64, 3, 16, 16)
        + conv(64, c.d, 3, 8, 8)
        + tail(c.depth - 1, c.d, c.gate_hidden)
}

fn resnet(c: &ResnetConfig) -> u64 {
    let w = c.widths();
    // The CIFAR stem keeps 32×32; stages 2–4 halve the side in their first block.
    let mut macs = conv(3, w[0], 3, 32, 32);
    let mut inp = w[0];
    for (s, &o) in w.iter().enumerate() {
        let side = 32 >> s;
        // Block 1: a (stride 1 or 2), b, and a 1×1 projection when the shape changes; block 2: two.
        macs += conv(inp, o, 3, side, side) + 3 * conv(o, o, 3, side, side);
        if inp != o || s > 0 {
            macs += conv(inp, o, 1, side, side);
        }
        inp = o;
    }
    macs + (inp * 10) as u64
}

impl super::vit::VitConfig {
    /// Multiply-accumulates of one forward pass of one 32×32 image: the patch embedding, per block
    /// the qkv, output and two MLP projections of every token (`T·W²·(4 + 2r)`) and attention's
    /// two token-by-token products (`2·T²·W`, over all heads together), and the head. Softmax,
    /// GELU and the LayerNorms are elementwise and left out, as everywhere here.
    pub fn forward_macs(&self) -> u64 {
        let (t, w, r) = (self.tokens(), self.width, self.mlp_ratio);
        let side = 32 / self.patch;
        let embed = match self.front {
            super::vit::VitFront::Images => conv(3, w, self.patch, side, side),
            super::vit::VitFront::Seam => 0,
        };
        let block = t * w * w * (4 + 2 * r) + 2 * t * t * w;
        embed + self.depth as u64 * block as u64 + (w * 10) as u64
    }

    /// FLOPs of one training step per image: 3 forward passes' multiply-accumulates, 2 FLOPs each.
    pub fn train_flops_per_image(&self) -> u64 {
        6 * self.forward_macs()
    }
}

impl Arch {
    /// Multiply-accumulates of one forward pass of one 32×32 image.
    pub fn forward_macs(&self) -> u64 {
        match self {
            Arch::Pipeline(c) => pipeline(c),
            Arch::Resnet18(c) => resnet(c),
            Arch::Downstream(c) => tail(c.blocks, c.d, None),
            Arch::Vit(c) => c.forward_macs(),
        }
    }

    /// FLOPs of one training step per image: 3 forward passes' multiply-accumulates, 2 FLOPs each.
    pub fn train_flops_per_image(&self) -> u64 {
        6 * self.forward_macs()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::{DownstreamConfig, Norm};

    #[test]
    fn the_small_vit_does_seven_times_the_small_pipeline_s_arithmetic() {
        use crate::model::Norm;
        use crate::model::vit::VitConfig;
        // Embedding 3·128·16·64 = 393,216; a block 65·128²·8 + 2·65²·128 = 8,519,680 + 1,081,600;
        // six of them; the head 1,280: 58.0 M multiply-accumulates, 348 MFLOP a training image,
        // 7.3× the depth-2 pipeline's 47.8.
        let v = VitConfig::small(Norm::PreLn);
        assert_eq!(
            v.forward_macs(),
            393_216 + 6 * (8_519_680 + 1_081_600) + 1_280
        );
        assert_eq!(v.train_flops_per_image(), 348_013_056);
        // LayerNorm costs no GEMM work.
        assert_eq!(
            VitConfig::small(Norm::None).forward_macs(),
            v.forward_macs()
        );
        let p = Arch::Pipeline(PipelineConfig::plain(2, 64)).train_flops_per_image();
        assert_eq!(
            (v.train_flops_per_image() as f64 / p as f64 * 10.0).round(),
            73.0
        );
    }

    #[test]
    fn the_counts_are_the_layers_arithmetic() {
        // Depth-2 pipeline, d = 64: 884,736 + 4,718,592 + 2,359,296 (module A) + 4,096 (one block)
        // + 640 (head): the ≈ 16 MFLOP a forward pass the performance issue names.
        let p = Arch::Pipeline(PipelineConfig::plain(2, 64));
        assert_eq!(p.forward_macs(), 7_967_360);
        assert_eq!(p.train_flops_per_image(), 47_804_160);
        // A gate of hidden width h adds 2d·h + h·d per block.
        let g = Arch::Pipeline(PipelineConfig {
            gate_hidden: Some(192),
            ..PipelineConfig::plain(2, 64)
        });
        assert_eq!(g.forward_macs() - p.forward_macs(), 3 * 64 * 192);
        // The CIFAR ResNet-18 at full width: 555,422,720 multiply-accumulates, the 0.56 GMACs
        // usually quoted for it; the stem 1,769,472, stage 1 150,994,944, stages 2–4 134,217,728
        // each (a 1×1 projection of 2,097,152 among them), the head 5,120.
        let r = |width| Arch::Resnet18(ResnetConfig::new(Norm::Bn, width)).forward_macs();
        assert_eq!(r(1.0), 555_422_720);
        // Quarter width: every product of two channel counts ×1/16, the stem's and head's ×1/4.
        assert_eq!(
            r(0.25),
            1_769_472 / 4 + (150_994_944 + 3 * 134_217_728) / 16 + 5_120 / 4
        );
        // BatchNorm costs no GEMM work: with and without it the count is the same.
        assert_eq!(
            Arch::Resnet18(ResnetConfig::new(Norm::None, 1.0)).forward_macs(),
            r(1.0)
        );
        assert_eq!(
            Arch::Downstream(DownstreamConfig {
                blocks: 1,
                d: 64,
                seam_batchnorm: false
            })
            .forward_macs(),
            4_096 + 640
        );
    }
}
