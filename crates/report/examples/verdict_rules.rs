//! The verdict rules v2 and v3 simulated on their own model, 10,000 draws a case (docs/protocol.md,
//! "Verdicts v3"): `cargo run --release -p ecnp-report --example verdict_rules [draws] [seed]`.

fn main() {
    let mut args = std::env::args().skip(1);
    let draws = args.next().and_then(|a| a.parse().ok()).unwrap_or(10_000);
    let seed = args.next().and_then(|a| a.parse().ok()).unwrap_or(2026);
    let rows = ecnp_report::claims::simulate::simulate(draws, seed);
    println!(
        "{}",
        ecnp_report::claims::simulate::table(&rows, draws).to_text()
    );
}
