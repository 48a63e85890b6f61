//! An adversary who knows the seam (Experiment 7, beyond the paper): L2-bounded projected gradient
//! ascent on the signal crossing boundary 0, with the gradient taken through everything downstream
//! of the injection point, the condition's guard included (`C(x, x + δ)` under conservation).
//!
//! The budget is the paper's noise scale made adversarial: a perturbation δ of sample i may have
//! `‖δ_i‖ ≤ ε_i = σ·‖x_i‖`, the norm of the paper's "adversarial" noise `σ‖x‖x̂` at the same σ, so
//! that the two differ in their direction alone. The attack follows Madry et al.'s L2 PGD (a step
//! of `α = 2.5·ε / steps` along the per-sample normalised gradient, then the projection onto the
//! ball), from a random start in the ball at every restart, keeping per sample the restart that
//! hurts most (a misclassified sample stays misclassified), as AutoAttack's APGD reports its runs.
//!
//! A direction-only variant keeps `‖x + δ‖ = ‖x‖` (what conservation's guard would do to any
//! perturbation anyway): it perturbs the direction of x within the same chord `‖x′ − x‖ ≤ ε`.

use ecnp_core::rng::{SeededRng, seeded};
use rand::Rng;
use tch::{Kind, Tensor};

use crate::error::VisionError;
use crate::model::{BoundaryNet, Condition};
use ecnp_core::noise::BudgetRef;

/// The loss the attack ascends.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum AttackLoss {
    /// The cross-entropy of the true class.
    CrossEntropy,
    /// Carlini–Wagner's margin: the best other logit minus the true one.
    Margin,
}

/// What the perturbed signal may be.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Constraint {
    /// Anywhere in the ball `‖x′ − x‖ ≤ ε`.
    Ball,
    /// On the sphere `‖x′‖ = ‖x‖`, within the same chord `‖x′ − x‖ ≤ ε`.
    Direction,
}

/// The attack's settings.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PgdConfig {
    /// Gradient steps per restart.
    pub steps: usize,
    /// Random starts; each sample keeps its worst.
    pub restarts: usize,
    /// The loss ascended.
    pub loss: AttackLoss,
    /// The set δ is projected onto.
    pub constraint: Constraint,
    /// Seeds the random starts.
    pub seed: u64,
}

impl PgdConfig {
    /// The loss and constraint an attack kind names, with the default steps and restarts (a
    /// transfer attack is the cross-entropy on the ball; the surrogate is its caller's choice).
    pub fn for_kind(kind: ecnp_core::NoiseKind) -> PgdConfig {
        use ecnp_core::NoiseKind;
        let (loss, constraint) = match kind {
            NoiseKind::PgdMargin => (AttackLoss::Margin, Constraint::Ball),
            NoiseKind::PgdDirection => (AttackLoss::CrossEntropy, Constraint::Direction),
            _ => (AttackLoss::CrossEntropy, Constraint::Ball),
        };
        PgdConfig {
            loss,
            constraint,
            ..Default::default()
        }
    }
}

impl Default for PgdConfig {
    /// 20 steps, 1 restart, cross-entropy, the ball.
    fn default() -> Self {
        PgdConfig {
            steps: 20,
            restarts: 1,
            loss: AttackLoss::CrossEntropy,
            constraint: Constraint::Ball,
            seed: 0,
        }
    }
}

/// Per-sample L2 norms, kept as a column.
///
/// # Shapes
/// `x`: `[N, d]` → `[N, 1]`
fn norms(x: &Tensor) -> Tensor {
    x.square()
        .sum_dim_intlist([1i64].as_slice(), true, Kind::Float)
        .sqrt()
}

/// The attack's loss per sample (larger is worse for the model).
///
/// # Shapes
/// `logits`: `[N, C]`, `labels`: `[N]` → `[N]`
fn loss_per_sample(logits: &Tensor, labels: &Tensor, loss: AttackLoss) -> Tensor {
    match loss {
        AttackLoss::CrossEntropy => -logits
            .log_softmax(1, Kind::Float)
            .gather(1, &labels.unsqueeze(1), false)
            .squeeze_dim(1),
        AttackLoss::Margin => {
            let true_logit = logits.gather(1, &labels.unsqueeze(1), false);
            // The true class pushed below every other, so the max is over the others.
            let others = logits.scatter_value(1, &labels.unsqueeze(1), f64::NEG_INFINITY);
            (others.amax([1i64].as_slice(), true) - true_logit).squeeze_dim(1)
        }
    }
}

/// Project `y` onto the constraint around the clean `x` with per-sample radius `eps`.
///
/// # Shapes
/// `x`, `y`: `[N, d]`, `eps`: `[N, 1]` → `[N, d]`
fn project(x: &Tensor, y: &Tensor, eps: &Tensor, constraint: Constraint) -> Tensor {
    let into_ball = |y: &Tensor| {
        let d = y - x;
        let n = norms(&d);
        x + &d * (eps / n.clamp_min(1e-12)).clamp_max(1.0)
    };
    match constraint {
        Constraint::Ball => into_ball(y),
        Constraint::Direction => {
            // Onto the sphere of x's norm, then, if the chord exceeds ε, rotate back towards x to
            // the chord ε exactly (the sphere's points within ε of x form a cap): along the great
            // circle from x through y, at the angle θ with 2·‖x‖·sin(θ/2) = ε.
            let r = norms(x);
            let s = y * (&r / norms(y).clamp_min(1e-12));
            let chord = norms(&(&s - x));
            let u = &s
                - x * ((&s * x).sum_dim_intlist([1i64].as_slice(), true, Kind::Float)
                    / r.square().clamp_min(1e-24));
            let u = &u / norms(&u).clamp_min(1e-12);
            let theta = (eps / (&r * 2.0).clamp_min(1e-12)).clamp_max(1.0).asin() * 2.0;
            let cap = x * theta.cos() + &u * &r * theta.sin();
            s.where_self(&chord.le_tensor(eps), &cap)
        }
    }
}

/// The signal crossing boundary 0 of `net` under `condition` for `features` (after the
/// condition's entry operator: what noise, and the attack, act on).
///
/// # Shapes
/// `features`: `[N, …]` → `[N, d]`
pub fn boundary_signal(
    net: &dyn BoundaryNet,
    condition: &Condition,
    features: &Tensor,
) -> Result<Tensor, VisionError> {
    let _g = tch::no_grad_guard();
    let mut x0 = None;
    net.tail(features, condition, false, &mut |k, x| {
        if k == 0 {
            x0 = Some(x.detach());
        }
        Ok(None)
    })?;
    Ok(x0.expect("every net has boundary 0"))
}

/// The logits with `x_adv` crossing boundary 0 in place of the clean signal (the condition's
/// `after_noise` guard applied to it, as to any noise).
pub(crate) fn logits_with(
    net: &dyn BoundaryNet,
    condition: &Condition,
    features: &Tensor,
    x_adv: &Tensor,
) -> Result<Tensor, VisionError> {
    let out = net.tail(features, condition, false, &mut |k, _| {
        Ok((k == 0).then(|| x_adv.shallow_clone()))
    })?;
    Ok(out.logits)
}

/// A uniform draw from each sample's ball of radius `eps` (random direction, radius `ε·U^(1/d)`),
/// from the core's seeded generator, so that a run repeats bit for bit.
fn random_start(x: &Tensor, eps: &Tensor, rng: &mut SeededRng) -> Tensor {
    let (n, d) = (x.size()[0], x.size()[1]);
    let gauss: Vec<f32> = (0..n * d)
        .map(|_| {
            // Box–Muller from two uniforms in (0, 1].
            let (u1, u2) = (1.0 - rng.random::<f64>(), rng.random::<f64>());
            ((-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()) as f32
        })
        .collect();
    let radius: Vec<f32> = (0..n)
        .map(|_| rng.random::<f64>().powf(1.0 / d as f64) as f32)
        .collect();
    let g = Tensor::from_slice(&gauss)
        .view([n, d])
        .to_device(x.device());
    let r = Tensor::from_slice(&radius)
        .view([n, 1])
        .to_device(x.device());
    x + &g / norms(&g).clamp_min(1e-12) * eps * r
}

/// The strongest perturbed boundary-0 signal the attack finds for each sample within
/// `‖x′ − x‖ ≤ σ‖x‖` (and `‖x′‖ = ‖x‖` for [`Constraint::Direction`]).
///
/// # Shapes
/// `features`: `[N, …]`, `labels`: `[N]` → `[N, d]`
pub fn pgd(
    net: &dyn BoundaryNet,
    condition: &Condition,
    features: &Tensor,
    labels: &Tensor,
    sigma: f64,
    cfg: &PgdConfig,
) -> Result<Tensor, VisionError> {
    pgd_budget(
        net,
        condition,
        features,
        labels,
        sigma,
        BudgetRef::Signal,
        cfg,
    )
}

/// [`pgd`] with its budget `σ·‖r‖` measured on the reference `budget` names ([`reference_norms`]).
/// The signal's and the centred budgets perturb the boundary-0 signal and return it; the upstream
/// budget perturbs the upstream module's raw output and returns that (flattened): score either
/// with [`logits_of`].
pub fn pgd_budget(
    net: &dyn BoundaryNet,
    condition: &Condition,
    features: &Tensor,
    labels: &Tensor,
    sigma: f64,
    budget: BudgetRef,
    cfg: &PgdConfig,
) -> Result<Tensor, VisionError> {
    pgd_following(
        net, condition, condition, features, labels, sigma, budget, cfg,
    )
}

/// The attack of [`pgd_budget`] whose gradient follows the computation of `followed` (the model's
/// own condition, or the baseline for the transfer attack), from the signal `condition` puts at
/// boundary 0. The upstream budget's δ lands on the upstream module's raw output `f` itself
/// (flattened, `‖δ‖ ≤ σ‖f‖`) before the entry operator, so every guard meets the same tensor
/// perturbed by the same budget; the others perturb the boundary-0 signal.
#[allow(clippy::too_many_arguments)]
fn pgd_following(
    net: &dyn BoundaryNet,
    condition: &Condition,
    followed: &Condition,
    features: &Tensor,
    labels: &Tensor,
    sigma: f64,
    budget: BudgetRef,
    cfg: &PgdConfig,
) -> Result<Tensor, VisionError> {
    if budget == BudgetRef::Upstream {
        let f = features.flatten(1, -1).detach();
        let eps = norms(&f) * sigma;
        return pgd_within(&f, labels, &eps, cfg, &mut |y| {
            logits_from_upstream(net, followed, features, y)
        });
    }
    let x = boundary_signal(net, condition, features)?;
    let eps = reference_norms(features, &x, budget) * sigma;
    pgd_within(&x, labels, &eps, cfg, &mut |y| {
        logits_with(net, followed, features, y)
    })
}

/// The logits with `f_adv` (flattened, `[N, d_f]`) in place of the upstream module's output:
/// the condition's whole tail, its entry operator included, runs on it.
fn logits_from_upstream(
    net: &dyn BoundaryNet,
    condition: &Condition,
    features: &Tensor,
    f_adv: &Tensor,
) -> Result<Tensor, VisionError> {
    Ok(net
        .tail(
            &f_adv.view(features.size().as_slice()),
            condition,
            false,
            &mut |_, _| Ok(None),
        )?
        .logits)
}

/// The logits of an attack's result under `condition`: `adv` is the perturbed boundary-0 signal,
/// or for the upstream budget the perturbed upstream output ([`pgd_budget`]).
pub fn logits_of(
    net: &dyn BoundaryNet,
    condition: &Condition,
    features: &Tensor,
    adv: &Tensor,
    budget: BudgetRef,
) -> Result<Tensor, VisionError> {
    if budget == BudgetRef::Upstream {
        logits_from_upstream(net, condition, features, adv)
    } else {
        logits_with(net, condition, features, adv)
    }
}

/// Per sample, the norm of what a budget is measured against (`[N, 1]`): the boundary-0 signal
/// `x` itself, the upstream module's raw output `features` (flattened: there the upstream
/// budget's perturbation lands), or `x` less its per-sample mean.
///
/// # Shapes
/// `features`: `[N, …]`, `x`: `[N, d]` → `[N, 1]`
pub fn reference_norms(features: &Tensor, x: &Tensor, budget: BudgetRef) -> Tensor {
    let _g = tch::no_grad_guard();
    match budget {
        BudgetRef::Signal => norms(x),
        BudgetRef::Upstream => norms(&features.flatten(1, -1)),
        BudgetRef::Centred => norms(&(x - x.mean_dim([1i64].as_slice(), true, Kind::Float))),
    }
}

/// [`pgd`] crafted on a surrogate: the same weights run as the baseline (no entry operator, no
/// guard, no per-block operator), from the model's own boundary-0 signal. Scored on the model as
/// it is ([`logits_with`] under `condition`), it is the transfer attack that shows whether the
/// guard's gradient, not the guard, stops the white-box attack.
///
/// # Shapes
/// `features`: `[N, …]`, `labels`: `[N]` → `[N, d]`
pub fn pgd_transfer(
    net: &dyn BoundaryNet,
    condition: &Condition,
    features: &Tensor,
    labels: &Tensor,
    sigma: f64,
    cfg: &PgdConfig,
) -> Result<Tensor, VisionError> {
    pgd_transfer_budget(
        net,
        condition,
        features,
        labels,
        sigma,
        BudgetRef::Signal,
        cfg,
    )
}

/// [`pgd_transfer`] with its budget measured on the reference `budget` names.
pub fn pgd_transfer_budget(
    net: &dyn BoundaryNet,
    condition: &Condition,
    features: &Tensor,
    labels: &Tensor,
    sigma: f64,
    budget: BudgetRef,
    cfg: &PgdConfig,
) -> Result<Tensor, VisionError> {
    pgd_following(
        net,
        condition,
        &Condition::Baseline,
        features,
        labels,
        sigma,
        budget,
        cfg,
    )
}

/// What a gradient attack needs of the scores `logits` returned for a signal that requires a
/// gradient: `[n, classes]` floating-point scores that still require one (a `.detach()`, an integer
/// output or a non-differentiable op inside the map cuts the gradient, and libtorch's backward
/// pass through such a graph is not something to attempt).
fn check_differentiable(scores: &Tensor, n: i64) -> Result<(), VisionError> {
    let why = if !scores.is_floating_point() {
        format!(
            "the scores are {:?}, not floating point: no gradient flows through an integer output",
            scores.kind()
        )
    } else if !scores.requires_grad() {
        "the scores do not depend differentiably on the signal at the seam (a .detach(), a no-grad block or a non-differentiable op inside the downstream module): use a noise kind instead of an attack".into()
    } else if scores.dim() != 2 || scores.size()[0] != n {
        format!(
            "the scores have shape {:?}; an attack on a classifier needs [{n}, classes]",
            scores.size()
        )
    } else {
        return Ok(());
    };
    Err(VisionError::NoGradient { why })
}

/// L2 PGD around the clean signal `x` against `logits`, the map from a signal at the seam to the
/// scores (everything downstream, the guard included): per sample the worst signal within
/// `‖x′ − x‖ ≤ σ‖x‖` over the restarts, by the attack's own loss. The map is any differentiable
/// function, so a trained model's tail and a user's TorchScript module are attacked alike.
///
/// # Shapes
/// `x`: `[N, d]`, `labels`: `[N]`, `logits(x′)`: `[N, d]` → `[N, C]`; returns `[N, d]`
pub fn pgd_on(
    x: &Tensor,
    labels: &Tensor,
    sigma: f64,
    cfg: &PgdConfig,
    logits: &mut dyn FnMut(&Tensor) -> Result<Tensor, VisionError>,
) -> Result<Tensor, VisionError> {
    if sigma == 0.0 || cfg.steps == 0 {
        return Ok(x.shallow_clone());
    }
    pgd_within(x, labels, &(norms(x) * sigma), cfg, logits)
}

/// [`pgd_on`] with the per-sample budget `eps` (`[N, 1]`) given instead of `σ·‖x‖`: an attack
/// whose budget is measured against another tensor than the signal it perturbs (the upstream
/// module's raw output, the centred signal; [`ecnp_core::noise::BudgetRef`]).
pub fn pgd_within(
    x: &Tensor,
    labels: &Tensor,
    eps: &Tensor,
    cfg: &PgdConfig,
    logits: &mut dyn FnMut(&Tensor) -> Result<Tensor, VisionError>,
) -> Result<Tensor, VisionError> {
    if cfg.steps == 0 {
        return Ok(x.shallow_clone());
    }
    // Class indices of any integer type (a user's uint8 labels) index as int64.
    let labels = &labels.to_kind(Kind::Int64);
    let eps = eps.shallow_clone();
    let alpha = &eps * (2.5 / cfg.steps as f64);
    let mut rng = seeded(cfg.seed);
    // Per sample: the worst signal so far, whether it fools the model, and its loss.
    let mut best = x.shallow_clone();
    let mut best_loss = Tensor::full([x.size()[0]], f64::NEG_INFINITY, (Kind::Float, x.device()));
    let mut best_fooled = Tensor::zeros([x.size()[0]], (Kind::Bool, x.device()));
    for _ in 0..cfg.restarts.max(1) {
        let mut y = project(x, &random_start(x, &eps, &mut rng), &eps, cfg.constraint);
        for _ in 0..cfg.steps {
            let leaf = y.detach().set_requires_grad(true);
            let scores = logits(&leaf)?;
            check_differentiable(&scores, x.size()[0])?;
            let loss = loss_per_sample(&scores, labels, cfg.loss).sum(Kind::Float);
            let grad = Tensor::run_backward(&[loss], &[&leaf], false, false).remove(0);
            if !grad.defined() {
                return Err(VisionError::NoGradient { why: "the gradient at the seam came back undefined (the scores do not depend on the signal)".into() });
            }
            let _g = tch::no_grad_guard();
            let step = &grad / norms(&grad).clamp_min(1e-12) * &alpha;
            y = project(x, &(leaf.detach() + step), &eps, cfg.constraint);
        }
        let _g = tch::no_grad_guard();
        let scores = logits(&y)?;
        let loss = loss_per_sample(&scores, labels, cfg.loss);
        let fooled = scores.argmax(1, false).ne_tensor(labels);
        // A fooled sample beats an unfooled one; between equals, the higher loss.
        let better = fooled.logical_and(&best_fooled.logical_not()).logical_or(
            &fooled
                .eq_tensor(&best_fooled)
                .logical_and(&loss.gt_tensor(&best_loss)),
        );
        best = y.where_self(&better.unsqueeze(1), &best);
        best_loss = loss.where_self(&better, &best_loss);
        best_fooled = best_fooled.logical_or(&fooled);
    }
    Ok(best)
}

/// Top-1 accuracy (%) with `x_adv` crossing boundary 0.
///
/// # Shapes
/// `features`: `[N, …]`, `labels`: `[N]`, `x_adv`: `[N, d]`
pub fn accuracy_with(
    net: &dyn BoundaryNet,
    condition: &Condition,
    features: &Tensor,
    labels: &Tensor,
    x_adv: &Tensor,
) -> Result<f64, VisionError> {
    let _g = tch::no_grad_guard();
    let logits = logits_with(net, condition, features, x_adv)?;
    Ok(logits
        .argmax(1, false)
        .eq_tensor(labels)
        .to_kind(Kind::Double)
        .mean(Kind::Double)
        .double_value(&[])
        * 100.0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::{Arch, InitScheme, PipelineConfig};
    use tch::{Device, nn};

    /// A small trained-enough pipeline: random weights are fine for the attack's invariants, and
    /// the labels are the model's own clean predictions, so the clean accuracy is 100 %.
    fn setup(seed: i64) -> (nn::VarStore, Box<dyn BoundaryNet>, Tensor, Tensor) {
        let _rng = crate::model::init::seed_global_generator(seed);
        let vs = nn::VarStore::new(Device::Cpu);
        let net =
            Arch::Pipeline(PipelineConfig::plain(3, 16)).init(&vs.root(), InitScheme::Pytorch);
        let images = Tensor::randn([64, 3, 32, 32], (Kind::Float, Device::Cpu));
        let features = tch::no_grad(|| net.features(&images, &Condition::Baseline, false));
        let labels = tch::no_grad(|| {
            net.forward(&images, &Condition::Baseline, false)
                .unwrap()
                .logits
                .argmax(1, false)
        });
        (vs, net, features, labels)
    }

    #[test]
    fn the_attack_stays_within_its_budget_on_the_ball_and_on_the_sphere() {
        let (_vs, net, f, y) = setup(11);
        for cond in [Condition::Baseline, Condition::Conservation { e0: 16.0 }] {
            let x = boundary_signal(net.as_ref(), &cond, &f).unwrap();
            for constraint in [Constraint::Ball, Constraint::Direction] {
                let cfg = PgdConfig {
                    constraint,
                    steps: 10,
                    ..Default::default()
                };
                let adv = pgd(net.as_ref(), &cond, &f, &y, 0.5, &cfg).unwrap();
                let dist = norms(&(&adv - &x)) / norms(&x);
                // Rounding of an f32 norm: a few ulps of 1 on the ratio.
                assert!(
                    dist.max().double_value(&[]) <= 0.5 + 1e-5,
                    "{cond:?} {constraint:?}"
                );
                if constraint == Constraint::Direction {
                    let r = (norms(&adv) / norms(&x) - 1.0)
                        .abs()
                        .max()
                        .double_value(&[]);
                    assert!(r < 1e-5, "the direction-only attack keeps ‖x‖: {r}");
                }
            }
        }
    }

    #[test]
    fn accuracy_falls_with_the_budget_and_the_steps_and_beats_random_noise_of_the_same_energy() {
        let (_vs, net, f, y) = setup(12);
        let cond = Condition::Baseline;
        let x = boundary_signal(net.as_ref(), &cond, &f).unwrap();
        assert_eq!(
            accuracy_with(net.as_ref(), &cond, &f, &y, &x).unwrap(),
            100.0,
            "labels are the clean predictions"
        );
        let acc = |sigma: f64, steps: usize| {
            let adv = pgd(
                net.as_ref(),
                &cond,
                &f,
                &y,
                sigma,
                &PgdConfig {
                    steps,
                    ..Default::default()
                },
            )
            .unwrap();
            accuracy_with(net.as_ref(), &cond, &f, &y, &adv).unwrap()
        };
        let by_budget: Vec<f64> = [0.0, 0.05, 0.2, 1.0, 4.0]
            .iter()
            .map(|s| acc(*s, 20))
            .collect();
        assert!(
            by_budget.windows(2).all(|w| w[1] <= w[0]),
            "monotone in ε: {by_budget:?}"
        );
        assert!(
            by_budget[4] < 2.0,
            "a budget of 4‖x‖ fools all but at most one of 64 samples: {by_budget:?}"
        );
        let by_steps: Vec<f64> = [1, 5, 20].iter().map(|n| acc(0.2, *n)).collect();
        // One step from a random start may land anywhere; from five on, more steps never help the model.
        assert!(
            by_steps[2] <= by_steps[1],
            "monotone in steps: {by_steps:?}"
        );
        // Random noise of the same energy (a uniform draw on the sphere of radius σ‖x‖) hurts less.
        let mut rng = seeded(9);
        let eps = norms(&x) * 0.2;
        let g = random_start(&x, &eps, &mut rng) - &x;
        let on_sphere = &x + &g / norms(&g) * &eps;
        let random = accuracy_with(net.as_ref(), &cond, &f, &y, &on_sphere).unwrap();
        assert!(
            by_budget[2] <= random,
            "PGD {} vs random {random}",
            by_budget[2]
        );
        // And the margin loss is an attack too.
        let adv = pgd(
            net.as_ref(),
            &cond,
            &f,
            &y,
            0.2,
            &PgdConfig {
                loss: AttackLoss::Margin,
                ..Default::default()
            },
        )
        .unwrap();
        assert!(accuracy_with(net.as_ref(), &cond, &f, &y, &adv).unwrap() <= random);
    }

    #[test]
    fn a_run_repeats_bit_for_bit_and_restarts_never_weaken_it() {
        let (_vs, net, f, y) = setup(13);
        let cond = Condition::Conservation { e0: 16.0 };
        let cfg = PgdConfig {
            steps: 5,
            restarts: 1,
            seed: 3,
            ..Default::default()
        };
        let a = pgd(net.as_ref(), &cond, &f, &y, 0.3, &cfg).unwrap();
        let b = pgd(net.as_ref(), &cond, &f, &y, 0.3, &cfg).unwrap();
        assert!(a.equal(&b));
        let one = accuracy_with(net.as_ref(), &cond, &f, &y, &a).unwrap();
        let three = pgd(
            net.as_ref(),
            &cond,
            &f,
            &y,
            0.3,
            &PgdConfig { restarts: 3, ..cfg },
        )
        .unwrap();
        assert!(
            accuracy_with(net.as_ref(), &cond, &f, &y, &three).unwrap() <= one,
            "the first restart is the same run, the others only add"
        );
    }

    #[test]
    fn the_margin_loss_is_the_best_other_logit_minus_the_true_one() {
        let logits = Tensor::from_slice(&[1.0f32, 3.0, 2.0, 0.5, 0.0, 4.0]).view([2, 3]);
        let labels = Tensor::from_slice(&[1i64, 0]);
        let m: Vec<f32> =
            Vec::try_from(loss_per_sample(&logits, &labels, AttackLoss::Margin)).unwrap();
        assert_eq!(m, [2.0 - 3.0, 4.0 - 0.5]);
    }
}
