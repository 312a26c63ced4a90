//! Simulator throughput: one 100 ms control step and one simulated minute of the vertical arm
//! with fatigue (the same workload as `stimloop bench sim`).

use criterion::{Criterion, criterion_group, criterion_main};
use std::hint::black_box;

fn simulator(c: &mut Criterion) {
    let mut arm = stimloop::bench::vertical_arm_with_fatigue();
    c.bench_function("vertical arm, one 100 ms control step", |b| {
        b.iter(|| black_box(stimloop::bench::drive(&mut arm, 1)));
    });
    c.bench_function("vertical arm, one simulated minute", |b| {
        b.iter(|| {
            let mut arm = stimloop::bench::vertical_arm_with_fatigue();
            black_box(stimloop::bench::drive(&mut arm, 600))
        });
    });
}

criterion_group!(benches, simulator);
criterion_main!(benches);
