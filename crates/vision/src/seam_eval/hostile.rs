//! `ecnp seam eval` against modules and files nobody here wrote: each case that once crashed,
//! panicked or gave a silent number (issue "No crash, no silent number") gives one clear error or
//! the number a direct computation gives on the finite samples; and a property test over shapes,
//! ranks, dtypes and NaN positions that the sweep never panics.

use super::*;
use ecnp_core::NoiseKind;
use tch::CModule;

/// A traced module `f` saved in `dir` as `<name>.pt`, traced on `probe`.
fn module(
    dir: &std::path::Path,
    name: &str,
    probe: &Tensor,
    f: impl Fn(&Tensor) -> Tensor + 'static,
) -> std::path::PathBuf {
    let m = CModule::create_by_tracing(
        name,
        "forward",
        &[probe.shallow_clone()],
        &mut |t: &[Tensor]| vec![f(&t[0])],
    )
    .unwrap();
    let path = dir.join(format!("{name}.pt"));
    m.save(&path).unwrap();
    path
}

fn spec(noise: Vec<NoiseKind>, sigmas: Vec<f64>, non_finite: NonFinite) -> SweepSpec {
    SweepSpec {
        name: "hostile".into(),
        noise,
        sigmas,
        guards: vec![GuardKind::Off],
        snr_matched: vec![false],
        metric: Metric::Accuracy,
        batch: 64,
        seed: 9,
        non_finite,
    }
}

/// Eight features, three classes, a fixed linear map; labels are the clean predictions.
struct Linear {
    w: Tensor,
    b: Tensor,
}

impl Linear {
    fn new(seed: i64) -> Linear {
        let _rng = crate::model::init::seed_global_generator(seed);
        Linear {
            w: Tensor::randn([3, 8], (Kind::Float, Device::Cpu)),
            b: Tensor::randn([3], (Kind::Float, Device::Cpu)) * 0.1,
        }
    }

    fn logits(&self, x: &Tensor) -> Tensor {
        x.matmul(&self.w.tr()) + &self.b
    }

    /// The pair (identity upstream, this downstream with `post` applied to its logits).
    fn pair(
        &self,
        dir: &std::path::Path,
        post: impl Fn(Tensor) -> Tensor + 'static,
    ) -> ScriptedPair {
        let probe = Tensor::zeros([2, 8], (Kind::Float, Device::Cpu));
        let (w, b) = (self.w.shallow_clone(), self.b.shallow_clone());
        let up = module(dir, "up", &probe, |x| x * 1.0);
        let down = module(dir, "down", &probe, move |x| post(x.matmul(&w.tr()) + &b));
        ScriptedPair::load(&up, &down, Device::Cpu).unwrap()
    }

    fn data(&self, n: i64, seed: i64) -> SeamData {
        let _rng = crate::model::init::seed_global_generator(seed);
        let inputs = Tensor::rand([n, 8], (Kind::Float, Device::Cpu)) * 2.0 - 1.0;
        let labels = self.logits(&inputs).argmax(1, false);
        SeamData {
            inputs,
            labels,
            origin: "hostile data".into(),
        }
    }
}

fn err(r: Result<SweepOutcome, VisionError>) -> String {
    r.err().expect("an error, not a number").to_string()
}

#[test]
fn an_attack_through_a_module_without_a_gradient_is_one_error_not_a_crash() {
    // Once a SIGSEGV inside libtorch's backward pass: a .detach() inside the downstream module,
    // or an integer output.
    let lin = Linear::new(31);
    let data = lin.data(200, 1);
    let s = spec(vec![NoiseKind::Pgd], vec![0.1], NonFinite::Error);
    let dir = tempfile::tempdir().unwrap();
    let detached = Linear {
        w: lin.w.shallow_clone(),
        b: lin.b.shallow_clone(),
    }
    .pair(dir.path(), |z| z.detach());
    let e = err(sweep(&detached, &data, None, &s, Device::Cpu, 1));
    assert!(e.ends_with("down.pt: pgd cannot attack it: the scores do not depend differentiably on the signal at the seam (a .detach(), a no-grad block or a non-differentiable op inside the downstream module): use a noise kind instead of an attack"), "{e}");
    let dir = tempfile::tempdir().unwrap();
    let integer = Linear {
        w: lin.w.shallow_clone(),
        b: lin.b.shallow_clone(),
    }
    .pair(dir.path(), |z| (z * 100.0).to_kind(Kind::Int64));
    let e = err(sweep(&integer, &data, None, &s, Device::Cpu, 1));
    assert!(
        e.contains("pgd cannot attack it: the scores are Int64, not floating point"),
        "{e}"
    );
    // The noise kinds still run on it (no gradient needed).
    assert!(
        sweep(
            &integer,
            &data,
            None,
            &spec(vec![NoiseKind::Gaussian], vec![0.1], NonFinite::Error),
            Device::Cpu,
            1
        )
        .is_ok()
    );
}

#[test]
fn uint8_labels_score_as_int64_labels_under_every_attack() {
    // Once a panic in tch's gather (pgd_margin with uint8 labels).
    let lin = Linear::new(32);
    let dir = tempfile::tempdir().unwrap();
    let pair = lin.pair(dir.path(), |z| z);
    let data = lin.data(200, 2);
    let bytes = SeamData {
        inputs: data.inputs.shallow_clone(),
        labels: data.labels.to_kind(Kind::Uint8),
        origin: data.origin.clone(),
    };
    let s = spec(
        vec![
            NoiseKind::Pgd,
            NoiseKind::PgdMargin,
            NoiseKind::PgdDirection,
            NoiseKind::PgdTransfer,
        ],
        vec![0.2],
        NonFinite::Error,
    );
    let (a, b) = (
        sweep(&pair, &data, None, &s, Device::Cpu, 1).unwrap(),
        sweep(&pair, &bytes, None, &s, Device::Cpu, 1).unwrap(),
    );
    let scores = |o: &SweepOutcome| o.result.rows.iter().map(|r| r.accuracy).collect::<Vec<_>>();
    assert_eq!(
        scores(&a),
        scores(&b),
        "the same labels, whatever their integer type"
    );
}

#[test]
fn a_tensor_without_a_sample_dimension_is_named_not_a_panic() {
    // Once an index out of bounds: 0-dimensional inputs or labels.
    let lin = Linear::new(33);
    let dir = tempfile::tempdir().unwrap();
    let pair = lin.pair(dir.path(), |z| z);
    let s = spec(vec![NoiseKind::Gaussian], vec![0.1], NonFinite::Error);
    let scalar = Tensor::from(1.0f32);
    let cases = [
        SeamData {
            inputs: scalar.shallow_clone(),
            labels: Tensor::from_slice(&[0i64]),
            origin: "scalar inputs".into(),
        },
        SeamData {
            inputs: Tensor::zeros([1, 8], (Kind::Float, Device::Cpu)),
            labels: Tensor::from(0i64),
            origin: "scalar labels".into(),
        },
    ];
    for d in &cases {
        let e = err(sweep(&pair, d, None, &s, Device::Cpu, 1));
        assert!(
            e.starts_with(&format!("{}: inputs [", d.origin))
                && e.ends_with("each needs a sample dimension [N, …]"),
            "{e}"
        );
    }
    // The same from a file, named by the file.
    let path = dir.path().join("scalar.safetensors");
    Tensor::write_safetensors(
        &[("inputs", &scalar), ("labels", &Tensor::from(0i64))],
        &path,
    )
    .unwrap();
    let e = SeamData::from_safetensors(&path).err().unwrap().to_string();
    assert!(
        e.ends_with(
            "inputs is a 0-dimensional tensor (one number); it must be [N, …], one entry per sample"
        ),
        "{e}"
    );
    // Inputs that hold NaN are refused where they enter, with the count.
    let mut nan = lin.data(50, 3);
    nan.inputs = nan
        .inputs
        .index_fill(0, &Tensor::from_slice(&[4i64, 9]), f64::NAN);
    let e = err(sweep(&pair, &nan, None, &s, Device::Cpu, 1));
    assert!(e.ends_with("2 of 50 inputs hold NaN or ±inf (the first: sample 4); the seam is evaluated on finite inputs only"), "{e}");
}

/// The upstream module returns NaN for the samples whose first feature is negative.
fn nan_upstream(dir: &std::path::Path, lin: &Linear) -> ScriptedPair {
    let probe = Tensor::zeros([2, 8], (Kind::Float, Device::Cpu));
    let (w, b) = (lin.w.shallow_clone(), lin.b.shallow_clone());
    let nan = Tensor::full([1], f64::NAN, (Kind::Float, Device::Cpu));
    let up = module(dir, "nan_up", &probe, move |x| {
        x.where_self(&x.select(1, 0).ge(0.0).unsqueeze(1), &nan)
    });
    let down = module(dir, "down", &probe, move |x| x.matmul(&w.tr()) + &b);
    ScriptedPair::load(&up, &down, Device::Cpu).unwrap()
}

#[test]
fn an_upstream_nan_is_an_error_or_a_wrong_prediction_never_a_score() {
    // Once scored as a prediction: clean accuracy 95.3 % where the finite samples alone score 100 %.
    let lin = Linear::new(34);
    let dir = tempfile::tempdir().unwrap();
    let pair = nan_upstream(dir.path(), &lin);
    let data = lin.data(300, 4);
    let negative: i64 = data
        .inputs
        .select(1, 0)
        .lt(0.0)
        .sum(Kind::Int64)
        .int64_value(&[]);
    assert!(negative > 100 && negative < 200);
    let e = err(sweep(
        &pair,
        &data,
        None,
        &spec(vec![NoiseKind::Gaussian], vec![0.1], NonFinite::Error),
        Device::Cpu,
        1,
    ));
    assert!(
        e.starts_with(&format!(
            "{}: returned NaN or ±inf for {negative} of 300 samples",
            pair.names.0
        )) && e.contains("on the clean inputs"),
        "{e}"
    );
    let out = sweep(
        &pair,
        &data,
        None,
        &spec(
            vec![NoiseKind::Gaussian, NoiseKind::Pgd],
            vec![0.1],
            NonFinite::Wrong,
        ),
        Device::Cpu,
        1,
    )
    .unwrap();
    let clean = &out.result.rows[0];
    // The labels are the clean predictions: every finite sample is right, every NaN one wrong.
    assert_eq!(clean.accuracy, 100.0 * (300 - negative) as f64 / 300.0);
    assert_eq!(clean.non_finite, Some(negative as u64));
    assert!(
        out.result.rows.iter().all(
            |r| r.non_finite.unwrap() >= negative as u64 && r.accuracy <= clean.accuracy + 1e-9
        ),
        "{:?}",
        out.result.rows
    );
    // The calibration comes from the finite samples only (the same tensor measured directly).
    let finite = data.inputs.index_select(
        0,
        &data.inputs.select(1, 0).ge(0.0).nonzero().squeeze_dim(1),
    );
    assert_eq!(
        Calibration {
            seam: None,
            ..out.calibration
        },
        Calibration::measure(&finite).unwrap()
    );
}

#[test]
fn a_downstream_nan_under_noise_is_an_error_or_a_wrong_prediction_never_a_score() {
    // Once scored: 47.3 %, and "every score is finite" could not see it.
    let lin = Linear::new(35);
    let dir = tempfile::tempdir().unwrap();
    let nan = Tensor::full([1], f64::NAN, (Kind::Float, Device::Cpu));
    // NaN logits for any sample with a feature beyond ±1.5: never on the clean inputs (uniform in
    // [−1, 1]), often under Gaussian noise of σ = 1.
    let pair = lin.pair(dir.path(), move |z| z);
    let probe = Tensor::zeros([2, 8], (Kind::Float, Device::Cpu));
    let (w, b) = (lin.w.shallow_clone(), lin.b.shallow_clone());
    let down = module(dir.path(), "nan_down", &probe, move |x| {
        (x.matmul(&w.tr()) + &b).where_self(&x.abs().amax([1i64].as_slice(), true).le(1.5), &nan)
    });
    let pair = ScriptedPair::load(std::path::Path::new(&pair.names.0), &down, Device::Cpu).unwrap();
    let data = lin.data(400, 5);
    let e = err(sweep(
        &pair,
        &data,
        None,
        &spec(vec![NoiseKind::Gaussian], vec![1.0], NonFinite::Error),
        Device::Cpu,
        1,
    ));
    assert!(
        e.starts_with(&format!("{}: returned NaN or ±inf for ", down.display()))
            && e.contains("behind the off guard under hostile/gaussian/1/first"),
        "{e}"
    );
    let out = sweep(
        &pair,
        &data,
        None,
        &spec(vec![NoiseKind::Gaussian], vec![1.0], NonFinite::Wrong),
        Device::Cpu,
        1,
    )
    .unwrap();
    let (clean, noisy) = (&out.result.rows[0], &out.result.rows[1]);
    assert_eq!((clean.accuracy, clean.non_finite), (100.0, Some(0)));
    let k = noisy.non_finite.unwrap();
    assert!(k > 100, "σ = 1 pushes many samples beyond ±1.5: {k}");
    // Scored directly: the noisy signals' right predictions among the samples with finite logits
    // (the noise drawn again from the cell's own seed, as the sweep draws it).
    let cell = Cell {
        noise: NoiseKind::Gaussian,
        sigma: 1.0,
        boundaries: Boundaries::First,
        snr_matched: false,
        budget: ecnp_core::noise::BudgetRef::Signal,
    };
    let mut inj = Injector::new(&cell, None, derive_seed(9, &cell.label("hostile"))).unwrap();
    let (mut right, mut bad) = (0i64, 0i64);
    for (x, y) in crate::eval::batches(&data.inputs, &data.labels, 64) {
        let x = inj.inject(0, &x).unwrap().unwrap();
        let beyond = x.abs().amax([1i64].as_slice(), false).gt(1.5);
        bad += beyond.sum(Kind::Int64).int64_value(&[]);
        right += lin
            .logits(&x)
            .argmax(1, false)
            .eq_tensor(&y)
            .logical_and(&beyond.logical_not())
            .sum(Kind::Int64)
            .int64_value(&[]);
    }
    assert_eq!(k, bad as u64);
    assert_eq!(noisy.accuracy, 100.0 * right as f64 / 400.0);
}

#[test]
fn an_attack_is_never_weaker_than_random_noise_of_its_energy_per_sample() {
    // Once 24.6 % under cross-entropy PGD against 23.8 % under random noise of the same energy at
    // σ = 1e15: the attack now keeps, per sample, the worse of itself and that random draw.
    let lin = Linear::new(36);
    let dir = tempfile::tempdir().unwrap();
    let pair = lin.pair(dir.path(), |z| z);
    let data = lin.data(500, 6);
    let kinds = vec![
        NoiseKind::GaussianEnergy,
        NoiseKind::Pgd,
        NoiseKind::PgdMargin,
        NoiseKind::PgdDirection,
        NoiseKind::PgdTransfer,
    ];
    let s = SweepSpec {
        guards: vec![
            GuardKind::Off,
            GuardKind::Conservation,
            GuardKind::Layernorm,
        ],
        ..spec(kinds, vec![0.05, 0.5, 1e15], NonFinite::Error)
    };
    let out = sweep(&pair, &data, None, &s, Device::Cpu, 1).unwrap();
    for r in out
        .result
        .rows
        .iter()
        .filter(|r| r.noise.name().starts_with("pgd") && r.level > 0.0)
    {
        let random = out
            .result
            .rows
            .iter()
            .find(|x| {
                x.condition == r.condition
                    && x.level == r.level
                    && x.noise.name() == "gaussian_energy"
            })
            .unwrap();
        assert!(
            r.accuracy <= random.accuracy,
            "{} {} at σ {}: {} against random {}",
            r.condition,
            r.noise,
            r.level,
            r.accuracy,
            random.accuracy
        );
    }
}

#[test]
fn wrong_is_refused_for_a_regression_and_a_bad_policy_name_is_named() {
    let s = SweepSpec {
        metric: Metric::Mse,
        ..spec(vec![NoiseKind::Gaussian], vec![0.1], NonFinite::Wrong)
    };
    assert!(s.check().unwrap_err().to_string().starts_with("--non-finite: wrong counts a sample as a wrong prediction, which --metric mse has no notion of"));
    assert!(
        "maybe"
            .parse::<NonFinite>()
            .unwrap_err()
            .to_string()
            .contains("expected one of: error, wrong")
    );
}

mod property {
    use super::*;
    use proptest::prelude::*;

    /// A sweep of `data` through `pair` either gives an error or rows whose every score equals the
    /// direct computation on the samples, the non-finite ones counted wrong.
    fn direct_accuracy(lin: &Linear, data: &SeamData, bad: &Tensor) -> f64 {
        let right = lin
            .logits(&data.inputs.to_kind(Kind::Float))
            .argmax(1, false)
            .eq_tensor(&data.labels.to_kind(Kind::Int64))
            .logical_and(&bad.logical_not());
        100.0
            * right
                .to_kind(Kind::Double)
                .mean(Kind::Double)
                .double_value(&[])
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: 24, ..ProptestConfig::default() })]

        /// Shapes, ranks, dtypes and NaN positions of the inputs and labels: never a panic, and
        /// a clean score that is the direct computation's.
        #[test]
        fn the_sweep_never_panics_and_scores_what_a_direct_computation_gives(
            n in 0i64..40,
            rank in 0usize..3,
            label_kind in 0usize..4,
            nan_at in proptest::collection::vec(0i64..40, 0..4),
            wrong in any::<bool>(),
            upstream_nan in any::<bool>(),
        ) {
            let lin = Linear::new(37);
            let dir = tempfile::tempdir().unwrap();
            let pair = if upstream_nan { nan_upstream(dir.path(), &lin) } else { lin.pair(dir.path(), |z| z) };
            let base = lin.data(n.max(1), 7);
            let mut inputs = base.inputs.narrow(0, 0, n.min(base.len()));
            for &i in nan_at.iter().filter(|i| **i < n) {
                inputs = inputs.index_fill(0, &Tensor::from_slice(&[i]), f64::NAN);
            }
            let inputs = match rank { 0 => Tensor::from(1.0f32), 1 => inputs.flatten(0, -1), _ => inputs };
            let kinds = [Kind::Int64, Kind::Uint8, Kind::Int, Kind::Float];
            let labels = base.labels.narrow(0, 0, n.min(base.len())).to_kind(kinds[label_kind]);
            let data = SeamData { inputs, labels, origin: "property".into() };
            let policy = if wrong { NonFinite::Wrong } else { NonFinite::Error };
            let s = spec(vec![NoiseKind::Gaussian, NoiseKind::Pgd], vec![0.1], policy);
            let outcome = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| sweep(&pair, &data, None, &s, Device::Cpu, 1)));
            prop_assert!(outcome.is_ok(), "the sweep panicked");
            if let Ok(Ok(out)) = outcome {
                // Only rank-2 float inputs with integer labels and finite values (or NaN counted
                // wrong) can get here; the clean cell is then the direct computation.
                prop_assert_eq!(rank, 2);
                prop_assert!(label_kind < 3);
                let bad = if upstream_nan { data.inputs.select(1, 0).lt(0.0) } else { data.inputs.select(1, 0).isnan() };
                let want = direct_accuracy(&lin, &data, &bad);
                prop_assert!((out.result.rows[0].accuracy - want).abs() < 1e-9, "{} vs {}", out.result.rows[0].accuracy, want);
            }
        }
    }
}

#[test]
fn a_calibration_is_used_only_at_the_seam_it_was_measured_at() {
    let lin = Linear::new(38);
    let dir = tempfile::tempdir().unwrap();
    let pair = lin.pair(dir.path(), |z| z);
    let data = lin.data(100, 8);
    let s = SweepSpec {
        guards: vec![GuardKind::Conservation],
        ..spec(vec![NoiseKind::Gaussian], vec![0.1], NonFinite::Error)
    };
    let first = sweep(&pair, &data, None, &s, Device::Cpu, 1).unwrap();
    let file = dir.path().join("seam.calibration.json");
    first.calibration.save(&file).unwrap();
    let own = first.calibration.seam.clone().unwrap();
    assert_eq!(own.shape, [8]);
    assert_eq!(own.upstream_sha256, pair.upstream_sha256);
    // At its own seam it is taken, and gives the same numbers.
    let again = sweep(
        &pair,
        &data,
        Some((Calibration::load(&file).unwrap(), file.as_path())),
        &s,
        Device::Cpu,
        1,
    )
    .unwrap();
    assert_eq!(again.result.rows, first.result.rows);
    // Behind another upstream module (the same shape, other weights) it is refused, by file.
    let other_dir = tempfile::tempdir().unwrap();
    let probe = Tensor::zeros([2, 8], (Kind::Float, Device::Cpu));
    let doubled = module(other_dir.path(), "up", &probe, |x| x * 2.0);
    let other =
        ScriptedPair::load(&doubled, std::path::Path::new(&pair.names.1), Device::Cpu).unwrap();
    let e = err(sweep(
        &other,
        &data,
        Some((Calibration::load(&file).unwrap(), file.as_path())),
        &s,
        Device::Cpu,
        1,
    ));
    assert!(
        e.starts_with(&format!(
            "{}: was measured on the outputs of another upstream module (SHA-256 ",
            file.display()
        )),
        "{e}"
    );
    // At a seam of another shape, and without a seam named at all, likewise.
    let wide = Calibration {
        seam: Some(crate::seam::SeamIdentity {
            shape: vec![4, 2],
            ..own.clone()
        }),
        ..first.calibration.clone()
    };
    let e = err(sweep(
        &pair,
        &data,
        Some((wide, file.as_path())),
        &s,
        Device::Cpu,
        1,
    ));
    assert!(
        e.ends_with(
            "was measured at a seam of [4, 2] per sample; this seam's upstream outputs are [8]"
        ),
        "{e}"
    );
    let anonymous = Calibration {
        seam: None,
        ..first.calibration.clone()
    };
    let e = err(sweep(
        &pair,
        &data,
        Some((anonymous, file.as_path())),
        &s,
        Device::Cpu,
        1,
    ));
    assert!(e.contains("names no seam it was measured at"), "{e}");
}
