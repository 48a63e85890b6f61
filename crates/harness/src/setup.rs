//! What a run checks and loads before anything trains: the experiments of a selection split by
//! engine ([`Plan`]), every vision and modular spec resolved once the data is known, CIFAR-10
//! loaded once ([`VisionSetup`]).

use crate::error::HarnessError;
use crate::request::Request;
use ecnp_core::Progress;
use ecnp_core::registry::{self, Engine, Experiment};
use ecnp_vision::experiment::{self, Resolved};
use ecnp_vision::modular::ModularResolved;
use ecnp_vision::reproduce::{self, Context};
use std::path::PathBuf;

/// The experiments of a selection, split by engine.
pub(crate) struct Plan {
    pub(crate) vision: Vec<&'static Experiment>,
    pub(crate) modular: Vec<&'static Experiment>,
    pub(crate) robot: Vec<&'static Experiment>,
    pub(crate) theory: Option<&'static Experiment>,
}

impl Plan {
    pub(crate) fn new(selection: &registry::Selection) -> Result<Plan, HarnessError> {
        let mut plan = Plan { vision: vec![], modular: vec![], robot: vec![], theory: None };
        for e in selection.experiments() {
            match e.engine {
                Engine::Vision => plan.vision.push(e),
                Engine::Modular => plan.modular.push(e),
                Engine::Robot { .. } => plan.robot.push(e),
                Engine::Theory { .. } => plan.theory = Some(e),
            }
        }
        Ok(plan)
    }
}

/// Load and resolve the experiments `ids` (files, presets, `--seeds`), before any training.
pub(crate) fn resolve(req: &Request, ids: &[&str], fingerprint: &str) -> Result<Vec<Resolved>, HarnessError> {
    if req.seeds.as_ref().is_some_and(Vec::is_empty) {
        return Err(HarnessError::NoSeeds);
    }
    let mut out = vec![];
    for id in ids {
        let mut spec = experiment::load(id, req.experiments_dir.as_deref())?;
        if let Some(seeds) = &req.seeds {
            spec.train.seeds = seeds.clone();
        }
        let mut r = spec.resolve_with(req.preset, fingerprint, req.overrides)?;
        if let Some(seeds) = &req.seeds {
            r.changes.push(format!("seeds set by --seeds to {seeds:?}"));
        }
        out.push(r);
    }
    Ok(out)
}

/// Load and resolve the modular experiments `ids` (files, presets, `--seeds`), before any training.
pub(crate) fn resolve_modular(req: &Request, ids: &[&str], fingerprint: &str) -> Result<Vec<ModularResolved>, HarnessError> {
    let mut out = vec![];
    for id in ids {
        let mut spec = ecnp_vision::modular::load(id, req.experiments_dir.as_deref())?;
        if let Some(seeds) = &req.seeds {
            spec.upstream.seeds = seeds.clone();
        }
        let mut r = spec.resolve(req.preset, fingerprint)?;
        if let Some(seeds) = &req.seeds {
            r.changes.push(format!("seeds set by --seeds to {seeds:?}"));
        }
        out.push(r);
    }
    Ok(out)
}

/// What the vision engine needs for a request: the experiments resolved against the data, the data,
/// the device.
pub(crate) struct VisionSetup {
    pub(crate) cifar: ecnp_vision::data::Cifar10,
    pub(crate) norm: ecnp_vision::data::Normalization,
    pub(crate) fingerprint: String,
    pub(crate) resolved: Vec<Resolved>,
    pub(crate) theory_sources: Vec<Resolved>,
    pub(crate) modular: Vec<ModularResolved>,
    pub(crate) device: tch::Device,
    pub(crate) threads: i32,
    pub(crate) source: PathBuf,
}

impl VisionSetup {
    /// Check every file of the request's vision experiments (before the data is even loaded), set
    /// the device up, find or fetch CIFAR-10, and resolve the experiments against it.
    pub(crate) fn load(req: &Request, plan: &Plan, progress: &mut dyn Progress) -> Result<VisionSetup, HarnessError> {
        let ids: Vec<&str> = plan.vision.iter().map(|e| e.id).collect();
        let sources: &[&str] = match plan.theory.map(|e| e.engine) {
            Some(Engine::Theory { sources }) => sources,
            _ => &[],
        };
        resolve(req, &ids, "")?;
        resolve(req, sources, "")?;
        let modular_ids: Vec<&str> = plan.modular.iter().map(|e| e.id).collect();
        resolve_modular(req, &modular_ids, "")?;
        let (device, threads) = req.compute.setup()?;
        // Nothing given and nothing in the user cache: fetch it there (checked, resumable, atomic).
        let loc = ecnp_vision::data::resolve(req.data_dir.as_deref());
        if loc.origin == ecnp_vision::data::DataOrigin::UserCache && ecnp_vision::data::Source::find(&loc.path, loc.origin.name()).is_err() {
            let origin = ecnp_vision::data::fetch::CifarOrigin::from_env();
            progress.line(&format!("CIFAR-10 is not in the user cache: fetching {} into {}", origin.location, ecnp_vision::data::cache_root().display()));
            ecnp_vision::data::fetch::fetch(&ecnp_vision::data::cache_root(), &origin, progress)?;
        }
        let (source, cifar) = ecnp_vision::data::load(req.data_dir.as_deref())?;
        let norm = cifar.train.channel_stats();
        let fingerprint = reproduce::fingerprint(&cifar);
        let resolved = resolve(req, &ids, &fingerprint)?;
        let theory_sources = resolve(req, sources, &fingerprint)?;
        let modular = resolve_modular(req, &modular_ids, &fingerprint)?;
        Ok(VisionSetup { cifar, norm, fingerprint, resolved, theory_sources, modular, device, threads, source: source.path().to_path_buf() })
    }

    /// The engine's context for this setup.
    pub(crate) fn context<'a>(&'a self, req: &Request, progress: &'a mut dyn Progress) -> Context<'a> {
        Context {
            out: req.run_dir(),
            data: &self.cifar,
            norm: self.norm,
            fingerprint: self.fingerprint.clone(),
            device: self.device,
            threads: self.threads,
            progress,
        }
    }
}
