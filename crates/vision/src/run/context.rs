//! What every experiment of a run shares: the run folder, CIFAR-10 loaded once with its
//! normalisation, fingerprint and prepared images, the device, the threads and where progress goes.

use ecnp_core::{Progress, RunDir};
use tch::{Device, Tensor};

use crate::data::prepared::{Prepared, Which};
use crate::data::{Cifar10, Normalization, Split};

/// What every experiment of a run shares.
pub struct Context<'a> {
    /// The run folder (`models/`, `evals/`, `results/` live under it).
    pub out: RunDir,
    /// CIFAR-10, loaded once.
    pub data: &'a Cifar10,
    /// Its normalisation (from the full training split).
    pub norm: Normalization,
    /// Its fingerprint (part of every model key).
    pub fingerprint: String,
    /// Its normalised images, prepared once per machine ([`Prepared`]): what models train and
    /// are evaluated on.
    pub prepared: &'a Prepared,
    /// Where tensors live.
    pub device: Device,
    /// Intra-op threads.
    pub threads: i32,
    /// Where progress lines (and training steps) go.
    pub progress: &'a mut dyn Progress,
}

/// A short fingerprint of a data set: a stable hash of all labels and a sample of the pixels.
pub fn fingerprint(data: &Cifar10) -> String {
    let mut bytes = Vec::with_capacity(200_000);
    for s in [&data.train, &data.test] {
        bytes.extend_from_slice(&s.labels);
        bytes.extend(s.pixels.iter().step_by(997));
    }
    ecnp_core::rng::key_of(&bytes)
}

impl Context<'_> {
    pub(crate) fn say(&mut self, line: &str) {
        self.progress.line(line);
    }

    /// A split made on the fly (a shifted test set): converted here.
    pub(crate) fn tensors(&self, split: &Split) -> (Tensor, Tensor) {
        split.to_tensors(&self.norm, self.device)
    }

    /// The first `per_class` images of each class of `which` (all of them for `None`) with their
    /// labels, from the prepared images: the same bits as converting [`Split::subset`]'s split.
    ///
    /// # Shapes
    /// → (`[n, 3, 32, 32]`, `[n]`)
    pub(crate) fn images(&self, which: Which, per_class: Option<usize>) -> (Tensor, Tensor) {
        let split = match which {
            Which::Train => &self.data.train,
            Which::Test => &self.data.test,
        };
        let indices = per_class.map(|n| split.first_per_class_indices(n));
        self.prepared
            .select(which, split, indices.as_deref(), self.device)
    }
}

/// The tensors a model trains on: its training set and the monitoring subset of each epoch's row.
pub struct TrainingSet {
    /// Training inputs (normalised images, or a downstream module's seam signals).
    pub images: Tensor,
    /// Their labels.
    pub labels: Tensor,
    /// The monitoring inputs (the first 100 test images of each class, or their seam signals).
    pub monitor_images: Tensor,
    /// Their labels.
    pub monitor_labels: Tensor,
}

/// What a vision experiment's result says of itself, beside what the run's context says: the
/// header both engines (the grid and Exp 6) fill in the same way.
pub(crate) struct ResultHead<'s> {
    /// What the experiment says of itself once resolved.
    pub(crate) resolved: &'s crate::experiment::ResolvedHead,
    /// Epochs and training images of its (first) model.
    pub(crate) epochs: usize,
    pub(crate) train_images: usize,
    /// Test images every cell is scored on.
    pub(crate) test_images: usize,
}

impl Context<'_> {
    /// A result with `head`'s header and this run's data, device and threads, and nothing
    /// measured yet: the engine adds its rows and measurements.
    pub(crate) fn result(&self, head: ResultHead<'_>) -> ecnp_core::results::ExperimentResult {
        ecnp_core::results::ExperimentResult {
            init: head.resolved.init.name().into(),
            preset: head.resolved.preset.name().into(),
            preset_changes: head.resolved.changes.clone(),
            seeds: head.resolved.seeds.clone(),
            epochs: head.epochs,
            train_images: head.train_images,
            test_images: head.test_images,
            normalization: (self.norm.mean, self.norm.std),
            device: format!("{:?}", self.device),
            threads: self.threads,
            spec_key: Some(head.resolved.result_key.clone()),
            ..ecnp_core::results::ExperimentResult::new(
                &head.resolved.experiment,
                &head.resolved.title,
                head.resolved.table,
            )
        }
    }
}
