//! What a run checks and loads before anything trains: the experiments of a selection split by
//! engine ([`Plan`]), every vision and modular spec loaded and checked before the data is read and
//! resolved once after, CIFAR-10 loaded once ([`VisionSetup`]).

use crate::error::HarnessError;
use crate::request::Request;
use ecnp_core::Progress;
use ecnp_core::registry::{self, Engine, Experiment};
use ecnp_vision::engine::{VisionExperiment, VisionSpec};
use ecnp_vision::experiment::Resolved;
use ecnp_vision::run::{self, Context};
use std::path::PathBuf;

/// The experiments of a selection, split by engine.
pub(crate) struct Plan {
    /// The grid and the modular ones ([`VisionExperiment`]).
    pub(crate) vision: Vec<&'static Experiment>,
    pub(crate) robot: Vec<&'static Experiment>,
    pub(crate) theory: Option<&'static Experiment>,
}

impl Plan {
    pub(crate) fn new(selection: &registry::Selection) -> Result<Plan, HarnessError> {
        let mut plan = Plan {
            vision: vec![],
            robot: vec![],
            theory: None,
        };
        for e in selection.experiments() {
            match e.engine {
                Engine::Vision | Engine::Modular => plan.vision.push(e),
                Engine::Robot { .. } => plan.robot.push(e),
                Engine::Theory { .. } => plan.theory = Some(e),
            }
        }
        Ok(plan)
    }
}

/// Load and check the vision specs of `experiments` (files, presets, `--seeds`, `--width`), before
/// the data is read.
fn load_specs(
    req: &Request,
    experiments: &[&'static Experiment],
) -> Result<Vec<VisionSpec>, HarnessError> {
    if req.seeds.as_ref().is_some_and(Vec::is_empty) {
        return Err(HarnessError::NoSeeds);
    }
    let asked = req.spec_request();
    let mut out = vec![];
    for e in experiments {
        out.extend(VisionSpec::load(e, req.experiments_dir.as_deref(), &asked)?);
    }
    Ok(out)
}

/// What the vision engine needs for a request: the experiments resolved against the data, the data,
/// the device.
pub(crate) struct VisionSetup {
    pub(crate) cifar: ecnp_vision::data::Cifar10,
    pub(crate) norm: ecnp_vision::data::Normalization,
    pub(crate) fingerprint: String,
    /// Its normalised images, mapped from the user cache.
    pub(crate) prepared: ecnp_vision::data::prepared::Prepared,
    /// The grid and modular experiments, in the selection's order.
    pub(crate) experiments: Vec<VisionExperiment>,
    /// The grids the theory cites.
    pub(crate) theory_sources: Vec<Resolved>,
    pub(crate) device: tch::Device,
    pub(crate) threads: i32,
    pub(crate) source: PathBuf,
}

impl VisionSetup {
    /// Check every file of the request's vision experiments (before the data is even loaded), set
    /// the device up, find or fetch CIFAR-10, and resolve the experiments against it.
    pub(crate) fn load(
        req: &Request,
        plan: &Plan,
        progress: &mut dyn Progress,
    ) -> Result<VisionSetup, HarnessError> {
        let specs = load_specs(req, &plan.vision)?;
        let sources: Vec<&'static Experiment> = match plan.theory.map(|e| e.engine) {
            Some(Engine::Theory { sources }) => sources
                .iter()
                .map(|id| registry::find(id))
                .collect::<Result<_, _>>()?,
            _ => vec![],
        };
        let source_specs = load_specs(req, &sources)?;
        let (device, threads) = req.compute.setup()?;
        // Nothing given and nothing in the user cache: fetch it there (checked, resumable, atomic).
        let (source, cifar) = ecnp_vision::data::ensure(req.data_dir.as_deref(), progress)?;
        let norm = cifar.train.channel_stats();
        let fingerprint = run::fingerprint(&cifar);
        let prepared =
            ecnp_vision::data::prepared::Prepared::open_in_cache(&cifar, &norm, &fingerprint);
        // The one resolution of each spec: now that the data, part of every model key, is known.
        let asked = req.spec_request();
        let resolve = |specs: &[VisionSpec]| {
            specs
                .iter()
                .map(|s| s.resolve(&asked, &fingerprint))
                .collect::<Result<Vec<_>, _>>()
        };
        let experiments = resolve(&specs)?;
        let theory_sources = resolve(&source_specs)?
            .into_iter()
            .filter_map(VisionExperiment::into_grid)
            .collect();
        Ok(VisionSetup {
            cifar,
            norm,
            fingerprint,
            prepared,
            experiments,
            theory_sources,
            device,
            threads,
            source: source.path().to_path_buf(),
        })
    }

    /// The engine's context for this setup.
    pub(crate) fn context<'a>(
        &'a self,
        req: &Request,
        progress: &'a mut dyn Progress,
    ) -> Context<'a> {
        Context {
            out: req.run_dir(),
            data: &self.cifar,
            norm: self.norm,
            fingerprint: self.fingerprint.clone(),
            prepared: &self.prepared,
            device: self.device,
            threads: self.threads,
            progress,
        }
    }
}
