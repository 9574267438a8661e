//! Criterion benchmark of the DEM step on the biaxial stage (400 and 1024 discs, one thread):
//! runs of 10 steps as paths take them (`Simulation::steps`, each corrector fused with the next
//! predictor), and 10 single steps. Figures for reports come from `femxdem bench`; this guards
//! the hot loop against regressions.

use criterion::{criterion_group, criterion_main, BatchSize, Criterion};
use femxdem::dem::prepare::prepare;
use femxdem::dem::Control;
use femxdem::io::scene::loose_recipe;
use femxdem::math::Mat2;

fn loaded(n: u32) -> femxdem::dem::Simulation {
    let mut ws = femxdem::dem::Workspace::default();
    let (mut sim, _) = prepare(&loose_recipe(n, 1), &femxdem::progress::Silent).expect("prepare");
    sim.set_control(Control::hold(sim.cell.f).along(Mat2::new(0.2, 0.0, 0.0, -0.2), Default::default(), 5.5e-3));
    sim.steps(&mut ws, 200).expect("steps");
    sim
}

fn bench_step(c: &mut Criterion) {
    for n in [400u32, 1024] {
        let base = loaded(n);
        c.bench_function(&format!("steps10_biaxial_{n}"), |b| {
            let mut ws = femxdem::dem::Workspace::default();
            b.iter_batched_ref(|| base.clone(), |sim| sim.steps(&mut ws, 10).expect("steps"), BatchSize::LargeInput)
        });
        c.bench_function(&format!("step_biaxial_{n}_x10"), |b| {
            let mut ws = femxdem::dem::Workspace::default();
            b.iter_batched_ref(
                || base.clone(),
                |sim| {
                    for _ in 0..10 {
                        sim.step(&mut ws).expect("step");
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
