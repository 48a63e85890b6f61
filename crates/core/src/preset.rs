//! Presets: how far an experiment is scaled down from the paper's protocol. One rule for every engine
//! (vision and robot alike): `paper` is the protocol itself and is never written in a file; `quick` and
//! `smoke` are what an experiment file defines under `[presets.<name>]`, and asking for one a file
//! does not define is an error, never a silent fall-back to the full protocol.

use std::collections::BTreeMap;

use crate::error::CoreError;

crate::closed_set! {
    /// A preset.
    pub enum Preset: "preset" {
        /// For tests: a tiny subset, one epoch; its numbers are noise.
        Smoke => "smoke",
        /// For a laptop: the protocol's grid with shorter training.
        Quick => "quick",
        /// The paper's protocol, unchanged.
        Paper => "paper",
    }
}

impl Preset {
    /// What `experiment` changes under this preset: nothing (`P::default()`) for `paper`, else the
    /// file's `[presets.<name>]`, which must be there.
    pub fn pick<P: Clone + Default>(
        self,
        presets: &BTreeMap<Preset, P>,
        experiment: &str,
    ) -> Result<P, CoreError> {
        match self {
            Preset::Paper => Ok(P::default()),
            p => presets
                .get(&p)
                .cloned()
                .ok_or_else(|| CoreError::MissingPreset {
                    experiment: experiment.into(),
                    preset: p.name(),
                }),
        }
    }

    /// Check the presets a file defines: `paper` is the protocol itself, never a file's section.
    pub fn check_defined<P>(presets: &BTreeMap<Preset, P>) -> Result<(), CoreError> {
        if presets.contains_key(&Preset::Paper) {
            return Err(CoreError::PaperPresetDefined);
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_rule_for_every_engine() {
        let mut presets = BTreeMap::new();
        presets.insert(Preset::Quick, 3u64);
        assert_eq!(Preset::Paper.pick(&presets, "e").unwrap(), 0);
        assert_eq!(Preset::Quick.pick(&presets, "e").unwrap(), 3);
        let err = Preset::Smoke
            .pick(&presets, "exp9")
            .unwrap_err()
            .to_string();
        assert_eq!(
            err,
            "experiment exp9 defines no 'smoke' preset (add [presets.smoke] to its file, or use another preset)"
        );
        assert!(Preset::check_defined(&presets).is_ok());
        presets.insert(Preset::Paper, 1);
        assert!(
            Preset::check_defined(&presets)
                .unwrap_err()
                .to_string()
                .contains("paper is the protocol itself")
        );
    }

    #[test]
    fn names_parse_and_round_trip() {
        for p in Preset::ALL {
            assert_eq!(p.name().parse::<Preset>().unwrap(), p);
            assert_eq!(
                serde_json::to_string(&p).unwrap(),
                format!("\"{}\"", p.name())
            );
        }
        assert_eq!(
            "huge".parse::<Preset>().unwrap_err().to_string(),
            "unknown preset 'huge' (expected one of: smoke, quick, paper)"
        );
    }
}
