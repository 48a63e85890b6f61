//! The 9-phase pick-and-place sequencer with grasp verification and bounded retry.
//!
//! | # | phase | what happens |
//! |---|---|---|
//! | 1 | `home` | start at the home keyframe, gripper open; ask upstream for the target |
//! | 2 | `pre_grasp` | Cartesian line to the pre-grasp pose above the target |
//! | 3 | `descend` | straight down to the grasp pose |
//! | 4 | `close` | close the gripper |
//! | 5 | `test_lift` | lift a little; **verify** the cube rose with the hand and both fingers touch it |
//! | 6 | `lift` | lift to carrying height; **verify** the cube's height and its pose between the pads |
//! | 7 | `transport` | carry it to the place position |
//! | 8 | `place` | lower it to the table and open |
//! | 9 | `retreat` | move up and away |
//!
//! A failed verification (or a plan that is unreachable or collides) opens the gripper, backs off
//! to the approach height and starts again from phase 2 with a fresh target from upstream, at most
//! `max_attempts` times in all. The trial's success is the sequencer's own verified grasp: the
//! post-lift check of phase 6. Placing is carried out and reported, not counted.
//!
//! The sequencer knows nothing of noise or seams: it asks an `upstream` function for the target
//! position and acts on what it gets.

use std::time::Instant;

use serde::{Deserialize, Serialize};

use crate::control::{ControlConfig, Sim};
use crate::depth_perception::NotSeen;
use crate::error::RobotError;
use crate::planner::{Planner, PlannerConfig, grasp_for};
use crate::robot::{ARM, Robot};
use crate::workspace::CubePose;

ecnp_core::closed_set! {
    /// The phases, in order.
    pub enum Phase {
        /// 1. start, gripper open, perceive.
        Home => "home",
        /// 2. above the target.
        PreGrasp => "pre_grasp",
        /// 3. down to the grasp.
        Descend => "descend",
        /// 4. close the gripper.
        Close => "close",
        /// 5. short lift and first check.
        TestLift => "test_lift",
        /// 6. full lift and second check.
        Lift => "lift",
        /// 7. carry.
        Transport => "transport",
        /// 8. put down and open.
        Place => "place",
        /// 9. move away.
        Retreat => "retreat",
    }
}

impl Phase {
    /// All phases in execution order.
    pub const ORDER: [Phase; 9] = [
        Phase::Home,
        Phase::PreGrasp,
        Phase::Descend,
        Phase::Close,
        Phase::TestLift,
        Phase::Lift,
        Phase::Transport,
        Phase::Place,
        Phase::Retreat,
    ];
}

/// Verification thresholds.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VerifyConfig {
    /// In the test lift, the cube must rise at least this fraction of the hand's rise.
    pub follow_ratio: f64,
    /// After the lift, the cube's bottom must be at least this far above the table, m.
    pub min_height: f64,
    /// After the lift, the cube centre may be at most this far from the TCP, m.
    pub max_offset: f64,
}

impl Default for VerifyConfig {
    fn default() -> Self {
        VerifyConfig {
            follow_ratio: 0.6,
            min_height: 0.08,
            max_offset: 0.02,
        }
    }
}

/// Sequencer settings.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SequencerConfig {
    /// Grasp attempts in all (1 = no retry).
    #[serde(default = "default_attempts")]
    pub max_attempts: usize,
    /// Planning.
    #[serde(default)]
    pub planner: PlannerConfig,
    /// Execution.
    #[serde(default)]
    pub control: ControlConfig,
    /// Verification.
    #[serde(default)]
    pub verify: VerifyConfig,
    /// What a retry acts on: a fresh perception (the default) or the first attempt's target.
    /// Left out of the settings' serialisation at its default (the settings key stays).
    #[serde(default, skip_serializing_if = "RetryTarget::is_default")]
    pub retry: RetryTarget,
    /// Where the TCP waits while upstream looks, m (a camera's view kept clear of the arm): before
    /// every perception the hand moves there in a straight line, pointing down. None (the default,
    /// left out of the settings' serialisation): the arm looks from where it stands, home at the
    /// start and above the cube after a failed grasp.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub look_from: Option<[f64; 3]>,
}

/// What a retry after a failed grasp acts on.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RetryTarget {
    /// Ask upstream again: the perception of the cube where it now lies, with a fresh draw of
    /// the perception's noise (what "automatic retry" in a perception → control stack does).
    #[default]
    Fresh,
    /// Act on the first attempt's target again (a controller that does not re-perceive).
    First,
}

impl RetryTarget {
    fn is_default(&self) -> bool {
        *self == RetryTarget::Fresh
    }
}

fn default_attempts() -> usize {
    2
}

impl Default for SequencerConfig {
    fn default() -> Self {
        SequencerConfig {
            max_attempts: default_attempts(),
            planner: PlannerConfig::default(),
            control: ControlConfig::default(),
            verify: VerifyConfig::default(),
            retry: RetryTarget::default(),
            look_from: None,
        }
    }
}

impl SequencerConfig {
    /// The default settings with `max_attempts` attempts.
    pub fn with_attempts(max_attempts: usize) -> SequencerConfig {
        SequencerConfig {
            max_attempts,
            ..Default::default()
        }
    }
}

/// One executed phase.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PhaseRecord {
    /// Attempt number (1-based).
    pub attempt: usize,
    /// The phase.
    pub phase: Phase,
    /// Simulation time at its start, s.
    pub t_start: f64,
    /// Simulation time at its end, s.
    pub t_end: f64,
    /// Wall-clock milliseconds.
    pub wall_ms: f64,
    /// Whether it completed (and its check passed, where it has one).
    pub ok: bool,
    /// What happened.
    pub note: String,
}

/// What a trial returns.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Outcome {
    /// The verified grasp (post-lift check passed): the experiment's success.
    pub success: bool,
    /// Whether the cube ended on the table within 2 cm of the place target.
    pub placed: bool,
    /// Grasp attempts made.
    pub attempts: usize,
    /// The target positions upstream gave, one per attempt whose perception found the cube.
    pub targets: Vec<[f64; 3]>,
    /// The attempts (1-based) whose perception found no cube.
    pub blind: Vec<usize>,
    /// The phase log.
    pub log: Vec<PhaseRecord>,
}

/// Runs phases and keeps the log.
struct Run<'a, 'r> {
    sim: &'a mut Sim<'r>,
    planner: &'a mut Planner<'r>,
    log: Vec<PhaseRecord>,
    attempt: usize,
}

impl<'r> Run<'_, 'r> {
    fn phase(
        &mut self,
        phase: Phase,
        f: impl FnOnce(&mut Sim<'r>, &mut Planner<'r>) -> Result<String, String>,
    ) -> bool {
        let (t0, w0) = (self.sim.time(), Instant::now());
        let r = f(self.sim, self.planner);
        let ok = r.is_ok();
        self.log.push(PhaseRecord {
            attempt: self.attempt,
            phase,
            t_start: t0,
            t_end: self.sim.time(),
            wall_ms: w0.elapsed().as_secs_f64() * 1e3,
            ok,
            note: r.unwrap_or_else(|e| e),
        });
        ok
    }
}

fn dist(a: [f64; 3], b: [f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

fn fmt3(p: [f64; 3]) -> String {
    format!("({:.4}, {:.4}, {:.4})", p[0], p[1], p[2])
}

/// Plan a line from the current pose to `to` and follow it.
fn go(
    sim: &mut Sim<'_>,
    planner: &mut Planner<'_>,
    to: [f64; 3],
    finger_q: f64,
    name: &str,
) -> Result<String, String> {
    let q0: [f64; ARM] = sim.arm_q();
    let from = planner.fk(&q0).pos;
    let path = planner
        .line(&q0, to, finger_q, name)
        .map_err(|e: RobotError| e.to_string())?;
    let err = sim.follow(&path, sim.duration_for(dist(from, to)));
    Ok(format!(
        "TCP {} → {} ({} waypoints, settled to {err:.4} rad)",
        fmt3(from),
        fmt3(to),
        path.len()
    ))
}

/// Run one pick-and-place with an oracle upstream: given the world's true cube centre it returns the
/// position the controller is to act on.
pub fn run<'r>(
    robot: &'r Robot,
    cfg: &SequencerConfig,
    upstream: &mut dyn FnMut([f64; 3]) -> [f64; 3],
    record: bool,
) -> (Outcome, Sim<'r>) {
    run_seeing(
        robot,
        cfg,
        &mut |sim: &mut Sim<'r>| Ok(upstream(sim.cube())),
        record,
    )
}

/// [`run_seeing`] with the cube resting at `pose` (None: the scene's position) when the trial
/// starts.
pub fn run_seeing_at<'r>(
    robot: &'r Robot,
    cfg: &SequencerConfig,
    pose: Option<&CubePose>,
    upstream: &mut dyn FnMut(&mut Sim<'r>) -> Result<[f64; 3], NotSeen>,
    record: bool,
) -> (Outcome, Sim<'r>) {
    let sim = match pose {
        Some(p) => Sim::new_at(robot, cfg.control, record, p),
        None => Sim::new(robot, cfg.control, record),
    };
    pick_and_place(sim, robot, cfg, upstream)
}

/// Run one pick-and-place with an upstream that looks at the simulation as it is when asked (a
/// camera sees the arm where it stands) and may see no cube: that attempt fails, counted and logged
/// as a failed perception, and the next attempt asks again.
pub fn run_seeing<'r>(
    robot: &'r Robot,
    cfg: &SequencerConfig,
    upstream: &mut dyn FnMut(&mut Sim<'r>) -> Result<[f64; 3], NotSeen>,
    record: bool,
) -> (Outcome, Sim<'r>) {
    run_seeing_at(robot, cfg, None, upstream, record)
}

/// Move the hand to `at`, the place a look waits in (the sequencer's `look_from`), outside a trial:
/// before a calibration's or a coverage map's look; `origin` names the setting in the error.
pub(crate) fn move_to_look(
    sim: &mut Sim<'_>,
    robot: &Robot,
    at: [f64; 3],
    origin: &str,
) -> Result<(), RobotError> {
    let mut planner = Planner::new(robot, Default::default());
    go(sim, &mut planner, at, robot.gripper.travel, "look_from")
        .map(drop)
        .map_err(|why| RobotError::Spec {
            origin: origin.into(),
            why: format!(
                "the hand cannot reach ({}, {}, {}): {why}",
                at[0], at[1], at[2]
            ),
        })
}

/// Ask upstream for the target, first moving the hand to `look_from` where there is one (logged
/// as a home phase: the arm waits out of the camera's view).
fn look<'r>(
    run: &mut Run<'_, 'r>,
    look_from: Option<[f64; 3]>,
    open_q: f64,
    upstream: &mut dyn FnMut(&mut Sim<'r>) -> Result<[f64; 3], NotSeen>,
) -> Result<[f64; 3], NotSeen> {
    if let Some(at) = look_from {
        run.phase(Phase::Home, |sim, pl| {
            go(sim, pl, at, open_q, "look_from")
                .map(|s| format!("out of the camera's view to look · {s}"))
        });
    }
    upstream(run.sim)
}

// One function on purpose: the pick-and-place is one chain of phases (home, attempts of
// pre-grasp → descend → close → test lift → lift, then transport → place → retreat) that reads top
// to bottom as the paper's §4.5 describes it; its pieces share the run's state and log.
fn pick_and_place<'r>(
    mut sim: Sim<'r>,
    robot: &'r Robot,
    cfg: &SequencerConfig,
    upstream: &mut dyn FnMut(&mut Sim<'r>) -> Result<[f64; 3], NotSeen>,
) -> (Outcome, Sim<'r>) {
    let mut planner = Planner::new(robot, cfg.planner);
    let pc = cfg.planner;
    let v = cfg.verify;
    let table = robot.scene.table_top();
    let half = robot.scene.cube_size / 2.0;
    let mut run = Run {
        sim: &mut sim,
        planner: &mut planner,
        log: vec![],
        attempt: 1,
    };
    let mut targets = vec![];
    let mut blind = vec![];
    let mut success = false;
    let mut grasp_tcp = [0.0; 3];
    let open_q = robot.gripper.travel;
    run.phase(Phase::Home, |sim, _| {
        sim.grip(true);
        Ok(format!("gripper open, TCP at {}", fmt3(sim.tcp())))
    });
    for attempt in 1..=cfg.max_attempts.max(1) {
        run.attempt = attempt;
        let reuse = match (cfg.retry, targets.first()) {
            (RetryTarget::First, Some(&first)) => Some(first),
            _ => None,
        };
        let target = match reuse {
            Some(first) => first,
            None => match look(&mut run, cfg.look_from, open_q, upstream) {
                Ok(target) => target,
                Err(e) => {
                    run.phase(Phase::Home, |_, _| Err(format!("perception failed: {e}")));
                    blind.push(attempt);
                    continue;
                }
            },
        };
        targets.push(target);
        let g = grasp_for(robot, &pc, target);
        grasp_tcp = g.tcp;
        let done = run.phase(Phase::PreGrasp, |sim, pl| go(sim, pl, g.pre, open_q, "pre_grasp").map(|s| format!("target {} · {s}", fmt3(target))))
            && run.phase(Phase::Descend, |sim, pl| go(sim, pl, g.tcp, open_q, "descend"))
            && run.phase(Phase::Close, |sim, _| {
                sim.grip(false);
                let f = sim.fingers();
                Ok(format!("fingers at {:.4}, {:.4} m", f[0], f[1]))
            })
            && run.phase(Phase::TestLift, |sim, pl| {
                let (c0, t0) = (sim.cube(), sim.tcp());
                let up = [t0[0], t0[1], t0[2] + pc.test_lift];
                let note = go(sim, pl, up, sim.fingers()[0], "test_lift")?;
                let (rise_c, rise_t) = (sim.cube()[2] - c0[2], sim.tcp()[2] - t0[2]);
                let touch = sim.fingers_touch_cube();
                if rise_c >= v.follow_ratio * rise_t && touch {
                    Ok(format!("cube rose {rise_c:.4} m with the hand's {rise_t:.4} m · {note}"))
                } else {
                    Err(format!("cube rose {rise_c:.4} m of the hand's {rise_t:.4} m, both fingers touching: {touch}"))
                }
            })
            && run.phase(Phase::Lift, |sim, pl| {
                let up = [g.tcp[0], g.tcp[1], g.tcp[2] + pc.lift];
                go(sim, pl, up, sim.fingers()[0], "lift")?;
                sim.hold(0.2);
                let (c, t) = (sim.cube(), sim.tcp());
                let height = c[2] - half - table;
                let off = dist(c, t);
                let touch = sim.fingers_touch_cube();
                if height >= v.min_height && off <= v.max_offset && touch {
                    Ok(format!("cube {height:.4} m above the table, {off:.4} m from the TCP, held by both fingers"))
                } else {
                    Err(format!("cube {height:.4} m above the table, {off:.4} m from the TCP, both fingers touching: {touch}"))
                }
            });
        if done {
            success = true;
            break;
        }
        // Back off for another attempt: open, rise to the approach height.
        run.sim.grip(true);
        let t = run.sim.tcp();
        let _ = go(
            run.sim,
            run.planner,
            [t[0], t[1], (g.tcp[2] + pc.approach).max(t[2])],
            open_q,
            "back_off",
        );
    }
    let mut placed = false;
    if success {
        let place = [
            grasp_tcp[0] + pc.place_offset[0],
            grasp_tcp[1] + pc.place_offset[1],
            grasp_tcp[2] + pc.lift,
        ];
        let down = [place[0], place[1], table + half + 0.003];
        let ok = run.phase(Phase::Transport, |sim, pl| {
            go(sim, pl, place, sim.fingers()[0], "transport")
        }) && run.phase(Phase::Place, |sim, pl| {
            let note = go(sim, pl, down, sim.fingers()[0], "place")?;
            sim.grip(true);
            Ok(note)
        }) && run.phase(Phase::Retreat, |sim, pl| {
            let t = sim.tcp();
            go(sim, pl, [t[0], t[1], t[2] + pc.retreat], open_q, "retreat")
        });
        let c = run.sim.cube();
        placed = ok
            && ((c[0] - down[0]).powi(2) + (c[1] - down[1]).powi(2)).sqrt() < 0.02
            && (c[2] - (table + half)).abs() < 0.01;
    }
    let attempts = run.attempt;
    let log = std::mem::take(&mut run.log);
    (
        Outcome {
            success,
            placed,
            attempts,
            targets,
            blind,
            log,
        },
        sim,
    )
}
