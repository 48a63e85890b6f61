//! What a run folder keeps between runs, beside the models: each model's evaluations
//! ([`EvalCache`]) and the model locks (the result slots are [`ecnp_core::RunDir::result_slot`]'s).

use std::collections::BTreeMap;

use ecnp_core::RunDir;

use super::Context;
use crate::checkpoint::write_atomic;
use crate::error::VisionError;

/// What is measured of one model so far: `evals/<key>.json`. On disk it is one flat JSON map (cell
/// labels → accuracy, `boundary_rms/<i>/<test set>` → the RMS at boundary i), read and written
/// here only, so every file ever written reads back bit for bit.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct EvalCache {
    /// Accuracy (%) by cell label (`<key>/<noise>/<σ>/<boundaries>[/snr]/<test set>`).
    pub accuracy: BTreeMap<String, f64>,
    /// The clean per-dimension RMS at each boundary, by test set (`testall`, `test100pc`, …).
    pub boundary_rms: BTreeMap<String, Vec<f64>>,
    /// The per-sample mean's share of the clean energy at each boundary, by test set.
    pub mean_share: BTreeMap<String, Vec<f64>>,
    /// The clean RMS of another budget reference at boundary 0, by `<budget>/<test set>`.
    pub reference_rms: BTreeMap<String, f64>,
}

const RMS_PREFIX: &str = "boundary_rms/";
const SHARE_PREFIX: &str = "mean_share/";
const REFERENCE_PREFIX: &str = "reference_rms/";

/// Values per test-set tag, per boundary, as the cache's flat keys are read back.
type PerBoundary = BTreeMap<String, BTreeMap<usize, f64>>;

impl EvalCache {
    /// The cache of model `key` under `out`; empty when there is none yet (or it is unreadable:
    /// then everything is measured again).
    pub fn read(out: &RunDir, key: &str) -> EvalCache {
        let flat: BTreeMap<String, f64> = std::fs::read(out.evals(key))
            .ok()
            .and_then(|b| serde_json::from_slice(&b).ok())
            .unwrap_or_default();
        let mut cache = EvalCache::default();
        let (mut rms, mut share): (PerBoundary, PerBoundary) = Default::default();
        let per_boundary = |k: &str, prefix: &str| -> Option<(usize, String)> {
            let (i, tag) = k.strip_prefix(prefix)?.split_once('/')?;
            Some((i.parse::<usize>().ok()?, tag.to_string()))
        };
        for (k, v) in flat {
            if let Some((i, tag)) = per_boundary(&k, RMS_PREFIX) {
                rms.entry(tag).or_default().insert(i, v);
            } else if let Some((i, tag)) = per_boundary(&k, SHARE_PREFIX) {
                share.entry(tag).or_default().insert(i, v);
            } else if let Some(rest) = k.strip_prefix(REFERENCE_PREFIX) {
                cache.reference_rms.insert(rest.to_string(), v);
            } else {
                cache.accuracy.insert(k, v);
            }
        }
        // Boundaries 0, 1, … without a gap; a partial list is measured again.
        let whole = |by_boundary: BTreeMap<usize, f64>| {
            let v: Vec<f64> = (0..).map_while(|i| by_boundary.get(&i).copied()).collect();
            (v.len() == by_boundary.len()).then_some(v)
        };
        for (tag, b) in rms {
            if let Some(v) = whole(b) {
                cache.boundary_rms.insert(tag, v);
            }
        }
        for (tag, b) in share {
            if let Some(v) = whole(b) {
                cache.mean_share.insert(tag, v);
            }
        }
        cache
    }

    /// Write it atomically.
    pub fn write(&self, out: &RunDir, key: &str) -> Result<(), VisionError> {
        let mut flat = self.accuracy.clone();
        for (prefix, map) in [
            (RMS_PREFIX, &self.boundary_rms),
            (SHARE_PREFIX, &self.mean_share),
        ] {
            for (tag, v) in map {
                for (i, x) in v.iter().enumerate() {
                    flat.insert(format!("{prefix}{i}/{tag}"), *x);
                }
            }
        }
        for (k, x) in &self.reference_rms {
            flat.insert(format!("{REFERENCE_PREFIX}{k}"), *x);
        }
        let json = serde_json::to_vec_pretty(&flat).expect("evals serialise");
        write_atomic(&out.evals(key), &json)
    }
}

/// Model `key`'s lock: the one writer of that model among every process sharing `ctx.out`. Waits
/// while another holds it, saying so once.
pub fn lock_model(
    ctx: &mut Context<'_>,
    key: &str,
    tag: &str,
) -> Result<ecnp_core::io::WorkLock, VisionError> {
    let out = ctx.out.clone();
    out.lock_model(key, &mut || {
        ctx.progress.line(&format!(
            "{tag} waiting for another run on {} to finish model {key}",
            out.root().display()
        ))
    })
    .map_err(VisionError::io(out.locks()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn evals_read_back_bit_for_bit() {
        // A resumed run takes its accuracies and boundary RMS from this file, so every f64 must come
        // back exactly as written. serde_json's default float parser can miss by one ULP: this
        // value came back as 0.12499999895691873 before `float_roundtrip` was enabled.
        let dir = tempfile::tempdir().unwrap();
        let run = RunDir::new(dir.path());
        let mut c = EvalCache::default();
        c.boundary_rms
            .insert("testall".into(), vec![0.12499999895691871_f64, 1.0 / 3.0]);
        c.accuracy
            .insert("k/gaussian/0.1/first/testall".into(), 52.28);
        c.write(&run, "k").unwrap();
        let back = EvalCache::read(&run, "k");
        assert_eq!(back, c);
        for (a, b) in back.boundary_rms["testall"]
            .iter()
            .zip(&c.boundary_rms["testall"])
        {
            assert_eq!(a.to_bits(), b.to_bits());
        }
        // The file is the flat map every earlier run wrote, so their caches are reused as they are.
        let flat: BTreeMap<String, f64> =
            serde_json::from_slice(&std::fs::read(run.evals("k")).unwrap()).unwrap();
        let keys: Vec<&str> = flat.keys().map(String::as_str).collect();
        assert_eq!(
            keys,
            [
                "boundary_rms/0/testall",
                "boundary_rms/1/testall",
                "k/gaussian/0.1/first/testall"
            ]
        );
        // A list with a gap (a boundary lost) is not trusted: it is measured again.
        let gap: BTreeMap<&str, f64> =
            [("boundary_rms/0/t", 1.0), ("boundary_rms/2/t", 2.0)].into();
        write_atomic(&run.evals("g"), &serde_json::to_vec(&gap).unwrap()).unwrap();
        assert!(EvalCache::read(&run, "g").boundary_rms.is_empty());
        assert_eq!(EvalCache::read(&run, "missing"), EvalCache::default());
    }
}
