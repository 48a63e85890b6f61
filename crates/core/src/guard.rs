//! What stands at a boundary, by name: the one vocabulary of the paper's idea and its controls.
//! Three closed sets use these names — the conditions a model is trained with
//! ([`ConditionKind`](crate::ConditionKind)), what stands at Experiment 6's seam
//! ([`SeamCondition`](crate::SeamCondition)) and `ecnp seam eval`'s guards
//! ([`GuardKind`](crate::seam::GuardKind)) — and each takes a shared name from here, so that a
//! guard is spelt once and a row called `rmsnorm` means the same operator whichever set wrote it.
//! What each set adds is its own (a trained baseline, a seam trained with BatchNorm, a guard
//! switched off); the tensor operator behind every name is `ecnp_vision::ops::Guard`.

crate::closed_set! {
    /// An operator at a boundary, by name.
    pub enum GuardName: "guard" {
        /// The paper's conservation: `B(x, E0)` where the signal enters, `C` after what perturbs
        /// it (a training-free seam is `B` alone, E0 calibrated).
        Conservation => "conservation",
        /// Per-sample RMS normalisation without a gain.
        Rmsnorm => "rmsnorm",
        /// Per-sample layer normalisation without affine parameters.
        Layernorm => "layernorm",
        /// Every sample rescaled to one fixed energy `E0`.
        L2fixed => "l2fixed",
    }
}

/// `conservation`.
pub const CONSERVATION: &str = GuardName::Conservation.name();
/// `rmsnorm`.
pub const RMSNORM: &str = GuardName::Rmsnorm.name();
/// `layernorm`.
pub const LAYERNORM: &str = GuardName::Layernorm.name();
/// `l2fixed`.
pub const L2FIXED: &str = GuardName::L2fixed.name();

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ConditionKind;
    use crate::SeamCondition;
    use crate::seam::GuardKind;

    /// Each set that has a guard of a name has the same name for it: a row's `condition` reads
    /// as one operator whichever set wrote it.
    #[test]
    fn every_set_spells_a_shared_guard_one_way() {
        for g in GuardName::ALL {
            let in_conditions = ConditionKind::from_name(g.name());
            let in_seams = SeamCondition::from_name(g.name());
            assert!(in_conditions.is_some(), "{g} is a trained condition");
            assert!(in_seams.is_some(), "{g} is an Exp 6 seam condition");
        }
        // `ecnp seam eval` sweeps the training-free ones (l2fixed needs a norm nobody calibrates).
        for g in GuardKind::ALL {
            let shared = GuardName::from_name(g.name());
            assert_eq!(shared.is_none(), g == GuardKind::Off, "{g}");
        }
        assert_eq!(
            "bn".parse::<GuardName>().unwrap_err().to_string(),
            "unknown guard 'bn' (expected one of: conservation, rmsnorm, layernorm, l2fixed)"
        );
    }
}
