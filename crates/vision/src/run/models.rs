//! A run's models made on demand: reused when trained under the run folder, resumed from their
//! newest epoch snapshot, else trained, whichever engine (the grid, Exp 6) or command (`ecnp
//! train`) asks for them.

use std::time::Instant;

use ecnp_core::{Progress, RunDir};
use tch::Tensor;

use super::{Context, TrainingSet};
use crate::checkpoint::{self, ModelMeta};
use crate::data::prepared::Which;
use crate::error::VisionError;
use crate::experiment::ModelJob;
use crate::model::BoundaryNet;
use crate::train::{self, EPOCH_HEADER, TrainData};

/// The trained model `job` under `ctx.out`, training it on CIFAR-10 first if it is not there.
pub fn ensure_model(
    ctx: &mut Context<'_>,
    job: &ModelJob,
    preset: &str,
    test: (&Tensor, &Tensor),
    tag: &str,
) -> Result<(ModelMeta, Box<dyn BoundaryNet>), VisionError> {
    let images = |ctx: &Context<'_>| {
        let (images, labels) = ctx.images(Which::Train, job.config.train_per_class);
        let (monitor_images, monitor_labels) = ctx.images(Which::Test, Some(100));
        Ok(TrainingSet {
            images,
            labels,
            monitor_images,
            monitor_labels,
        })
    };
    ensure_model_on(ctx, job, preset, test, tag, &images)
}

/// The trained model `job` under `ctx.out`, training it first if it is not there on what
/// `training_set` makes (called only then). A config that starts from another model's weights
/// ([`train::TrainConfig::start_from`]) needs that model trained under `ctx.out`.
pub fn ensure_model_on(
    ctx: &mut Context<'_>,
    job: &ModelJob,
    preset: &str,
    test: (&Tensor, &Tensor),
    tag: &str,
    training_set: &dyn Fn(&Context<'_>) -> Result<TrainingSet, VisionError>,
) -> Result<(ModelMeta, Box<dyn BoundaryNet>), VisionError> {
    let key = job.config.key();
    if checkpoint::exists(&ctx.out, &key) {
        // The net's layers hold their own references to the loaded variables.
        let (meta, _vs, net) = checkpoint::load(&ctx.out, &key, ctx.device)?;
        ctx.say(&format!(
            "{tag} reuse {} · {} · seed {} (model {key})",
            job.config.arch.describe(),
            job.config.condition.name(),
            job.config.seed
        ));
        return Ok((meta, net));
    }
    let start = start_of(ctx, job, tag)?;
    let from = job
        .config
        .start_from
        .as_ref()
        .map(|p| format!(", from model {p}"))
        .unwrap_or_default();
    ctx.say(&format!(
        "{tag} train {} · {} · seed {} (model {key}, {} epochs{from})",
        job.config.arch.describe(),
        job.config.condition.name(),
        job.config.seed,
        job.config.epochs
    ));
    let set = training_set(ctx)?;
    let t0 = Instant::now();
    ctx.say(&format!("    {EPOCH_HEADER}"));
    let seconds_before = match &start {
        train::Start::Resume(s) => {
            for rec in &s.epochs {
                ctx.say(&format!("    {} (before the resume)", rec.line()));
            }
            s.seconds
        }
        _ => 0.0,
    };
    let mut hooks = Hooks {
        progress: &mut *ctx.progress,
        out: &ctx.out,
        config: &job.config,
        threads: ctx.threads,
    };
    let trained = train::train(
        &job.config,
        &TrainData {
            images: &set.images,
            labels: &set.labels,
        },
        &TrainData {
            images: &set.monitor_images,
            labels: &set.monitor_labels,
        },
        ctx.device,
        start,
        &mut hooks,
    )?;
    let train_seconds = seconds_before + t0.elapsed().as_secs_f64();
    let clean = train::accuracy(
        trained.net.as_ref(),
        &job.config.condition,
        test.0,
        test.1,
        1000,
    )?;
    let meta = ModelMeta {
        key: key.clone(),
        config: job.config.clone(),
        normalization: ctx.norm,
        epochs: trained.epochs,
        clean_test_acc: clean,
        test_images: test.0.size()[0] as usize,
        threads: ctx.threads,
        device: format!("{:?}", ctx.device),
        train_seconds,
        preset: preset.to_string(),
        weights_sha256: None,
        optimizer: Some(crate::optim::NAME.into()),
    };
    checkpoint::save(&ctx.out, &trained.vs, &meta)?;
    checkpoint::remove_snapshots(&ctx.out, &key)?;
    ctx.say(&format!(
        "    clean test accuracy {clean:.2}% on {} images, {train_seconds:.0} s",
        meta.test_images
    ));
    Ok((meta, trained.net))
}

/// Where the training of `job` starts: its own snapshot if there is a usable one (an unusable
/// one is removed), else the weights of the model it starts from, else a fresh initialisation.
fn start_of(ctx: &mut Context<'_>, job: &ModelJob, tag: &str) -> Result<train::Start, VisionError> {
    let key = job.config.key();
    let resume = match checkpoint::load_snapshot(&ctx.out, &job.config) {
        checkpoint::Resumable::Nothing => None,
        checkpoint::Resumable::From(s, threads) => {
            let also = if threads != ctx.threads {
                format!(
                    "; it trained with {threads} threads, this run has {}, so it goes on with other rounding",
                    ctx.threads
                )
            } else {
                String::new()
            };
            ctx.say(&format!(
                "{tag} resume model {key} after epoch {} of {}{also}",
                s.epochs.len(),
                job.config.epochs
            ));
            Some(s)
        }
        checkpoint::Resumable::Unusable(why) => {
            ctx.say(&format!(
                "{tag} snapshot of model {key} not used ({why}): training from the start"
            ));
            checkpoint::remove_snapshots(&ctx.out, &key)?;
            None
        }
    };
    Ok(match (resume, &job.config.start_from) {
        (Some(s), _) => train::Start::Resume(s),
        (None, None) => train::Start::Init,
        (None, Some(parent)) => {
            if !checkpoint::exists(&ctx.out, parent) {
                return Err(VisionError::ParentMissing {
                    key: key.to_string(),
                    parent: parent.clone(),
                    out: ctx.out.root().to_path_buf(),
                });
            }
            let (_meta, vs, _net) = checkpoint::load(&ctx.out, parent, ctx.device)?;
            train::Start::Weights(
                vs.variables()
                    .into_iter()
                    .map(|(k, v)| (k, v.detach().copy()))
                    .collect(),
            )
        }
    })
}

/// Training's reports: steps and epochs to the run's progress, snapshots to the model's folder.
struct Hooks<'a, 'b> {
    progress: &'a mut dyn Progress,
    out: &'b RunDir,
    config: &'b train::TrainConfig,
    threads: i32,
}

impl train::TrainHooks for Hooks<'_, '_> {
    fn step(&mut self, step: usize, steps: usize) {
        self.progress.step(step, steps);
    }

    fn epoch(&mut self, record: &train::EpochRecord) {
        self.progress.line(&format!("    {}", record.line()));
    }

    fn checkpoint(&mut self, snapshot: &train::Snapshot) -> Result<(), VisionError> {
        checkpoint::save_snapshot(self.out, self.config, snapshot, self.threads)
    }
}
