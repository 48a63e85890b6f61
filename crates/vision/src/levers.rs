//! Levers: other ways of computing the same training step, each of which `ecnp bench --levers`
//! measures alone against the step that training runs.
//!
//! A lever either leaves the numbers bit-identical on the same machine (then it may become the
//! default without a new key) or it does not (then adopting it is a keyed setting with its own
//! PyTorch parity test, never a silent change of existing models). The bench says which, by
//! comparing every variable of the two models after the same steps.
//!
//! Every field's `false` is what training runs ([`Levers::NONE`]): no lever has yet been measured
//! both faster and bit-identical (`docs/timings.md`, "Levers of the training step"). Channels-last, faster but not
//! bit-identical, became the keyed setting [`MemoryFormat`](crate::model::MemoryFormat).

/// Which levers are pulled.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Levers {
    /// The pipeline's module A applies its three ReLUs in place, over BatchNorm's output, instead
    /// of allocating a fourth activation of each size (BatchNorm's backward reads its input, not
    /// its output, so autograd allows it; ReLU's backward reads the result either way).
    pub inplace_relu: bool,
    /// Module A's convolutions run in channels-last memory format (its weights and the images
    /// reordered once), which lets oneDNN skip the reorder of every activation it otherwise does
    /// around each convolution. Other kernels: the last bits may differ. Off, the pipeline
    /// computes in its config's [`MemoryFormat`](crate::model::MemoryFormat).
    pub channels_last: bool,
    /// Adam's denominator `√v / √(1 − β₂ᵗ) + ε` computed in one buffer, in place, instead of three
    /// temporaries (the same kernels in the same order).
    pub adam_in_place: bool,
}

impl Levers {
    /// The step training runs.
    pub const NONE: Levers = Levers {
        inplace_relu: false,
        channels_last: false,
        adam_in_place: false,
    };

    /// Each lever alone, by the name the bench prints.
    pub const EACH: [(&'static str, Levers); 3] = [
        (
            "inplace-relu",
            Levers {
                inplace_relu: true,
                ..Levers::NONE
            },
        ),
        (
            "channels-last",
            Levers {
                channels_last: true,
                ..Levers::NONE
            },
        ),
        (
            "adam-in-place",
            Levers {
                adam_in_place: true,
                ..Levers::NONE
            },
        ),
    ];
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_lever_is_one_field_away_from_none() {
        for (name, l) in Levers::EACH {
            let pulled = [l.inplace_relu, l.channels_last, l.adam_in_place]
                .iter()
                .filter(|b| **b)
                .count();
            assert_eq!(pulled, 1, "{name}");
        }
        assert_eq!(Levers::default(), Levers::NONE);
    }
}
