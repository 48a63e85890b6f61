//! Levers: other ways of computing the same training step, each of which `ecnp bench --levers`
//! measures alone against the step that training runs.
//!
//! A lever either leaves the numbers bit-identical on the same machine (then it may become the
//! default without a new key) or it does not (then adopting it is a keyed setting with its own
//! PyTorch parity test, never a silent change of existing models). The bench says which, by
//! comparing every variable of the two models after the same steps.
//!
//! Every field's `false` is what training runs ([`Levers::NONE`]): no lever has yet been measured
//! both faster and bit-identical (2026-12-22, `docs/timings.md`).

use tch::Tensor;

/// Which levers are pulled.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Levers {
    /// The pipeline's module A applies its three ReLUs in place, over BatchNorm's output, instead
    /// of allocating a fourth activation of each size (BatchNorm's backward reads its input, not
    /// its output, so autograd allows it; ReLU's backward reads the result either way).
    pub inplace_relu: bool,
    /// Module A's convolutions run in channels-last memory format (its weights and the images
    /// reordered once), which lets oneDNN skip the reorder of every activation it otherwise does
    /// around each convolution. Other kernels: the last bits may differ.
    pub channels_last: bool,
    /// Adam's denominator `√v / √(1 − β₂ᵗ) + ε` computed in one buffer, in place, instead of three
    /// temporaries (the same kernels in the same order).
    pub adam_in_place: bool,
}

impl Levers {
    /// The step training runs.
    pub const NONE: Levers = Levers { inplace_relu: false, channels_last: false, adam_in_place: false };

    /// Each lever alone, by the name the bench prints.
    pub const EACH: [(&'static str, Levers); 3] = [
        ("inplace-relu", Levers { inplace_relu: true, ..Levers::NONE }),
        ("channels-last", Levers { channels_last: true, ..Levers::NONE }),
        ("adam-in-place", Levers { adam_in_place: true, ..Levers::NONE }),
    ];
}

/// `x` (`[N, C, H, W]`) with the same shape and values, its memory laid out channels-last
/// (strides `[H·W·C, 1, W·C, C]`), as PyTorch's `x.contiguous(memory_format=torch.channels_last)`.
pub fn channels_last(x: &Tensor) -> Tensor {
    x.permute([0, 2, 3, 1]).contiguous().permute([0, 3, 1, 2])
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::{Device, Kind};

    #[test]
    fn channels_last_keeps_shape_and_values_and_has_nhwc_strides() {
        let x = Tensor::arange(2 * 3 * 4 * 5, (Kind::Float, Device::Cpu)).view([2, 3, 4, 5]);
        let y = channels_last(&x);
        assert_eq!(y.size(), vec![2, 3, 4, 5]);
        assert_eq!(y.stride(), vec![60, 1, 15, 3]);
        assert!(y.equal(&x));
    }

    #[test]
    fn each_lever_is_one_field_away_from_none() {
        for (name, l) in Levers::EACH {
            let pulled = [l.inplace_relu, l.channels_last, l.adam_in_place].iter().filter(|b| **b).count();
            assert_eq!(pulled, 1, "{name}");
        }
        assert_eq!(Levers::default(), Levers::NONE);
    }
}
