//! Benchmarks of the analysis building blocks, inputs built outside the
//! timed part: the paper's MARE, a 100-state DAREX case, and the spectrum of
//! large sparse graphs (the 300 × 300 grid of the core issue).
//!
//! `cargo bench -p robust-consensus --bench analysis`

use criterion::{Criterion, criterion_group, criterion_main};
use robust_consensus::graph::{Family, Graph};
use robust_consensus::linalg::from_rows;
use robust_consensus::riccati::Mare;
use robust_consensus::scenario::Scenario;

fn mare(c: &mut Criterion) {
    let paper = Mare::paper(
        from_rows(&[vec![1.0, 1.0], vec![0.0, 1.0]]),
        from_rows(&[vec![0.0], vec![1.0]]),
        from_rows(&[vec![3.0, 0.0], vec![0.0, 3.0]]),
        0.9,
    )
    .unwrap();
    c.bench_function("mare/paper-delta-0.9", |b| b.iter(|| paper.solve().unwrap()));
}

fn spectra(c: &mut Criterion) {
    let mut group = c.benchmark_group("spectrum");
    group.sample_size(10);
    let grid = Graph::undirected(
        90_000,
        &Family::Grid { rows: 300, cols: 300 }.generate(90_000).unwrap(),
    )
    .unwrap();
    group.bench_function("grid-300x300-lanczos", |b| b.iter(|| grid.spectrum().unwrap()));
    let ring = Graph::undirected(
        1000,
        &Family::RandomRegular { degree: 6, seed: 1 }
            .generate(1000)
            .unwrap(),
    )
    .unwrap();
    group.bench_function("random-regular-1000-dense", |b| {
        b.iter(|| ring.spectrum().unwrap())
    });
    // The graph of examples/bench-regular.toml: the plain recurrence.
    let expander = Graph::undirected(
        10_000,
        &Family::RandomRegular { degree: 6, seed: 1 }
            .generate(10_000)
            .unwrap(),
    )
    .unwrap();
    group.bench_function("random-regular-10000-plain", |b| {
        b.iter(|| expander.spectrum().unwrap())
    });
    group.finish();
}

fn analysis(c: &mut Criterion) {
    let s = Scenario::paper();
    c.bench_function("analyze/paper", |b| {
        b.iter(|| robust_consensus::analysis::analyze(&s).unwrap())
    });
}

/// The exact-optimal gain (whole `analyze_with`, design included): the
/// paper's example for the decay (its s* has no optimum), the bounded
/// unstable-agent case for s*, and the multi-input drones for the decay.
fn optimal_gain(c: &mut Criterion) {
    let mut group = c.benchmark_group("design");
    group.sample_size(10);
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../examples");
    let paper = robust_consensus::scenario::PAPER_EXAMPLE.replace(
        "delta = 0.9",
        "delta = 0.9\ngain = \"exact-optimal\"\nobjective = \"decay\"",
    );
    let cases = [
        ("paper-decay", Scenario::from_toml(&paper, &dir).unwrap()),
        (
            "unstable-cycle-critical-scale",
            Scenario::from_file(&dir.join("design/unstable-cycle.toml")).unwrap(),
        ),
        // n = 6, m = 3 on 20 agents: about 12 s an iteration (issue target 30 s).
        (
            "drones-20-decay",
            Scenario::from_file(&dir.join("design/drones-20.toml")).unwrap(),
        ),
    ];
    let opts = robust_consensus::analysis::AnalyzeOptions {
        exact: false,
        ..Default::default()
    };
    for (name, s) in &cases {
        group.bench_function(*name, |b| {
            b.iter(|| robust_consensus::analysis::analyze_with(s, opts).unwrap())
        });
    }
    group.finish();
}

criterion_group!(benches, mare, spectra, analysis, optimal_gain);
criterion_main!(benches);
