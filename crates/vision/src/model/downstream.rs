//! Experiment 6's downstream module D: the pipeline's processing blocks and head, trained on its own
//! behind the frozen output of a separately trained upstream module (module A with a head of its
//! own). Its input is the seam signal, `[N, d]`, not an image.
//!
//! * **Seam BatchNorm** (only with `seam_batchnorm`): a BatchNorm1d at D's input, trained with D, whose
//!   running statistics are those of the upstream module's original outputs: the normaliser that
//!   needs statistics spanning the seam, which the paper's §5.4 says a composed system lacks.
//! * **Tail**: `blocks` processing blocks `f_k(x) = ReLU(BN(W_k x + b_k))` and the head, under the
//!   condition's hooks exactly as in a pipeline ([`crate::model::pipeline`]), so D behind
//!   conservation is trained behind `B(x, E0)` with `C` after each block.

use serde::{Deserialize, Serialize};
use tch::Tensor;
use tch::nn::{self, ModuleT};

use crate::error::VisionError;
use crate::model::condition::Condition;
use crate::model::init::{self, InitScheme};
use crate::model::pipeline::Tail;
use crate::model::{BoundaryNet, Inject, TailOutput};

/// Architecture settings of a downstream module.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct DownstreamConfig {
    /// Processing blocks (a composed depth-K pipeline has K − 1).
    pub blocks: usize,
    /// Width of the seam and of every block, d.
    pub d: i64,
    /// A BatchNorm at D's input (its running statistics from the upstream module's outputs).
    pub seam_batchnorm: bool,
}

impl DownstreamConfig {
    /// Build its parameters under `vs`, initialised by `scheme`.
    pub fn init(&self, vs: &nn::Path, scheme: InitScheme) -> Downstream {
        let seam_bn = self
            .seam_batchnorm
            .then(|| init::batch_norm1d(vs / "seam_bn", self.d, scheme));
        Downstream {
            config: *self,
            seam_bn,
            tail: Tail::init(vs, self.blocks, self.d, None, scheme),
        }
    }
}

/// A downstream module's layers.
#[derive(Debug)]
pub struct Downstream {
    /// The architecture it was built from.
    pub config: DownstreamConfig,
    seam_bn: Option<nn::BatchNorm>,
    tail: Tail,
}

impl BoundaryNet for Downstream {
    /// The seam (boundary 0) and one boundary after each block.
    fn boundaries(&self) -> usize {
        self.tail.boundaries()
    }

    /// The seam signal as D receives it: through the seam BatchNorm where D has one, else as is.
    ///
    /// # Shapes
    /// `seam`: `[N, d]` → `[N, d]`
    fn features(&self, seam: &Tensor, _condition: &Condition, train: bool) -> Tensor {
        match &self.seam_bn {
            Some(bn) => bn.forward_t(seam, train),
            None => seam.shallow_clone(),
        }
    }

    /// The blocks and head under `condition` (its entry hook first).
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

    fn block_gains(&self) -> Option<Vec<f64>> {
        self.tail.block_gains()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::{Device, Kind};

    #[test]
    fn a_downstream_module_is_a_pipeline_tail_on_the_seam_signal() {
        let _rng = crate::model::init::seed_global_generator(3);
        let vs = nn::VarStore::new(Device::Cpu);
        let d = DownstreamConfig {
            blocks: 1,
            d: 16,
            seam_batchnorm: false,
        }
        .init(&vs.root(), InitScheme::Pytorch);
        // The variables a depth-2 pipeline's tail has, under the same names.
        let mut names: Vec<String> = vs.variables().into_keys().collect();
        names.sort();
        assert_eq!(
            names,
            [
                "block1.bn.bias",
                "block1.bn.running_mean",
                "block1.bn.running_var",
                "block1.bn.weight",
                "block1.linear.bias",
                "block1.linear.weight",
                "head.bias",
                "head.weight"
            ]
        );
        let x = Tensor::randn([8, 16], (Kind::Float, Device::Cpu)).abs() * 3.0;
        let out = d
            .forward(&x, &Condition::Conservation { e0: 16.0 }, false)
            .unwrap();
        assert_eq!(out.logits.size(), [8, 10]);
        assert_eq!(out.boundaries.len(), 2);
        // Behind conservation the seam crosses at energy E0 whatever the upstream scale.
        let scaled = d
            .forward(&(&x * 4.0), &Condition::Conservation { e0: 16.0 }, false)
            .unwrap();
        assert!(scaled.logits.allclose(&out.logits, 1e-5, 1e-5, false));
        let base = d.forward(&(&x * 4.0), &Condition::Baseline, false).unwrap();
        assert!(!base.logits.allclose(
            &d.forward(&x, &Condition::Baseline, false).unwrap().logits,
            1e-3,
            1e-3,
            false
        ));
    }

    #[test]
    fn the_seam_batchnorm_normalises_with_its_running_statistics() {
        let vs = nn::VarStore::new(Device::Cpu);
        let d = DownstreamConfig {
            blocks: 1,
            d: 4,
            seam_batchnorm: true,
        }
        .init(&vs.root(), InitScheme::Pytorch);
        assert_eq!(vs.variables().len(), 8 + 4);
        let x = Tensor::from_slice(&[1.0f32, 2.0, 3.0, 4.0, 3.0, 6.0, 9.0, 12.0]).view([2, 4]);
        // Training mode: the batch's statistics, and the running ones move by momentum 0.1.
        let y = d.features(&x, &Condition::Baseline, true);
        assert!(
            y.mean_dim([0i64].as_slice(), false, Kind::Float)
                .abs()
                .max()
                .double_value(&[])
                < 1e-6
        );
        let running_mean = &vs.variables()["seam_bn.running_mean"];
        let want = Tensor::from_slice(&[0.2f32, 0.4, 0.6, 0.8]);
        assert!(
            running_mean.allclose(&want, 1e-6, 1e-6, false),
            "{running_mean}"
        );
        // Evaluation mode: the running statistics, whatever the batch.
        let e = d.features(&x, &Condition::Baseline, false);
        let var = vs.variables()["seam_bn.running_var"].shallow_clone();
        let want = (&x - vs.variables()["seam_bn.running_mean"].shallow_clone())
            / (var + init::BN_EPS).sqrt();
        assert!(e.allclose(&want, 1e-5, 1e-5, false));
    }
}
