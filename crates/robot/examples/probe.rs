use ecnp_robot::robot::Robot;
use ecnp_robot::sequencer::{self, SequencerConfig};
fn main() {
    let robot = Robot::load(
        std::path::Path::new("../shared/models/franka_emika_panda"),
        Default::default(),
    )
    .unwrap();
    for dz in [0.0, 0.01, 0.02, -0.02, 0.04] {
        for dx in [0.0, 0.02, -0.03] {
            let t = std::time::Instant::now();
            let (o, sim) = sequencer::run(
                &robot,
                &SequencerConfig::default(),
                &mut |p| [p[0] + dx, p[1], p[2] + dz],
                false,
            );
            println!(
                "dx {dx} dz {dz}: success {} placed {} attempts {} sim {:.2}s wall {:?}",
                o.success,
                o.placed,
                o.attempts,
                sim.time(),
                t.elapsed()
            );
            if dx == 0.0 && dz == 0.0 {
                for r in &o.log {
                    println!(
                        "  {} {:?} {:.2}-{:.2} ok {} {}",
                        r.attempt, r.phase, r.t_start, r.t_end, r.ok, r.note
                    );
                }
            }
        }
    }
}
