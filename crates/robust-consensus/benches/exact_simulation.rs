//! Benchmarks of the exact analysis (the regular6 graphs of the peers'
//! benchmark: ρ and s*) and of the Monte Carlo engine (`bench-ring.toml`,
//! shortened). `cargo bench -p robust-consensus --bench exact_simulation`.

use std::path::Path;

use criterion::{Criterion, criterion_group, criterion_main};
use robust_consensus::analysis::{AnalyzeOptions, analyze_with};
use robust_consensus::exact::{Exact, model_of};
use robust_consensus::scenario::Scenario;
use robust_consensus::simulation::{NoiseSampling, RunOptions, Simulator};

fn examples() -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../examples")
}

fn no_exact() -> AnalyzeOptions {
    AnalyzeOptions {
        exact: false,
        ..Default::default()
    }
}

fn exact(c: &mut Criterion) {
    let mut group = c.benchmark_group("exact");
    group.sample_size(10);
    for n in [24, 200] {
        let s = Scenario::from_file(&examples().join(format!("regular6/regular6-{n}.toml"))).unwrap();
        let d = analyze_with(&s, no_exact()).unwrap().1;
        group.bench_function(format!("regular6-{n}-radius-and-scale"), |b| {
            b.iter(|| {
                let ex = Exact::new(model_of(&s, &s.channels, &d).unwrap());
                let (_, unit) = ex.spectral_radius_and_unit();
                let (red, _) = unit.unwrap();
                ex.critical_scale(&red).unwrap()
            })
        });
    }
    group.finish();
}

fn simulation(c: &mut Criterion) {
    let mut group = c.benchmark_group("simulate");
    group.sample_size(10);
    // The drones (n = 6, m = 3, 123 116 links): 9.8e7 link updates per
    // iteration; the multi-input lane pass.
    for name in [
        "bench-ring",
        "bench-ring-dropout",
        "bench-drones",
        "bench-drones-dropout",
        // Irregular graphs: a random 6-regular graph (no locality), a
        // random geometric one, and the latter as a shuffled edge list.
        "bench-regular",
        "bench-geometric",
        "bench-geometric-shuffled",
        // Markov switching between the ring and a thinner ring: the lane
        // pass on the modes' union of links, masked per lane.
        "markov/bench-ring-switching",
        // The same with a dropout regime in the thinner ring (mixed kinds:
        // the lanes add by each run's mode's kind).
        "markov/bench-ring-mixed",
        // Multi-input agents switching between dropout modes (the lanes'
        // draws masked by each run's mode).
        "markov/bench-drones-dropout-switching",
    ] {
        let s = Scenario::from_file(&examples().join(format!("{name}.toml"))).unwrap();
        let d = analyze_with(&s, no_exact()).unwrap().1;
        let sim = Simulator::new(&s, &d, NoiseSampling::Aggregated);
        let mut opts = RunOptions::from_scenario(&s);
        opts.runs = 8;
        opts.steps = 100;
        // 8 runs × 100 steps × 60 000 links = 4.8e7 link updates per iteration.
        group.bench_function(format!("{}-8x100", name.trim_start_matches("markov/")), |b| {
            b.iter(|| sim.run(&opts, &|_| {}).unwrap())
        });
    }
    group.finish();
}

criterion_group!(benches, exact, simulation);
criterion_main!(benches);
