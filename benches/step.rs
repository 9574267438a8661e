//! Criterion benchmark of one DEM step on the biaxial stage (400 and 1024 discs, one thread).
//! Figures for reports come from `femxdem bench`; this guards the hot loop against regressions.

use criterion::{criterion_group, criterion_main, BatchSize, Criterion};
use femxdem::dem::prepare::{prepare, Equilibrium, PrepSpec, Recipe, SampleSpec};
use femxdem::dem::Control;
use femxdem::math::Mat2;

fn loaded(n: u32) -> femxdem::dem::Simulation {
    let sample = SampleSpec { n, ..SampleSpec::default() };
    let prep = PrepSpec {
        equilibrium: Equilibrium { unbalanced: 1e-2, stress: 1e-2, ..Equilibrium::default() },
        ..PrepSpec::default()
    };
    let (mut sim, _) = prepare(&Recipe { sample, preparation: prep, ..Recipe::default() }, None).expect("prepare");
    let mut c = Control::hold(sim.cell.f);
    c.g0 = Mat2::new(0.2, 0.0, 0.0, -0.2);
    c.alpha_rate = 5.5e-3;
    sim.set_control(c);
    for _ in 0..200 {
        sim.step().expect("step");
    }
    sim
}

fn bench_step(c: &mut Criterion) {
    for n in [400u32, 1024] {
        let base = loaded(n);
        c.bench_function(&format!("step_biaxial_{n}"), |b| {
            b.iter_batched_ref(
                || base.clone(),
                |sim| {
                    for _ in 0..10 {
                        sim.step().expect("step");
                    }
                },
                BatchSize::LargeInput,
            )
        });
    }
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(20);
    targets = bench_step
}
criterion_main!(benches);
