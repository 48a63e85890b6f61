//! Which network a model is, without its settings: what an experiment file's `model.arch` names
//! and what a result row's `arch` says, and ResNet-18's normalisation. The layers themselves live
//! with the vision engine.

use serde::{Deserialize, Serialize};

crate::closed_set! {
    /// Which architecture, without its settings.
    #[derive(Serialize, Deserialize)]
    #[serde(rename_all = "snake_case")]
    pub enum ArchKind {
        /// The CNN+FC pipeline of Experiments 1–3 (`pipeline`).
        Pipeline => "pipeline",
        /// CIFAR-ResNet-18 of Experiment 4 (`resnet18`).
        Resnet18 => "resnet18",
        /// Experiment 6's downstream module, trained on an upstream module's outputs (`downstream`).
        Downstream => "downstream",
    }
}

crate::closed_set! {
    /// Normalisation inside ResNet-18's blocks.
    #[derive(Serialize, Deserialize)]
    #[serde(rename_all = "snake_case")]
    pub enum Norm {
        /// BatchNorm after every convolution.
        Bn => "bn",
        /// No normalisation; convolutions have biases.
        None => "none",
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
