//! A network's memory format ([`MemoryFormat`], a keyed setting): its convolutions' weights and its
//! input images laid out channels-last, which every convolution, BatchNorm, ReLU, pooling and sum
//! after them keeps, as PyTorch's `model.to(memory_format=torch.channels_last)` with
//! `x.contiguous(memory_format=torch.channels_last)` does.
//!
//! Values never depend on the layout (a tensor's logical order is the same, and everything that
//! reads values out — noise, checkpoints, energies — reads them in that order); only the kernels'
//! summation order does, so the last bits differ.

use tch::Tensor;
use tch::nn;

pub use ecnp_core::arch::MemoryFormat;

/// `x` (`[N, C, H, W]`) with the same shape and values, its memory laid out channels-last
/// (strides `[H·W·C, 1, W·C, C]`), as PyTorch's `x.contiguous(memory_format=torch.channels_last)`.
pub fn channels_last(x: &Tensor) -> Tensor {
    x.permute([0, 2, 3, 1]).contiguous().permute([0, 3, 1, 2])
}

/// `images` in `format` (a shallow copy when it already is).
///
/// # Shapes
/// `images`: `[N, C, H, W]` → the same
pub fn lay_out(images: &Tensor, format: MemoryFormat) -> Tensor {
    match format {
        MemoryFormat::Contiguous => images.contiguous(),
        MemoryFormat::ChannelsLast => channels_last(images),
    }
}

/// Reorder each convolution's weight into `format`, in place (same values, same variables, so the
/// var store and a checkpoint see no change). Build the optimiser after this, so that its moments
/// take the same layout.
pub fn set_conv_format<'a>(
    convs: impl IntoIterator<Item = &'a mut nn::Conv2D>,
    format: MemoryFormat,
) {
    let _g = tch::no_grad_guard();
    for conv in convs {
        let reordered = lay_out(&conv.ws, format);
        conv.ws.set_data(&reordered);
    }
}

/// `named` with every tensor contiguous, for writing (safetensors holds row-major bytes and refuses
/// any other layout; a contiguous tensor is not copied).
pub fn contiguous_named(
    named: impl IntoIterator<Item = (String, Tensor)>,
) -> Vec<(String, Tensor)> {
    named
        .into_iter()
        .map(|(n, t)| (n, t.contiguous()))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::{Device, Kind};

    #[test]
    fn channels_last_keeps_shape_and_values_and_has_nhwc_strides() {
        let x = Tensor::arange(2 * 3 * 4 * 5, (Kind::Float, Device::Cpu)).view([2, 3, 4, 5]);
        let y = lay_out(&x, MemoryFormat::ChannelsLast);
        assert_eq!(y.size(), vec![2, 3, 4, 5]);
        assert_eq!(y.stride(), vec![60, 1, 15, 3]);
        assert!(y.equal(&x));
        let back = lay_out(&y, MemoryFormat::Contiguous);
        assert_eq!(back.stride(), vec![60, 20, 5, 1]);
        assert!(back.equal(&x));
    }

    #[test]
    fn conv_weights_are_reordered_in_place_and_written_row_major() {
        let vs = nn::VarStore::new(Device::Cpu);
        let mut conv = nn::conv2d(vs.root() / "c", 3, 4, 3, Default::default());
        let before = conv.ws.copy();
        set_conv_format([&mut conv], MemoryFormat::ChannelsLast);
        // The var store's variable is the layer's: reordered, same values.
        let v = &vs.variables()["c.weight"];
        assert_eq!(v.stride(), vec![27, 1, 9, 3]);
        assert!(v.equal(&before));
        let named = contiguous_named(vs.variables());
        assert!(named.iter().all(|(_, t)| t.is_contiguous()));
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("w.safetensors");
        Tensor::write_safetensors(&named, &path).unwrap();
        let read: std::collections::HashMap<String, Tensor> = Tensor::read_safetensors(&path)
            .unwrap()
            .into_iter()
            .collect();
        assert!(read["c.weight"].equal(&before));
    }
}
