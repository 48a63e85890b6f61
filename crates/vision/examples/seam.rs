//! A conservation seam in one's own tch pipeline, training-free: two modules trained apart, the
//! budget `E0` calibrated on clean upstream outputs, saved beside the model, loaded at inference,
//! and put between the modules. A gain drift of the upstream module (here ×4, a miscalibrated
//! sensor) then leaves the downstream input untouched, while without the seam it arrives whole.
//!
//! Run it with `cargo run --release -p ecnp-vision --example seam`; `cargo test` runs it too.

use ecnp_vision::seam::{Calibration, SeamGuard, drift};
use tch::nn::{self, Module};
use tch::{Device, Kind, Tensor};

/// What the example measured.
#[derive(Debug)]
struct Measured {
    e0: f64,
    /// Max |Δ| of the downstream output under a ×4 drift, with and without the seam.
    with_seam: f64,
    without_seam: f64,
}

fn run() -> anyhow::Result<Measured> {
    let _rng = ecnp_vision::model::init::seed_global_generator(0);
    let vs = nn::VarStore::new(Device::Cpu);
    // Anyone's two modules: an encoder and a head (untrained here; the seam needs no training).
    let upstream = nn::seq()
        .add(nn::linear(vs.root() / "enc1", 32, 64, Default::default()))
        .add_fn(|x| x.relu())
        .add(nn::linear(vs.root() / "enc2", 64, 16, Default::default()));
    let downstream = nn::linear(vs.root() / "head", 16, 10, Default::default());
    let clean = Tensor::randn([256, 32], (Kind::Float, Device::Cpu));

    // 1. Calibrate on clean upstream outputs, keep the calibration beside the model.
    let calibration = tch::no_grad(|| Calibration::measure(&upstream.forward(&clean)))?;
    let dir = tempfile::tempdir()?;
    let path = dir.path().join("seam-calibration.json");
    calibration.save(&path)?;

    // 2. At inference, load it and put the seam between the modules.
    let seam = SeamGuard::calibrated(&Calibration::load(&path)?);
    let pipeline = |x: &Tensor, gain: f64, guard: SeamGuard| {
        tch::no_grad(|| downstream.forward(&guard.apply(&drift(&upstream.forward(x), gain))))
    };
    let x = Tensor::randn([8, 32], (Kind::Float, Device::Cpu));
    let change = |guard: SeamGuard| {
        (pipeline(&x, 4.0, guard) - pipeline(&x, 1.0, guard))
            .abs()
            .max()
            .double_value(&[])
    };
    Ok(Measured {
        e0: calibration.mean_energy,
        with_seam: change(seam),
        without_seam: change(SeamGuard::Off),
    })
}

fn main() -> anyhow::Result<()> {
    let m = run()?;
    println!(
        "calibrated E0 = {:.3} (mean energy of 256 clean upstream outputs)",
        m.e0
    );
    println!(
        "downstream output change under a x4 upstream gain drift: {:.2e} with the seam, {:.3} without",
        m.with_seam, m.without_seam
    );
    Ok(())
}

#[test]
fn the_seam_absorbs_a_gain_drift() {
    let m = run().unwrap();
    assert!(m.e0 > 0.0);
    assert!(m.with_seam < 1e-4, "{m:?}");
    assert!(m.without_seam > 0.1, "{m:?}");
}
