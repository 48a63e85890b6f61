//! Which network a model is, without its settings: what an experiment file's `model.arch` names
//! and what a result row's `arch` says, and ResNet-18's normalisation. The layers themselves live
//! with the vision engine.

use serde::{Deserialize, Serialize};

/// Which architecture, without its settings.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ArchKind {
    /// The CNN+FC pipeline of Experiments 1–3 (`pipeline`).
    Pipeline,
    /// CIFAR-ResNet-18 of Experiment 4 (`resnet18`).
    Resnet18,
    /// Experiment 6's downstream module, trained on an upstream module's outputs (`downstream`).
    Downstream,
}

impl ArchKind {
    /// Every architecture, in the order of the experiments that use it.
    pub const ALL: [ArchKind; 3] = [ArchKind::Pipeline, ArchKind::Resnet18, ArchKind::Downstream];

    /// The name in files and result rows.
    pub fn name(self) -> &'static str {
        match self {
            ArchKind::Pipeline => "pipeline",
            ArchKind::Resnet18 => "resnet18",
            ArchKind::Downstream => "downstream",
        }
    }
}

/// Normalisation inside ResNet-18's blocks.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Norm {
    /// BatchNorm after every convolution.
    Bn,
    /// No normalisation; convolutions have biases.
    None,
}

impl Norm {
    /// Both, in the order tables list them.
    pub const ALL: [Norm; 2] = [Norm::Bn, Norm::None];

    /// The config name.
    pub fn name(self) -> &'static str {
        match self {
            Norm::Bn => "bn",
            Norm::None => "none",
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_are_the_serde_names() {
        // Result files and experiment files spell them by serde; tables by `name()`: one spelling.
        for a in ArchKind::ALL {
            assert_eq!(serde_json::to_string(&a).unwrap(), format!("\"{}\"", a.name()));
        }
        for n in Norm::ALL {
            assert_eq!(serde_json::to_string(&n).unwrap(), format!("\"{}\"", n.name()));
        }
    }
}
