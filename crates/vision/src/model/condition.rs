//! The experimental conditions: how activations are treated at a module boundary.
//!
//! Every condition is described by three hooks, applied by the pipeline's forward pass:
//! * `entry` — once, on module A's output (conservation: `B(x, E0)`);
//! * `after_block` — on each processing block's raw output `y`, given its input `x_prev`
//!   (conservation: `C(x_prev, y)`);
//! * `after_noise` — after a noise injection, given the pre-noise activation (conservation: `B` back to
//!   the pre-noise energy, i.e. `C(x_clean, x_noisy)`).
//!
//! The paper's three conditions are `baseline`, `penalty` and `conservation`; `rmsnorm`, `layernorm`
//! and `l2fixed` are the controls the paper lacks (same hooks, other normalisers).

use ecnp_core::ConditionKind;
use serde::{Deserialize, Serialize};
use tch::Tensor;

use crate::ops::Guard;

/// How the penalty's per-sample energies are reduced over a minibatch (core's closed set).
pub use ecnp_core::condition::PenaltyReduction;

/// A training/evaluation condition.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "name", rename_all = "snake_case")]
pub enum Condition {
    /// Unconstrained forward pass.
    Baseline,
    /// Unconstrained forward pass; training adds `λ·Σ_k E(x_k)` over every boundary, reduced over
    /// the batch by `reduction`.
    Penalty {
        /// The penalty weight λ.
        lambda: f64,
        /// Batch mean or batch sum of the per-sample energies.
        #[serde(default)]
        reduction: PenaltyReduction,
    },
    /// Algorithm 1: `B(x, E0)` after module A, `C(x_prev, f_k(x))` after every block, `B` back to the
    /// pre-noise energy after every injection.
    Conservation {
        /// The energy budget `E0`.
        e0: f64,
    },
    /// Experiment 8: Algorithm 1 per token — `B` per token at density `E0` at the entry, `C` per
    /// token after every block and every injection ([`crate::ops::budget_token`],
    /// [`crate::ops::conserve_token`]).
    ConservationToken {
        /// The density budget per slot of a token.
        e0: f64,
    },
    /// §5.2's Conservation V2: conservation as Algorithm 1, on a pipeline whose blocks carry a
    /// learned gate (`gate_hidden`), which redistributes each block's energy non-uniformly before
    /// `C` restores the total.
    ConservationV2 {
        /// The energy budget `E0`.
        e0: f64,
    },
    /// §5.2's BiggerBaseline: the gated pipeline of V2 (same parameters) without any operator.
    BiggerBaseline,
    /// Control: `x / RMS(x)` (no gain) at entry, after every block and after noise.
    Rmsnorm,
    /// Control: per-sample layer normalisation without affine parameters at the same places.
    Layernorm,
    /// Control: rescale to radius `sqrt(E0)` (energy `E0`) at the same places.
    L2fixed {
        /// The fixed energy `E0`.
        e0: f64,
    },
    /// Control as practitioners use it: [`Condition::Rmsnorm`]'s signal at every boundary, read by
    /// the next layer through a learnable per-feature gain (`nn.RMSNorm(d)`).
    RmsnormAffine,
    /// Control as practitioners use it: [`Condition::Layernorm`]'s signal at every boundary, read by
    /// the next layer through a learnable weight and bias (`nn.LayerNorm(d)`).
    LayernormAffine,
}

/// The learnable affine a boundary's normaliser carries (`PipelineConfig::boundary_affine`).
///
/// Where it acts: the noise lands on the normalised signal, as it does for the gain-less
/// controls, and the affine is applied where the next layer reads the signal. Clean, that is
/// exactly PyTorch's `nn.RMSNorm(d)` / `nn.LayerNorm(d)` at the boundary; under noise it is that
/// module applied to the noisy normalised signal, so the gain-less and affine forms face the same
/// noise on the same tensor (like for like). A linear layer follows every boundary, so the affine
/// adds no function the gain-less form lacks (it folds into that layer's weights): what it changes
/// is the optimisation.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum BoundaryAffine {
    /// No parameters at the boundary (the paper's conditions and the gain-less controls).
    #[default]
    None,
    /// A per-feature gain `γ ⊙ s` (RMSNorm's), initialised to 1.
    Gain,
    /// A per-feature weight and bias `γ ⊙ s + β` (LayerNorm's), initialised to 1 and 0.
    GainBias,
}

impl BoundaryAffine {
    /// Whether it is [`BoundaryAffine::None`] (what serialisation skips, so keys do not move).
    pub fn is_none(&self) -> bool {
        *self == BoundaryAffine::None
    }
}

impl Condition {
    /// The condition without its settings.
    pub fn kind(&self) -> ConditionKind {
        match self {
            Condition::Baseline => ConditionKind::Baseline,
            Condition::Penalty { .. } => ConditionKind::Penalty,
            Condition::Conservation { .. } => ConditionKind::Conservation,
            Condition::ConservationV2 { .. } => ConditionKind::ConservationV2,
            Condition::BiggerBaseline => ConditionKind::BiggerBaseline,
            Condition::Rmsnorm => ConditionKind::Rmsnorm,
            Condition::Layernorm => ConditionKind::Layernorm,
            Condition::L2fixed { .. } => ConditionKind::L2fixed,
            Condition::RmsnormAffine => ConditionKind::RmsnormAffine,
            Condition::LayernormAffine => ConditionKind::LayernormAffine,
            Condition::ConservationToken { .. } => ConditionKind::ConservationToken,
        }
    }

    /// The short name used in configs, tables and file names.
    pub fn name(&self) -> &'static str {
        self.kind().name()
    }

    /// What a result row says of it: its kind, and the penalty's reduction (a row keeps the
    /// batch-sum penalty apart from the batch-mean one that the paper's rows and every default use).
    pub fn row_condition(&self) -> ecnp_core::results::RowCondition {
        let reduction = self
            .penalty()
            .map_or_else(PenaltyReduction::default, |(_, r)| r);
        ecnp_core::results::RowCondition::trained(self.kind(), reduction)
    }

    /// The paper's label.
    pub fn label(&self) -> &'static str {
        self.kind().label()
    }

    /// The condition `kind` with the run's `E0` and `λ` (each used only where the kind has it; the
    /// penalty is reduced by the batch mean until [`Condition::with_penalty_reduction`] says otherwise).
    pub fn new(kind: ConditionKind, e0: f64, lambda: f64) -> Condition {
        match kind {
            ConditionKind::Baseline => Condition::Baseline,
            ConditionKind::Penalty => Condition::Penalty {
                lambda,
                reduction: PenaltyReduction::default(),
            },
            ConditionKind::Conservation => Condition::Conservation { e0 },
            ConditionKind::ConservationV2 => Condition::ConservationV2 { e0 },
            ConditionKind::BiggerBaseline => Condition::BiggerBaseline,
            ConditionKind::Rmsnorm => Condition::Rmsnorm,
            ConditionKind::Layernorm => Condition::Layernorm,
            ConditionKind::L2fixed => Condition::L2fixed { e0 },
            ConditionKind::RmsnormAffine => Condition::RmsnormAffine,
            ConditionKind::LayernormAffine => Condition::LayernormAffine,
            ConditionKind::ConservationToken => Condition::ConservationToken { e0 },
        }
    }

    /// The penalty weight and its batch reduction, if this condition trains with one.
    pub fn penalty(&self) -> Option<(f64, PenaltyReduction)> {
        match self {
            Condition::Penalty { lambda, reduction } => Some((*lambda, *reduction)),
            _ => None,
        }
    }

    /// This condition with the penalty reduced by `reduction` (other conditions unchanged).
    pub fn with_penalty_reduction(self, reduction: PenaltyReduction) -> Condition {
        match self {
            Condition::Penalty { lambda, .. } => Condition::Penalty { lambda, reduction },
            other => other,
        }
    }

    /// The energy budget E0, if this condition has one.
    pub fn e0(&self) -> Option<f64> {
        match self {
            Condition::Conservation { e0 }
            | Condition::ConservationV2 { e0 }
            | Condition::L2fixed { e0 }
            | Condition::ConservationToken { e0 } => Some(*e0),
            _ => None,
        }
    }

    /// Whether this condition runs on the gated pipeline (§5.2's V2 and BiggerBaseline).
    pub fn gated(&self) -> bool {
        matches!(
            self,
            Condition::ConservationV2 { .. } | Condition::BiggerBaseline
        )
    }

    /// The learnable affine its pipeline carries at every boundary.
    pub fn boundary_affine(&self) -> BoundaryAffine {
        match self {
            Condition::RmsnormAffine => BoundaryAffine::Gain,
            Condition::LayernormAffine => BoundaryAffine::GainBias,
            _ => BoundaryAffine::None,
        }
    }

    /// Applied once to module A's output.
    pub fn entry(&self, x: &Tensor) -> Tensor {
        self.entry_guard().apply(x, x)
    }

    /// Applied to a block's raw output `y` given the block's input `x_prev`.
    pub fn after_block(&self, x_prev: &Tensor, y: &Tensor) -> Tensor {
        self.restore_guard().apply(x_prev, y)
    }

    /// Applied after a noise injection, given the activation before the noise: the same operator
    /// as after a block (conservation restores the energy the clean activation had).
    pub fn after_noise(&self, clean: &Tensor, noisy: &Tensor) -> Tensor {
        self.restore_guard().apply(clean, noisy)
    }

    /// What stands at module A's output: the budget under the budgeted conditions.
    fn entry_guard(&self) -> Guard {
        match self {
            Condition::Baseline | Condition::Penalty { .. } | Condition::BiggerBaseline => {
                Guard::Identity
            }
            Condition::Conservation { e0 }
            | Condition::ConservationV2 { e0 }
            | Condition::L2fixed { e0 } => Guard::Budget(*e0),
            Condition::Rmsnorm | Condition::RmsnormAffine => Guard::Rmsnorm,
            Condition::Layernorm | Condition::LayernormAffine => Guard::Layernorm,
            Condition::ConservationToken { e0 } => Guard::BudgetToken(*e0),
        }
    }

    /// What stands after a block and after a noise injection: the activation brought back to
    /// what the condition keeps of the reference.
    fn restore_guard(&self) -> Guard {
        match self {
            Condition::Conservation { .. } | Condition::ConservationV2 { .. } => Guard::Conserve,
            Condition::ConservationToken { .. } => Guard::ConserveToken,
            other => other.entry_guard(),
        }
    }
}

/// The density forms (§2.6), for architectures whose boundaries change dimension (ResNet-18):
/// conservation's `E0` is read as the per-slot density ρ0 (the paper's `E0 = d` is ρ0 = 1).
impl Condition {
    /// Once, on the front's first activation: `B_ρ(x, ρ0)` under conservation.
    pub fn density_entry(&self, x: &Tensor) -> Tensor {
        self.density_entry_guard().apply(x, x)
    }

    /// After a stage: `C_ρ(x_in, y)` under conservation.
    pub fn density_after_block(&self, x_in: &Tensor, y: &Tensor) -> Tensor {
        self.density_restore_guard().apply(x_in, y)
    }

    /// After a noise injection: `B_ρ` back to the pre-noise density under conservation.
    pub fn density_after_noise(&self, clean: &Tensor, noisy: &Tensor) -> Tensor {
        self.density_restore_guard().apply(clean, noisy)
    }

    fn density_entry_guard(&self) -> Guard {
        match self {
            Condition::Conservation { e0 } | Condition::L2fixed { e0 } => Guard::BudgetDensity(*e0),
            _ => self.entry_guard(),
        }
    }

    fn density_restore_guard(&self) -> Guard {
        match self {
            Condition::Conservation { .. } => Guard::ConserveDensity,
            Condition::L2fixed { e0 } => Guard::BudgetDensity(*e0),
            _ => self.restore_guard(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ops::{energy, to_vec_f32};
    use tch::{Device, Kind};

    #[test]
    fn only_budgeted_conditions_have_an_e0() {
        assert_eq!(Condition::Conservation { e0: 8.0 }.e0(), Some(8.0));
        assert_eq!(Condition::L2fixed { e0: 512.0 }.e0(), Some(512.0));
        for c in [
            Condition::Baseline,
            Condition::Penalty {
                lambda: 1e-3,
                reduction: PenaltyReduction::BatchSum,
            },
            Condition::Rmsnorm,
            Condition::Layernorm,
        ] {
            assert_eq!(c.e0(), None, "{c:?}");
        }
    }

    #[test]
    fn conservation_equals_l2fixed_when_b_fixes_e0_at_entry() {
        // With B(x, E0) at entry, every C(x_prev, y) has E(x_prev) = E0, so it is B(y, E0): the
        // paper's conservation and the l2fixed control compute the same function, noise included.
        use crate::model::{Arch, PipelineConfig};
        let _rng = crate::model::init::seed_global_generator(3);
        let vs = tch::nn::VarStore::new(Device::Cpu);
        let net = Arch::Pipeline(PipelineConfig::plain(4, 16))
            .init(&vs.root(), crate::model::InitScheme::Pytorch);
        let x = Tensor::randn([6, 3, 32, 32], (Kind::Float, Device::Cpu));
        let (c, l) = (
            Condition::Conservation { e0: 16.0 },
            Condition::L2fixed { e0: 16.0 },
        );
        let noise = Tensor::randn([6, 16], (Kind::Float, Device::Cpu)) * 0.5;
        let run = |cond: &Condition| {
            let f = net.features(&x, cond, false);
            let out = net
                .tail(&f, cond, false, &mut |_, a| Ok(Some(a + &noise)))
                .unwrap();
            to_vec_f32(&out.logits)
        };
        for (a, b) in run(&c).iter().zip(run(&l)) {
            assert!((a - b).abs() < 1e-4, "{a} vs {b}");
        }
    }

    #[test]
    fn hooks_do_what_they_say() {
        let _rng = crate::model::init::seed_global_generator(0);
        let x = Tensor::randn([4, 16], (Kind::Float, Device::Cpu)) * 3.0;
        let y = Tensor::randn([4, 16], (Kind::Float, Device::Cpu));
        let c = Condition::Conservation { e0: 64.0 };
        for e in to_vec_f32(&energy(&c.entry(&x))) {
            assert!((e - 64.0).abs() < 1e-3);
        }
        let (ex, ec) = (
            to_vec_f32(&energy(&x)),
            to_vec_f32(&energy(&c.after_block(&x, &y))),
        );
        for (a, b) in ex.iter().zip(&ec) {
            assert!((a - b).abs() / a < 1e-5);
        }
        assert!(Condition::Baseline.after_block(&x, &y).equal(&y));
        // RMSNorm: per-sample RMS 1, i.e. energy d = 16; LayerNorm: mean 0, var 1 per sample.
        for e in to_vec_f32(&energy(&Condition::Rmsnorm.entry(&y))) {
            assert!((e - 16.0).abs() < 1e-3);
        }
        let ln = Condition::Layernorm.entry(&y);
        for m in to_vec_f32(&ln.mean_dim([1i64].as_slice(), false, Kind::Float)) {
            assert!(m.abs() < 1e-5);
        }
        let p = Condition::new(ConditionKind::Penalty, 64.0, 1e-3);
        assert_eq!(
            p,
            Condition::Penalty {
                lambda: 1e-3,
                reduction: PenaltyReduction::BatchMean
            }
        );
        assert_eq!(
            p.with_penalty_reduction(PenaltyReduction::BatchSum)
                .penalty(),
            Some((1e-3, PenaltyReduction::BatchSum))
        );
        assert_eq!(
            Condition::Baseline.with_penalty_reduction(PenaltyReduction::BatchSum),
            Condition::Baseline
        );
        for kind in ConditionKind::ALL {
            let c = Condition::new(kind, 8.0, 1e-3);
            assert_eq!((c.kind(), c.e0().is_some()), (kind, kind.has_e0()), "{c:?}");
        }
    }
}
