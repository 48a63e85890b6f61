//! `ecnp bench --levers`: each lever of [`crate::levers`] measured alone against the step
//! training runs ([`Levers::NONE`]), and where that step spends its time.
//!
//! Two copies of the depth-2 pipeline from the same seed, one with the lever, train on the same
//! batch in alternating turns (A B, then B A, …) so that a machine's drift falls on both equally;
//! each turn times `train_steps` steps and then `eval_batches` evaluation batches. Printed per
//! lever: the ratio lever / none of training and of evaluation throughput, median [min, max] over
//! the pairs, and whether the two copies' variables are still bit-identical after the same steps
//! (then the lever may become the default; otherwise it is a keyed setting with a parity test).
//! A control row first compares the step with itself: its spread is the noise a lever's ratio must
//! clear.

use std::time::Instant;

use tch::{Device, Kind, Tensor, nn};

use crate::error::VisionError;
use crate::levers::Levers;
use crate::model::{BoundaryNet, Condition, InitScheme, MemoryFormat, Pipeline, PipelineConfig};
use crate::optim::Adam;
use crate::train;

type Result<T> = std::result::Result<T, VisionError>;

/// One copy of the benched pipeline with its optimiser.
struct Replica {
    vs: nn::VarStore,
    net: Pipeline,
    opt: Adam,
}

impl Replica {
    /// The pipeline `config` from seed 0, computing with `levers`.
    fn new(device: Device, config: PipelineConfig, levers: Levers) -> Replica {
        let rng = crate::model::init::seed_global_generator(0);
        let vs = nn::VarStore::new(device);
        let mut net = config.init(&vs.root(), InitScheme::Pytorch);
        drop(rng);
        net.set_levers(levers);
        let mut opt = Adam::new(&vs, 1e-3);
        opt.set_levers(levers);
        Replica { vs, net, opt }
    }

    /// Time one training step, split: (forward and loss, backward, optimiser) in seconds.
    fn step(&mut self, x: &Tensor, y: &Tensor) -> Result<[f64; 3]> {
        let t0 = Instant::now();
        let (loss, _) = train::loss(&self.net, &Condition::Baseline, x, y)?;
        // Reading the loss waits for a lazy (CUDA) device; on the CPU it is already computed.
        let _ = loss.double_value(&[]);
        let t1 = Instant::now();
        self.opt.zero_grad();
        loss.backward();
        let t2 = Instant::now();
        self.opt.step();
        let t3 = Instant::now();
        Ok([t1 - t0, t2 - t1, t3 - t2].map(|d| d.as_secs_f64()))
    }

    /// Training and evaluation images per second over one turn.
    fn turn(&mut self, batch: &Batches, steps: usize, eval_batches: usize) -> Result<(f64, f64)> {
        let t0 = Instant::now();
        for _ in 0..steps {
            self.step(&batch.x, &batch.y)?;
        }
        let train_ips = (steps * 256) as f64 / t0.elapsed().as_secs_f64();
        let _g = tch::no_grad_guard();
        let t0 = Instant::now();
        for _ in 0..eval_batches {
            let _ = self
                .net
                .forward(&batch.eval, &Condition::Baseline, false)?
                .logits
                .sum(Kind::Float)
                .double_value(&[]);
        }
        Ok((
            train_ips,
            (eval_batches * 1000) as f64 / t0.elapsed().as_secs_f64(),
        ))
    }

    /// Whether every variable (weights and BatchNorm's running statistics) equals `other`'s bit
    /// for bit.
    fn identical(&self, other: &Replica) -> bool {
        let (a, b) = (self.vs.variables(), other.vs.variables());
        a.len() == b.len() && a.iter().all(|(n, t)| b.get(n).is_some_and(|u| t.equal(u)))
    }
}

/// The benched data: one training batch of 256 and one evaluation batch of 1000.
struct Batches {
    x: Tensor,
    y: Tensor,
    eval: Tensor,
}

/// Where a training step of the depth-2 pipeline (as training runs it) spends its time on the
/// batch `x`, `y`: the median milliseconds of forward and loss, backward, and Adam over `steps`
/// steps after [`WARM`] untimed ones.
pub fn step_split(
    device: Device,
    config: PipelineConfig,
    x: &Tensor,
    y: &Tensor,
    steps: usize,
) -> Result<[f64; 3]> {
    let mut plain = Replica::new(device, config, Levers::NONE);
    for _ in 0..WARM.min(steps) {
        plain.step(x, y)?;
    }
    let split: Vec<[f64; 3]> = (0..steps)
        .map(|_| plain.step(x, y))
        .collect::<Result<_>>()?;
    Ok([0, 1, 2].map(|i| median_min_max(&split.iter().map(|s| s[i] * 1e3).collect::<Vec<_>>()).0))
}

/// Median, min and max of `xs` (not empty).
pub fn median_min_max(xs: &[f64]) -> (f64, f64, f64) {
    let mut s = xs.to_vec();
    s.sort_by(f64::total_cmp);
    let n = s.len();
    let median = if n % 2 == 1 {
        s[n / 2]
    } else {
        (s[n / 2 - 1] + s[n / 2]) / 2.0
    };
    (median, s[0], s[n - 1])
}

/// Untimed steps before timing (fewer when fewer are timed, as in the tests).
const WARM: usize = 3;

/// The name of the control row, which compares the step with itself.
const CONTROL: &str = "none (control)";

/// One lever's measurement: the ratio lever / none of training and of evaluation throughput
/// (median, min, max over the pairs), and whether the two copies stayed bit-identical.
#[derive(Clone, Debug, PartialEq)]
pub struct LeverRow {
    /// The lever's name ([`CONTROL`] for the control row).
    pub name: &'static str,
    /// Training throughput ratio.
    pub train: (f64, f64, f64),
    /// Evaluation throughput ratio.
    pub eval: (f64, f64, f64),
    /// Whether every variable is still bit-identical after the same steps.
    pub identical: bool,
}

/// What `--levers` measured.
#[derive(Clone, Debug, PartialEq)]
pub struct LeverReport {
    /// Device and threads.
    pub device: Device,
    /// Threads libtorch computed on.
    pub threads: i32,
    /// Alternating pairs per lever, steps and evaluation batches per turn.
    pub pairs: usize,
    /// Timed steps per turn.
    pub steps: usize,
    /// Timed evaluation batches per turn.
    pub eval_batches: usize,
    /// The step's median parts, ms: forward and loss, backward, Adam.
    pub step_ms: [f64; 3],
    /// The control row first, then each lever.
    pub rows: Vec<LeverRow>,
}

/// The split of the step training runs, then every lever against it in `pairs` alternating
/// pairs of `steps` steps and `eval_batches` evaluation batches.
pub fn levers(
    device: Device,
    threads: i32,
    pairs: usize,
    steps: usize,
    eval_batches: usize,
) -> Result<LeverReport> {
    if !(pairs >= 1 && steps >= 1 && eval_batches >= 1) {
        return Err(VisionError::Flag {
            flag: "--levers",
            why: "--pairs, --train-steps and --eval-batches must each be at least 1".into(),
        });
    }
    let rng = crate::model::init::seed_global_generator(1);
    let batch = Batches {
        x: Tensor::randn([256, 3, 32, 32], (Kind::Float, device)),
        y: Tensor::randint(10, [256], (Kind::Int64, device)),
        eval: Tensor::randn([1000, 3, 32, 32], (Kind::Float, device)),
    };
    drop(rng);

    // The levers are measured against the step every model before the keyed memory format ran.
    let config = super::pipeline_config(MemoryFormat::Contiguous);
    let step_ms = step_split(device, config, &batch.x, &batch.y, steps)?;

    let mut rows = vec![];
    // First a control that pulls nothing: two identical copies, whose spread is the machine's
    // noise floor for every lever below (its median should be 1 and its copies identical).
    for (name, levers) in std::iter::once((CONTROL, Levers::NONE)).chain(Levers::EACH) {
        let (mut a, mut b) = (
            Replica::new(device, config, Levers::NONE),
            Replica::new(device, config, levers),
        );
        // One untimed turn each: the allocator and the kernels warm, and both copies take the
        // same steps, so that their variables can be compared at the end.
        a.turn(&batch, WARM.min(steps), 1)?;
        b.turn(&batch, WARM.min(steps), 1)?;
        let (mut train, mut eval) = (vec![], vec![]);
        for pair in 0..pairs {
            let (ra, rb) = if pair % 2 == 0 {
                let ra = a.turn(&batch, steps, eval_batches)?;
                (ra, b.turn(&batch, steps, eval_batches)?)
            } else {
                let rb = b.turn(&batch, steps, eval_batches)?;
                (a.turn(&batch, steps, eval_batches)?, rb)
            };
            train.push(rb.0 / ra.0);
            eval.push(rb.1 / ra.1);
        }
        rows.push(LeverRow {
            name,
            train: median_min_max(&train),
            eval: median_min_max(&eval),
            identical: a.identical(&b),
        });
    }
    Ok(LeverReport {
        device,
        threads,
        pairs,
        steps,
        eval_batches,
        step_ms,
        rows,
    })
}

impl LeverReport {
    /// One JSON object.
    pub fn json(&self) -> String {
        let items: Vec<String> = self
            .rows
            .iter()
            .map(|r| {
                format!(
                    "{{\"lever\": \"{}\", \"train_ratio\": [{:.4}, {:.4}, {:.4}], \"eval_ratio\": [{:.4}, {:.4}, {:.4}], \"bit_identical\": {}}}",
                    r.name, r.train.0, r.train.1, r.train.2, r.eval.0, r.eval.1, r.eval.2, r.identical
                )
            })
            .collect();
        let [forward, backward, optimiser] = self.step_ms;
        format!(
            "{{\"threads\": {}, \"device\": \"{:?}\", \"pairs\": {}, \"steps\": {}, \"step_ms\": {{\"forward\": {forward:.2}, \"backward\": {backward:.2}, \"optimiser\": {optimiser:.2}}}, \"levers\": [{}]}}",
            self.threads,
            self.device,
            self.pairs,
            self.steps,
            items.join(", ")
        )
    }

    /// The lines a person reads.
    pub fn text(&self) -> String {
        let [forward, backward, optimiser] = self.step_ms;
        let total = forward + backward + optimiser;
        let mut s = format!(
            "levers: the depth-2 pipeline on {:?}, {} threads, batch 256; {} alternating pairs of {} steps and {} eval batches\n",
            self.device, self.threads, self.pairs, self.steps, self.eval_batches
        );
        s += &format!(
            "  a step (median parts): forward + loss {forward:.1} ms ({:.0}%), backward {backward:.1} ms ({:.0}%), Adam {optimiser:.2} ms ({:.1}%)\n",
            100.0 * forward / total,
            100.0 * backward / total,
            100.0 * optimiser / total
        );
        s += &format!(
            "  {:<15} {:>26} {:>26} {:>14}",
            "lever", "train lever/none", "eval lever/none", "bit-identical"
        );
        for r in &self.rows {
            let f = |(m, lo, hi): (f64, f64, f64)| format!("{m:.3} [{lo:.3}, {hi:.3}]");
            s += &format!(
                "\n  {:<15} {:>26} {:>26} {:>14}",
                r.name,
                f(r.train),
                f(r.eval),
                if r.identical { "yes" } else { "no" }
            );
        }
        s
    }
}

#[cfg(test)]
mod tests {
    use super::median_min_max;

    #[test]
    fn median_of_odd_and_even_counts() {
        assert_eq!(median_min_max(&[3.0, 1.0, 2.0]), (2.0, 1.0, 3.0));
        assert_eq!(median_min_max(&[4.0, 1.0, 2.0, 3.0]), (2.5, 1.0, 4.0));
    }
}
