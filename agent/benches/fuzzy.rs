//! Time per evaluation of the paper's controllers.

use agent::controllers::{FLC1, FLC2};
use agent::fuzzy::{CompiledFis, Resolution, Scratch, fis_file};
use criterion::{Criterion, criterion_group, criterion_main};
use std::hint::black_box;

fn controllers(c: &mut Criterion) {
    let flc1 = CompiledFis::new(&fis_file::parse(FLC1).unwrap());
    let flc2 = CompiledFis::new(&fis_file::parse(FLC2).unwrap());
    // A spread of inputs, so that different rules fire.
    let inputs: Vec<[f64; 3]> = (0..64)
        .map(|i| {
            let t = i as f64 / 63.0;
            [100.0 * t, 200.0 * (1.0 - t), 1000.0 * (t - 0.5) * (i % 3) as f64 / 2.0]
        })
        .collect();
    let mut group = c.benchmark_group("fuzzy");
    group.throughput(criterion::Throughput::Elements(inputs.len() as u64));
    let mut scratch = Scratch::default();
    let mut outputs = Vec::new();
    group.bench_function("flc1", |b| {
        b.iter(|| {
            for x in &inputs {
                flc1.evaluate_with(black_box(x), Resolution::Exact, &mut scratch, &mut outputs)
                    .unwrap();
                black_box(&outputs);
            }
        })
    });
    group.bench_function("flc2", |b| {
        b.iter(|| {
            for x in &inputs {
                let x = [x[1], x[0] / 12.5, x[2]];
                flc2.evaluate_with(black_box(&x), Resolution::Exact, &mut scratch, &mut outputs)
                    .unwrap();
                black_box(&outputs);
            }
        })
    });
    group.bench_function("flc1-matlab-101", |b| {
        b.iter(|| {
            for x in &inputs {
                flc1.evaluate_with(black_box(x), Resolution::Samples(101), &mut scratch, &mut outputs)
                    .unwrap();
                black_box(&outputs);
            }
        })
    });
    group.finish();
}

criterion_group!(benches, controllers);
criterion_main!(benches);
