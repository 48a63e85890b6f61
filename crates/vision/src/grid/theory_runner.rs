//! The theory measured on a run's trained models (`results/theory.json`): Theorem 2.1's attenuation
//! on the conservation pipelines and Eq. 1's bound on the baselines.

use ecnp_core::results::{AttenuationRow, CompoundingRow, TheoryResult};

use crate::checkpoint::{self, write_atomic};
use crate::data::prepared::Which;
use crate::error::VisionError;
use crate::eval;
use crate::experiment::{ModelJob, Resolved};
use crate::model::{Arch, Condition};
use crate::run::Context;
use crate::theory;
use tch::Tensor;

/// The noise levels the theory is measured at.
pub const THEORY_SIGMAS: [f64; 5] = [0.1, 0.2, 0.5, 1.0, 2.0];

/// Measure the theory (`crate::theory`) on the trained pipeline models of `sources`: Theorem 2.1 on
/// every conservation model, Eq. 1 on every baseline. Trains nothing: models of a source not yet
/// trained under `ctx.out` are left out, and the log says which experiment to run to include them.
/// Writes `results/theory.json`.
pub fn run_theory(
    ctx: &mut Context<'_>,
    sources: &[Resolved],
) -> Result<TheoryResult, VisionError> {
    let first = sources.first().ok_or_else(|| VisionError::ExperimentFile {
        origin: "experiment theory".into(),
        why: "needs at least one source experiment".into(),
    })?;
    let (tx, ty) = ctx.images(Which::Test, first.head.test_per_class);
    let mut seen = std::collections::BTreeSet::new();
    let (mut attenuation, mut compounding) = (vec![], vec![]);
    let mut changes = vec![];
    for r in sources {
        let mut missing = vec![];
        for c in &r.head.changes {
            if !changes.contains(c) {
                changes.push(c.clone());
            }
        }
        for job in &r.models {
            let key = job.config.key();
            let cond = job.config.condition;
            // Theorem 2.1 on conservation pipelines, Eq. 1 (with the blocks' gains) on baselines.
            let eq1 = match (job.config.arch, cond) {
                (Arch::Pipeline(_), Condition::Conservation { .. }) => false,
                (Arch::Pipeline(_), Condition::Baseline) => true,
                _ => continue,
            };
            if !seen.insert(key.clone()) {
                continue;
            }
            if !checkpoint::exists(&ctx.out, &key) {
                missing.push(key);
                continue;
            }
            let kind = if eq1 { "compounding" } else { "attenuation" };
            measure_model(
                ctx,
                job,
                eq1,
                (&tx, &ty),
                &mut attenuation,
                &mut compounding,
            )?;
            ctx.say(&format!(
                "theory: {kind} measured on model {key} ({}, {})",
                job.config.arch.describe(),
                cond.name()
            ));
        }
        if !missing.is_empty() {
            ctx.say(&format!(
                "theory: {} model(s) of {} not trained under {} yet, left out (run `ecnp reproduce {}` to include them)",
                missing.len(),
                r.spec.name,
                ctx.out.root().display(),
                r.spec.name
            ));
        }
    }
    let result = TheoryResult {
        experiment: "theory".into(),
        schema: ecnp_core::results::SCHEMA,
        preset: first.head.preset.name().into(),
        init: first.spec.train.init.name().into(),
        preset_changes: changes,
        test_images: tx.size()[0] as usize,
        attenuation,
        compounding,
    };
    let json = serde_json::to_vec_pretty(&result).expect("theory serialises");
    write_atomic(&ctx.out.result_json("theory"), &json)?;
    Ok(result)
}

/// Theorem 2.1 (attenuation) or, with `eq1`, Eq. 1 (compounding, with the blocks' gains) on the
/// trained model `job`, at every σ of [`THEORY_SIGMAS`] on the `test` images: its rows join
/// `attenuation` or `compounding`.
fn measure_model(
    ctx: &Context<'_>,
    job: &ModelJob,
    eq1: bool,
    test: (&Tensor, &Tensor),
    attenuation: &mut Vec<AttenuationRow>,
    compounding: &mut Vec<CompoundingRow>,
) -> Result<(), VisionError> {
    let key = job.config.key();
    let cond = job.config.condition;
    let (_meta, _vs, net) = checkpoint::load(&ctx.out, &key, ctx.device)?;
    let front = eval::front(net.as_ref(), &cond, test.0, test.1, 1000);
    // The spectral gains depend on the weights only: once per model, not once per σ.
    let gains = eq1.then(|| net.block_gains().expect("a plain pipeline has block gains"));
    let kind = if eq1 { "compounding" } else { "attenuation" };
    for sigma in THEORY_SIGMAS {
        let seed = theory::seed(job.config.seed, &key, kind, sigma);
        match &gains {
            Some(gains) => {
                let row = CompoundingRow {
                    model_key: key.clone(),
                    condition: cond.name().into(),
                    depth: job.depth.unwrap_or(0),
                    seed: job.config.seed,
                    ..Default::default()
                };
                compounding.extend(theory::compounding(
                    net.as_ref(),
                    &cond,
                    &front,
                    sigma,
                    seed,
                    gains,
                    &row,
                )?);
            }
            None => {
                let row = AttenuationRow {
                    model_key: key.clone(),
                    condition: cond.name().into(),
                    e0: cond.e0().unwrap_or(0.0),
                    seed: job.config.seed,
                    ..Default::default()
                };
                attenuation.push(theory::attenuation(
                    net.as_ref(),
                    &cond,
                    &front,
                    sigma,
                    seed,
                    row,
                )?);
            }
        }
    }
    Ok(())
}
