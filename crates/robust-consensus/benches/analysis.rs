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

criterion_group!(benches, mare, spectra, analysis);
criterion_main!(benches);
