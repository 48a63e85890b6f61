//! The grid engine (Experiments 1–4, 7, the controls and the studies): every model of a resolved
//! grid trained or reused, every cell evaluated on it, the rows written into the experiment's
//! result slot. What it shares with Exp 6's engine (the run's context, its store, models made on
//! demand) is [`crate::run`]'s; [`run_theory`] measures the theory on the grids' models.

mod theory_runner;

pub use crate::experiment::spec_key;
pub use theory_runner::run_theory;

use std::collections::BTreeMap;
use std::time::Instant;

use ecnp_core::results::{ExperimentResult, ResultRow, RowNoise};
use tch::Tensor;

use crate::checkpoint::{self, ModelMeta};
use crate::data::prepared::Which;
use crate::error::VisionError;
use crate::eval::{self, Cell};
use crate::experiment::{ModelJob, Resolved};
use crate::model::Arch;
use crate::run::{Context, EvalCache, ResultHead, WorkDone, ensure_model, lock_model};

/// The test images an experiment evaluates on, and their tag in cell labels.
struct TestSet {
    images: Tensor,
    labels: Tensor,
    /// `testall`, or `test<n>pc` for the first n images of each class.
    tag: String,
}

impl TestSet {
    fn new(ctx: &Context<'_>, r: &Resolved) -> TestSet {
        let (images, labels) = ctx.images(Which::Test, r.head.test_per_class);
        let tag = match r.head.test_per_class {
            Some(n) => format!("test{n}pc"),
            None => "testall".into(),
        };
        TestSet {
            images,
            labels,
            tag,
        }
    }
}

/// One model of an experiment, made whole: trained (or reused) and every cell of the experiment
/// evaluated on it, with its clean boundary RMS, in `evals/<key>.json`. The caller holds the
/// model's lock.
fn model_and_cells(
    ctx: &mut Context<'_>,
    r: &Resolved,
    job: &ModelJob,
    test: &TestSet,
    tag: &str,
) -> Result<(ModelMeta, EvalCache), VisionError> {
    // Under the model's lock, what a killed writer of this model left is ours to remove, wherever
    // it ran (a process id means nothing across the machines of a cluster).
    let key = job.config.key();
    ctx.out.remove_temporaries_of(&key);
    let (meta, net) = ensure_model(
        ctx,
        job,
        r.head.preset.name(),
        (&test.images, &test.labels),
        tag,
    )?;
    let mut done = EvalCache::read(&ctx.out, &meta.key);
    // Every draw of every cell (one per cell, several for a systematic bias with bias_draws).
    let label = |c: &Cell, k: usize| format!("{}/{}", c.draw_label(&meta.key, k), test.tag);
    let missing: Vec<(&Cell, usize)> = r
        .cells
        .iter()
        .flat_map(|c| (0..r.spec.eval.draws_of(c)).map(move |k| (c, k)))
        .filter(|(c, k)| !done.accuracy.contains_key(&label(c, *k)))
        .collect();
    // Every model's clean boundary RMS is measured once and kept beside its accuracies: the
    // result records it, and SNR-matched cells scale σ at each boundary by it.
    let need_rms = !done.boundary_rms.contains_key(&test.tag)
        || budgets_of(r).any(|b| {
            !done
                .reference_rms
                .contains_key(&format!("{}/{}", b.name(), test.tag))
                || !done.mean_share.contains_key(&test.tag)
        });
    if !missing.is_empty() || need_rms {
        let t0 = Instant::now();
        let front = eval::front(
            net.as_ref(),
            &job.config.condition,
            &test.images,
            &test.labels,
            r.spec.eval.batch,
        );
        if !done.boundary_rms.contains_key(&test.tag) {
            let rms = eval::boundary_rms(net.as_ref(), &job.config.condition, &front)?;
            done.boundary_rms.insert(test.tag.clone(), rms);
        }
        // An experiment that measures budgets beyond the signal's own also records each model's
        // mean share of the energy and the other references' RMS (for its SNR-matched cells).
        for budget in budgets_of(r) {
            let k = format!("{}/{}", budget.name(), test.tag);
            if let std::collections::btree_map::Entry::Vacant(slot) = done.reference_rms.entry(k) {
                slot.insert(eval::reference_rms(
                    net.as_ref(),
                    &job.config.condition,
                    &front,
                    budget,
                )?);
            }
            if !done.mean_share.contains_key(&test.tag) {
                done.mean_share.insert(
                    test.tag.clone(),
                    eval::boundary_mean_share(net.as_ref(), &job.config.condition, &front)?,
                );
            }
        }
        let mut measured = vec![];
        for (c, k) in &missing {
            let seed = eval::draw_seed(job.config.seed, &meta.key, c, *k);
            let scale = snr_scale_of(c, &done, &test.tag);
            measured.push((
                label(c, *k),
                eval::accuracy(
                    net.as_ref(),
                    &job.config.condition,
                    &front,
                    c,
                    scale.as_deref(),
                    seed,
                )?,
            ));
        }
        done.accuracy.extend(measured);
        done.write(&ctx.out, &meta.key)?;
        let extra = if need_rms {
            " (and the clean boundary RMS)"
        } else {
            ""
        };
        ctx.say(&format!(
            "    evaluated {} cells{extra} in {:.1} s",
            missing.len(),
            t0.elapsed().as_secs_f64()
        ));
    }
    Ok((meta, done))
}

/// The budget references beyond the signal's own that `r`'s cells measure.
fn budgets_of(r: &Resolved) -> impl Iterator<Item = eval::BudgetRef> + '_ {
    r.spec
        .eval
        .budgets
        .iter()
        .copied()
        .filter(|b| !b.is_signal())
}

/// What an SNR-matched cell's σ is multiplied by at each boundary: the model's clean RMS of the
/// cell's budget reference (the signal's at every boundary; another reference's at boundary 0).
fn snr_scale_of(c: &Cell, done: &EvalCache, tag: &str) -> Option<Vec<f64>> {
    if !c.snr_matched {
        return None;
    }
    if c.budget.is_signal() {
        return done.boundary_rms.get(tag).cloned();
    }
    done.reference_rms
        .get(&format!("{}/{tag}", c.budget.name()))
        .map(|v| vec![*v])
}

/// A worker's pass over experiment `r`: every model not yet whole and not held by another process
/// is claimed (its lock taken without waiting), trained and evaluated; a model held elsewhere is
/// left to its holder. A lock dies with its process, so a dead worker's models are claimed by the
/// next pass. No result file is written: the run that started the workers assembles them.
///
/// With `only`, the pass is limited to that model (a Slurm array task's one model).
pub fn work(
    ctx: &mut Context<'_>,
    r: &Resolved,
    only: Option<&str>,
) -> Result<WorkDone, VisionError> {
    // No folder-wide clean-up here: workers may run on several machines at once, where another's
    // process ids mean nothing; each model's temporaries go under its lock (`model_and_cells`).
    let test = TestSet::new(ctx, r);
    let mut done = WorkDone::default();
    for (i, job) in r.models.iter().enumerate() {
        let key = job.config.key();
        if only.is_some_and(|k| k != key) {
            continue;
        }
        let tag = format!("[{} {}/{}]", r.spec.name, i + 1, r.models.len());
        done.take(ctx, &key, is_whole(ctx, r, job, &test), |ctx| {
            model_and_cells(ctx, r, job, &test, &tag).map(drop)
        })?;
    }
    Ok(done)
}

impl WorkDone {
    /// Count one unit of a worker's pass: whole already, or held by another process (its lock
    /// `claim` taken elsewhere), or claimed here and made by `make` while this process holds the
    /// lock.
    pub(crate) fn take(
        &mut self,
        ctx: &mut Context<'_>,
        claim: &str,
        whole: bool,
        make: impl FnOnce(&mut Context<'_>) -> Result<(), VisionError>,
    ) -> Result<(), VisionError> {
        if whole {
            self.whole += 1;
            return Ok(());
        }
        let Some(_lock) = ctx
            .out
            .try_lock_model(claim)
            .map_err(VisionError::io(ctx.out.locks()))?
        else {
            self.busy += 1;
            return Ok(());
        };
        make(ctx)?;
        self.made += 1;
        Ok(())
    }
}

/// Whether `job`'s model exists with every cell of `r` and its boundary RMS evaluated.
fn is_whole(ctx: &Context<'_>, r: &Resolved, job: &ModelJob, test: &TestSet) -> bool {
    let key = job.config.key();
    if !checkpoint::exists(&ctx.out, &key) {
        return false;
    }
    let done = EvalCache::read(&ctx.out, &key);
    done.boundary_rms.contains_key(&test.tag)
        && r.cells.iter().all(|c| {
            (0..r.spec.eval.draws_of(c)).all(|k| {
                done.accuracy
                    .contains_key(&format!("{}/{}", c.draw_label(&key, k), test.tag))
            })
        })
}

/// Run a resolved experiment and write its result files; returns the result.
pub fn run(ctx: &mut Context<'_>, r: &Resolved) -> Result<ExperimentResult, VisionError> {
    let slot = ctx.out.result_slot(&r.spec.name, &r.head.result_key)?;
    ctx.out.remove_stale_temporaries();
    let test = TestSet::new(ctx, r);
    let (mut rows, mut like_for_like) = (vec![], vec![]);
    let mut boundary_rms = BTreeMap::new();
    let mut boundary_mean_share = BTreeMap::new();
    let mut parameters = BTreeMap::new();
    let total = r.models.len();
    for (i, job) in r.models.iter().enumerate() {
        let tag = format!("[{} {}/{}]", r.spec.name, i + 1, total);
        // One writer per model among every run on this folder: a second run waits here, then
        // reuses what the first trained and evaluated.
        let _lock = lock_model(ctx, &job.config.key(), &tag)?;
        let (meta, done) = model_and_cells(ctx, r, job, &test, &tag)?;
        parameters.insert(meta.key.clone(), job.config.arch.parameters());
        let label = |c: &Cell, k: usize| format!("{}/{}", c.draw_label(&meta.key, k), test.tag);
        let rms = done.boundary_rms[&test.tag].clone();
        boundary_rms.insert(meta.key.clone(), rms.clone());
        if let Some(share) = done
            .mean_share
            .get(&test.tag)
            .filter(|_| budgets_of(r).next().is_some())
        {
            boundary_mean_share.insert(meta.key.clone(), share.clone());
        }
        for c in &r.cells {
            // Every budget's clean cell is the signal's (σ = 0 perturbs nothing, whatever it is
            // measured against).
            let clean_cell = Cell {
                sigma: 0.0,
                budget: eval::BudgetRef::Signal,
                ..(*c).clone()
            };
            let clean = done.accuracy[&label(&clean_cell, 0)];
            let acc = done.accuracy[&label(c, 0)];
            let scale = snr_scale_of(c, &done, &test.tag);
            let mut row = row(job, &meta, c, acc, clean, scale);
            // A width study's rows say their width (its grid has several).
            if let (false, Arch::Resnet18(resnet)) =
                (r.spec.model.widths.is_empty(), job.config.arch)
            {
                row.width = Some(resnet.width);
            }
            let k = r.spec.eval.draws_of(c);
            if k > 1 {
                let retained: Vec<f64> = (0..k)
                    .map(|i| {
                        if clean > 0.0 {
                            100.0 * done.accuracy[&label(c, i)] / clean
                        } else {
                            0.0
                        }
                    })
                    .collect();
                row.draws = Some(ecnp_core::results::Draws {
                    count: k,
                    mean: ecnp_core::stats::mean(&retained)?,
                    sd: ecnp_core::stats::sample_std(&retained)?,
                });
            }
            if c.budget.is_signal() {
                rows.push(row)
            } else {
                like_for_like.push(row)
            }
        }
    }
    let first = r.models.first().map(|m| &m.config);
    let head = ResultHead {
        resolved: &r.head,
        epochs: first.map(|c| c.epochs).unwrap_or(0),
        train_images: first
            .map(|c| {
                c.train_per_class
                    .map(|n| n * 10)
                    .unwrap_or(ctx.data.train.len())
            })
            .unwrap_or(0),
        test_images: test.images.size()[0] as usize,
    };
    let result = ExperimentResult {
        epochs_by_norm: crate::experiment::epochs_by_norm(&r.models),
        rows,
        like_for_like,
        paper: r.spec.paper.clone(),
        boundary_rms,
        boundary_mean_share,
        parameters,
        ..ctx.result(head)
    };
    slot.write(&result)?;
    Ok(result)
}

fn row(
    job: &ModelJob,
    meta: &ModelMeta,
    c: &Cell,
    acc: f64,
    clean: f64,
    snr_scale: Option<Vec<f64>>,
) -> ResultRow {
    let norm = match job.config.arch {
        Arch::Resnet18(r) => Some(r.norm),
        Arch::Vit(v) => Some(v.norm),
        Arch::Pipeline(_) | Arch::Downstream(_) => None,
    };
    ResultRow {
        model_key: meta.key.clone(),
        arch: Some(job.config.arch.kind()),
        depth: job.depth,
        norm,
        width: None,
        condition: job.config.condition.row_condition(),
        e0: job.config.condition.e0(),
        seed: job.config.seed,
        noise: RowNoise::Noise(c.noise),
        level: c.sigma,
        boundaries: Some(c.boundaries),
        snr_matched: c.snr_matched,
        budget: c.budget,
        snr_scale,
        accuracy: acc,
        clean_accuracy: clean,
        retained: ecnp_core::results::retained(acc, clean),
        draws: None,
        non_finite: None,
    }
}
