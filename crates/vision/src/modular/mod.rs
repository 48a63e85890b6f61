//! Experiment 6: separately trained modules composed at inference, the regime the paper's §5.4 names
//! and never tests.
//!
//! Per seed:
//! 1. an upstream module **U** (the pipeline's module A with a linear head of its own: a depth-1
//!    pipeline) is trained on CIFAR-10, then frozen; its output, module A's `[N, d]` features, is the
//!    seam signal;
//! 2. **U′**, U fine-tuned for a few more epochs on augmented data from U's weights (a module update
//!    by its own team);
//! 3. a downstream module **D** (the blocks and head, [`crate::model::downstream`]) is trained on U's
//!    frozen clean outputs behind each seam condition ([`SeamCondition`]);
//! 4. U changes underneath D, which is not retrained ([`SeamCell`]): a gain on U's output, U′ in U's
//!    place, shifted input images (so U's BatchNorm statistics no longer fit), or Gaussian noise on
//!    U's output at raw σ or σ scaled by U's clean per-dimension RMS.
//!
//! The same engine runs Experiment 8's modular case: U a transformer of the first blocks with a
//! head of its own (`[upstream.vit]`), the seam its residual stream `[N, T, W]`, each D the next
//! blocks behind it ([`crate::model::vit::VitFront::Seam`]).
//!
//! Measured: the accuracy of D∘U after the change relative to D∘U before it (retained, %), with the
//! same seam guard in both. Every change acts on the seam signal before D, so all seam conditions
//! of a seed face the same perturbed signal (the noise draws too). The training-free seam is the
//! `none` D with `B(x, E0)` put in front of it at inference, E0 the mean energy of U's clean outputs
//! on the training images ([`crate::seam::Calibration`], kept as `evals/<U>.seam-calibration.json`).
//!
//! Models, evaluations and results live where the other experiments' do ([`crate::reproduce`]):
//! U, U′ and every D are ordinary trained models (D's training data is U's outputs, so its key
//! carries U's), every measured cell is in `evals/<D>.json`, and a run killed at any point goes on.
//!
//! One file per stage: [`spec`] (the file and its resolution), [`measure`] (one seed's signals
//! and rows); this module runs the seeds, resumably.

mod measure;
mod spec;

pub use measure::seam_signal;
pub use spec::*;

use crate::checkpoint;
use crate::data::Split;
use crate::data::prepared::Which;
use crate::error::VisionError;
use crate::experiment::ModelJob;
use crate::run::{self, Context, EvalCache, ResultHead};
use ecnp_core::SeamCondition;
use ecnp_core::results::ExperimentResult;
use measure::seed_rows;
use std::collections::BTreeMap;
use tch::Tensor;

/// The test images and their tag in evaluation labels.
struct TestImages {
    split: Split,
    images: Tensor,
    labels: Tensor,
    tag: String,
}

impl TestImages {
    fn new(ctx: &Context<'_>, r: &ModularResolved) -> TestImages {
        let split = ctx.data.test.subset(r.head.test_per_class);
        let (images, labels) = ctx.images(Which::Test, r.head.test_per_class);
        let tag = r
            .head
            .test_per_class
            .map_or_else(|| "testall".to_string(), |n| format!("test{n}pc"));
        TestImages {
            split,
            images,
            labels,
            tag,
        }
    }
}

/// The label of a seam condition's cell `what` (a [`SeamCell::label`], or `clean`) in its D's
/// `evals/<D>.json`.
fn cell_label(seam: SeamCondition, what: &str, tag: &str) -> String {
    let guard = if seam_setup(seam, 0.0).2 {
        "calibrated"
    } else {
        "off"
    };
    format!("{guard}/{what}/{tag}")
}

/// Every cell label a seed's D behind `seam` must hold: the clean one, then every change's.
fn cell_labels(r: &ModularResolved, seam: SeamCondition, tag: &str) -> Vec<String> {
    std::iter::once("clean".to_string())
        .chain(r.cells.iter().map(SeamCell::label))
        .map(|what| cell_label(seam, &what, tag))
        .collect()
}

/// Whether seed `s` is whole: U, U′ and every D trained, every cell of every D measured.
fn seed_is_whole(ctx: &Context<'_>, r: &ModularResolved, s: &SeedModels, tag: &str) -> bool {
    let trained = |j: &ModelJob| checkpoint::exists(&ctx.out, &j.config.key());
    trained(&s.upstream)
        && trained(&s.finetuned)
        && s.downstream.iter().all(|(seam, j)| {
            let cache = EvalCache::read(&ctx.out, &j.config.key());
            trained(j)
                && cell_labels(r, *seam, tag)
                    .iter()
                    .all(|l| cache.accuracy.contains_key(l))
        })
}

/// A worker's pass over a modular experiment (`reproduce --jobs N`): every seed neither whole nor
/// held by another process is claimed (a lock of its own, taken without waiting) and made whole —
/// U, U′, every D and every cell — one seed at a time. A lock dies with its process, so a dead
/// worker's seed is claimed by the next pass. No result is written: the run that started the
/// workers assembles it from what they left (every model and cell is on disk).
pub fn work(ctx: &mut Context<'_>, r: &ModularResolved) -> Result<run::WorkDone, VisionError> {
    let test = TestImages::new(ctx, r);
    let mut done = run::WorkDone::default();
    for (i, s) in r.seeds.iter().enumerate() {
        let claim = format!("{}-seed-{}", r.spec.name, s.upstream.config.key());
        let tag = format!("[{} seed {}/{}]", r.spec.name, i + 1, r.seeds.len());
        done.take(ctx, &claim, seed_is_whole(ctx, r, s, &test.tag), |ctx| {
            seed_rows(ctx, r, s, &test, &tag).map(drop)
        })?;
    }
    Ok(done)
}

/// Run a resolved modular experiment and write its result files; returns the result.
pub fn run(ctx: &mut Context<'_>, r: &ModularResolved) -> Result<ExperimentResult, VisionError> {
    let slot = ctx.out.result_slot(&r.spec.name, &r.head.result_key)?;
    ctx.out.remove_stale_temporaries();
    let test = TestImages::new(ctx, r);
    let (mut rows, mut boundary_rms, mut parameters) = (vec![], BTreeMap::new(), BTreeMap::new());
    for (i, s) in r.seeds.iter().enumerate() {
        let tag = format!("[{} seed {}/{}]", r.spec.name, i + 1, r.seeds.len());
        let seed = seed_rows(ctx, r, s, &test, &tag)?;
        rows.extend(seed.rows);
        boundary_rms.insert(seed.upstream_rms.0, vec![seed.upstream_rms.1]);
        parameters.extend(seed.parameters);
    }
    let u = &r.seeds[0].upstream.config;
    let head = ResultHead {
        resolved: &r.head,
        epochs: u.epochs,
        train_images: u.train_per_class.map_or(ctx.data.train.len(), |n| n * 10),
        test_images: test.split.len(),
    };
    let result = ExperimentResult {
        rows,
        boundary_rms,
        parameters,
        ..ctx.result(head)
    };
    slot.write(&result)?;
    Ok(result)
}
