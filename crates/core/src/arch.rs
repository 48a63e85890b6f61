//! Which network a model is, without its settings: what an experiment file's `model.arch` names
//! and what a result row's `arch` says, ResNet-18's normalisation, and the memory format its
//! convolutions compute in. The layers themselves live with the vision engine.

crate::closed_set! {
    /// Which architecture, without its settings.
    pub enum ArchKind: "architecture" {
        /// The CNN+FC pipeline of Experiments 1–3 (`pipeline`).
        Pipeline => "pipeline",
        /// CIFAR-ResNet-18 of Experiment 4 (`resnet18`).
        Resnet18 => "resnet18",
        /// Experiment 6's downstream module, trained on an upstream module's outputs (`downstream`).
        Downstream => "downstream",
        /// Experiment 8's small vision transformer (`vit`).
        Vit => "vit",
        /// Experiment 8's modular downstream module: a transformer's later blocks and head,
        /// trained on an upstream transformer's residual stream (`vit_downstream`).
        VitDownstream => "vit_downstream",
    }
}

crate::closed_set! {
    /// Normalisation inside a network's blocks: ResNet-18's BatchNorm, a transformer's pre-LN,
    /// or none.
    pub enum Norm: "normalisation" {
        /// BatchNorm after every convolution (ResNet-18).
        Bn => "bn",
        /// No normalisation; convolutions have biases.
        None => "none",
        /// A LayerNorm before attention, before the MLP and before the head (the transformer).
        PreLn => "pre_ln",
    }
}

crate::closed_set! {
    /// How a network's convolutions lay out their activations in memory. The same function either
    /// way, computed by other kernels, so the last bits of every result differ: part of a model's
    /// key (a model trained one way is never reused for the other), and absent from the key of a
    /// `contiguous` model, the format every model before it used.
    #[derive(Default)]
    pub enum MemoryFormat: "memory format" {
        /// PyTorch's default `[N, C, H, W]` layout (`contiguous`).
        #[default]
        Contiguous => "contiguous",
        /// Channels innermost, `[N, H, W, C]` in memory (`channels_last`): PyTorch's
        /// `torch.channels_last`, which lets oneDNN skip reordering every activation around
        /// each convolution.
        ChannelsLast => "channels_last",
    }
}

impl MemoryFormat {
    /// Whether it is the default (a serialised config leaves it out then).
    pub fn is_contiguous(&self) -> bool {
        *self == MemoryFormat::Contiguous
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_are_the_serde_names() {
        // Result files and experiment files spell them by serde; tables by `name()`: one spelling.
        for a in ArchKind::ALL {
            assert_eq!(
                serde_json::to_string(&a).unwrap(),
                format!("\"{}\"", a.name())
            );
        }
        for n in Norm::ALL {
            assert_eq!(
                serde_json::to_string(&n).unwrap(),
                format!("\"{}\"", n.name())
            );
        }
        for m in MemoryFormat::ALL {
            assert_eq!(
                serde_json::to_string(&m).unwrap(),
                format!("\"{}\"", m.name())
            );
            assert_eq!(m.name().parse::<MemoryFormat>().unwrap(), m);
        }
        assert_eq!(
            "nhwc".parse::<MemoryFormat>().unwrap_err().to_string(),
            "unknown memory format 'nhwc' (expected one of: contiguous, channels_last)"
        );
        assert!(MemoryFormat::default().is_contiguous());
    }
}
