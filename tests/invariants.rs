//! Invariants of the assembly: energy conservation, objectivity under rigid rotation,
//! periodic-image invariance, and the neighbour search against brute force.

mod common;
use common::*;
use femxdem::dem::measure::{elastic_energy, kinetic_energy};
use femxdem::dem::prepare::time_step;
use femxdem::dem::Simulation;
use femxdem::math::{rotation, Mat2, Vec2};
use rand::{Rng, SeedableRng};

/// The dense packing with ζ = 0, μ = 0, given random fluctuating velocities, at fixed cell.
fn conservative(base: &Simulation, c: f64) -> Simulation {
    let mut sim = base.clone();
    sim.law.zeta = 0.0;
    sim.law.mu = 0.0;
    sim.dt = time_step(&sim.particles, &sim.law, c);
    sim.refresh_dashpots();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    let hinv = sim.cell.h().try_inverse().unwrap();
    for i in 0..sim.n() {
        let v = Vec2::new(rng.gen::<f64>() - 0.5, rng.gen::<f64>() - 0.5) * 0.01;
        sim.particles.s1[i] = hinv * v;
        sim.particles.s2[i] = Vec2::zeros();
        sim.particles.s3[i] = Vec2::zeros();
        sim.particles.th1[i] = 0.0;
    }
    sim.invalidate_neighbours();
    sim
}

/// Largest relative deviation of E = kinetic + elastic over a run of duration `t_end`.
fn energy_drift(base: &Simulation, c: f64, t_end: f64) -> f64 {
    let mut ws = femxdem::dem::Workspace::default();
    let mut sim = conservative(base, c);
    sim.step(&mut ws).unwrap();
    let e0 = kinetic_energy(&sim) + elastic_energy(&sim);
    let mut worst = 0.0f64;
    let steps = (t_end / sim.dt).ceil() as u64;
    for _ in 0..steps {
        sim.step(&mut ws).unwrap();
        let e = kinetic_energy(&sim) + elastic_energy(&sim);
        worst = worst.max((e - e0).abs() / e0);
    }
    worst
}

/// Smooth case (a pre-compressed triangular lattice, no contact opens or closes): Gear PC3
/// conserves energy to O(dt⁵) here, so halving dt must cut the drift by more than 16
/// (32 in theory); over 20 time units at c = 0.08 the bound is |ΔE|/E < 1e-6.
#[test]
fn energy_drift_of_a_smooth_lattice_is_fifth_order() {
    let base = triangular(8, 8, 0.99, 0.5, law(1000.0, 0.0, 0.0, true), 0.08);
    let d: Vec<f64> = [0.16, 0.08, 0.04].iter().map(|&c| energy_drift(&base, c, 20.0)).collect();
    eprintln!(
        "lattice: max |dE|/E0 = {:.3e} (c=0.16), {:.3e} (c=0.08), {:.3e} (c=0.04); ratios {:.1}, {:.1}",
        d[0],
        d[1],
        d[2],
        d[0] / d[1],
        d[1] / d[2]
    );
    assert!(d[1] < 1e-6, "drift {}", d[1]);
    assert!(d[0] / d[1] > 16.0 && d[1] / d[2] > 16.0, "{d:?}");
}

/// Dense disordered assembly (ζ = 0, μ = 0): contacts open and close, and each event's kink in
/// the force costs the scheme orders; the drift is then O(dt³). Bound at the default c = 0.08:
/// |ΔE|/E < 1e-5 over 20 time units; halving dt must cut it by more than 4 (8 in theory).
#[test]
fn energy_drift_of_a_dense_assembly_is_bounded_and_falls_with_dt() {
    let base = dense(256, 3);
    let d1 = energy_drift(&base, 0.08, 20.0);
    let d2 = energy_drift(&base, 0.04, 20.0);
    eprintln!("dense assembly: max |dE|/E0 = {d1:.3e} (c=0.08), {d2:.3e} (c=0.04); ratio {:.1}", d1 / d2);
    assert!(d1 < 1e-5, "drift {d1}");
    assert!(d1 / d2 > 4.0, "drift does not fall with dt: {d1} {d2}");
}

/// A dense sample part-way along the biaxial path (so springs, spins and dashpots are active).
fn loaded(n: u32) -> Simulation {
    let mut ws = femxdem::dem::Workspace::default();
    let mut sim = dense(n, 5);
    let mut c = femxdem::dem::Control::hold(sim.cell.f);
    c.g0 = Mat2::new(0.2, 0.0, 0.0, -0.2);
    c.alpha_rate = 0.02;
    sim.set_control(c);
    for _ in 0..3000 {
        sim.step(&mut ws).unwrap();
    }
    sim
}

fn rel(a: &Mat2, b: &Mat2) -> f64 {
    (a - b).norm() / b.norm()
}

/// Rotating the whole cell rigidly, H' = R·H (F' = R F Rᵀ, h0' = R h0, G0' = R G0 Rᵀ), gives
/// σ' = R σ Rᵀ along the continued path.
#[test]
fn objectivity_under_rigid_rotation() {
    let mut ws = femxdem::dem::Workspace::default();
    let a = loaded(200);
    let r = rotation(0.7);
    let mut b = a.clone();
    b.cell.h0 = r * a.cell.h0;
    b.cell.f = r * a.cell.f * r.transpose();
    b.cell.fdot = r * a.cell.fdot * r.transpose();
    b.control.f_start = r * a.control.f_start * r.transpose();
    b.control.g0 = r * a.control.g0 * r.transpose();
    b.nlist.h_ref = r * a.nlist.h_ref;
    let (mut a, mut b) = (a, b);
    for _ in 0..2000 {
        a.step(&mut ws).unwrap();
        b.step(&mut ws).unwrap();
    }
    let expect = r * a.stress * r.transpose();
    let e = rel(&b.stress, &expect);
    eprintln!("objectivity: |sigma' - R sigma R^T|/|sigma| = {e:.2e}");
    assert!(e < 1e-9, "{e}");
    assert!(a.nlist.builds == b.nlist.builds);
}

/// Moving every grain by its own lattice vector (s_i → s_i + k_i, pair images re-keyed)
/// changes nothing; a common arbitrary translation changes nothing either.
#[test]
fn periodic_image_invariance() {
    let mut ws = femxdem::dem::Workspace::default();
    let a = loaded(200);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
    let mut b = a.clone();
    let shifts: Vec<[i32; 2]> = (0..a.n()).map(|_| [rng.gen_range(-2..=2), rng.gen_range(-2..=2)]).collect();
    for (s, k) in b.particles.s.iter_mut().zip(&shifts) {
        *s += Vec2::new(k[0] as f64, k[1] as f64);
    }
    for p in &mut b.nlist.pairs {
        let (ki, kj) = (shifts[p.i as usize], shifts[p.j as usize]);
        p.image = [p.image[0] + ki[0] - kj[0], p.image[1] + ki[1] - kj[1]];
    }
    let mut c = a.clone();
    let t = Vec2::new(0.3141, -0.2718);
    for s in c.particles.s.iter_mut() {
        *s += t;
    }
    let (mut a, mut b, mut c) = (a, b, c);
    for sim in [&mut a, &mut b, &mut c] {
        sim.invalidate_neighbours();
    }
    for _ in 0..2000 {
        a.step(&mut ws).unwrap();
        b.step(&mut ws).unwrap();
        c.step(&mut ws).unwrap();
    }
    let (eb, ec) = (rel(&b.stress, &a.stress), rel(&c.stress, &a.stress));
    eprintln!("periodicity: lattice shifts {eb:.2e}, common translation {ec:.2e}");
    assert!(eb < 1e-9 && ec < 1e-9, "{eb} {ec}");
}

/// Moves every disc by a random step of size `amp` and returns the largest squared
/// displacement since the last neighbour build (what the Verlet test is given).
fn jiggle(sim: &mut Simulation, rng: &mut rand_chacha::ChaCha8Rng, amp: f64) -> f64 {
    for s in sim.particles.s.iter_mut() {
        *s += Vec2::new(rng.gen::<f64>() - 0.5, rng.gen::<f64>() - 0.5) * amp;
    }
    sim.particles.s.iter().zip(&sim.nlist.s_ref).map(|(a, b)| (a - b).norm_squared()).fold(0.0, f64::max)
}

/// The cell-list search finds exactly the touching pairs of a brute-force O(N²) search, for
/// shear up to γ = 1.5, stretch, and radius ratios up to 10 (the largest a scene allows); and
/// between rebuilds the Verlet criterion never lets a touching pair be missed.
#[test]
fn neighbour_search_matches_brute_force_under_shear_and_polydispersity() {
    use femxdem::dem::neighbours::{BinScratch, NeighbourList};
    use femxdem::dem::{Cell, Particles};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
    for &ratio in &[1.0, 2.5, 10.0] {
        for &gamma in &[0.0, 0.5, 1.0, 1.5] {
            let n = 150;
            let rmin = 1.0 / (1.0 + ratio);
            let radius: Vec<f64> = (0..n).map(|_| rmin + rmin * (ratio - 1.0) * rng.gen::<f64>()).collect();
            let s: Vec<Vec2> = (0..n).map(|_| Vec2::new(rng.gen(), rng.gen())).collect();
            let side =
                (radius.iter().map(|r| std::f64::consts::PI * r * r).sum::<f64>() / 0.8).sqrt().max(6.0 * rmin * ratio);
            let mut sim = Simulation::new(
                Particles::new(radius, s, 1.0),
                Cell::new(Mat2::identity() * side),
                law(1000.0, 0.0, 0.5, true),
                1e-3,
                0.1,
            );
            sim.cell.f = Mat2::new(1.1, gamma, 0.0, 0.95);
            let law = sim.law;
            let mut nl = NeighbourList::new(0.2);
            let mut ws = BinScratch::default();
            let h = sim.cell.h();
            nl.rebuild::<true>(&mut sim.particles, &h, &h, &law, &mut ws).unwrap();
            sim.nlist = nl;
            assert_eq!(listed_touching(&sim), brute_touching(&sim), "ratio {ratio} gamma {gamma}");
            // Drift the configuration while the criterion says the list is valid.
            let mut moved = 0;
            for _ in 0..400 {
                sim.cell.f[(0, 1)] += 2e-4;
                sim.cell.f[(1, 1)] -= 1e-4;
                let max_ds2 = jiggle(&mut sim, &mut rng, 2e-4);
                let h = sim.cell.h();
                if sim.nlist.needs_rebuild(&h, &h, max_ds2, sim.particles.max_radius()) {
                    let law = sim.law;
                    sim.nlist.rebuild::<true>(&mut sim.particles, &h, &h, &law, &mut ws).unwrap();
                } else {
                    moved += 1;
                }
                assert_eq!(listed_touching(&sim), brute_touching(&sim), "ratio {ratio} gamma {gamma} after drift");
            }
            assert!(moved > 10, "the drift must be tested between rebuilds");
        }
    }
}

/// Wall boxes: lab-frame positions, no images; the touching pairs and the touching disc–wall
/// contacts match brute force in a sheared box, also after drift between rebuilds.
#[test]
fn wall_box_search_matches_brute_force() {
    use femxdem::dem::neighbours::{perpendicular_widths, wall_distance, BinScratch, NeighbourList};
    use femxdem::dem::{Boundary, Cell, Particles};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
    for &gamma in &[0.0, 0.7] {
        let n = 200;
        let radius: Vec<f64> = (0..n).map(|_| 0.2 + 0.3 * rng.gen::<f64>()).collect();
        let side = 12.0;
        let h = Mat2::new(1.0, gamma, 0.0, 1.0) * side;
        let x: Vec<Vec2> = (0..n).map(|_| h * Vec2::new(rng.gen(), rng.gen())).collect();
        let mut sim = Simulation::with_boundary(
            Particles::new(radius, x, 1.0),
            Cell::new(h),
            law(1000.0, 0.0, 0.5, true),
            Boundary::Walls { mu: 0.0 },
            1e-3,
            0.1,
        );
        let law = sim.law;
        let mut nl = NeighbourList::new(0.2);
        let mut ws = BinScratch::default();
        let id = Mat2::identity();
        nl.rebuild::<false>(&mut sim.particles, &id, &h, &law, &mut ws).unwrap();
        sim.nlist = nl;
        let brute_walls = |sim: &Simulation, h: &Mat2| {
            let wd = perpendicular_widths(h);
            let hinv = h.try_inverse().unwrap();
            let mut v = vec![];
            for i in 0..sim.n() {
                for w in 0..4u8 {
                    if wall_distance(hinv * sim.particles.s[i], w, &wd) < sim.particles.radius[i] {
                        v.push((i as u32, w));
                    }
                }
            }
            v
        };
        let listed_walls = |sim: &Simulation, h: &Mat2| {
            let wd = perpendicular_widths(h);
            let hinv = h.try_inverse().unwrap();
            let mut v: Vec<(u32, u8)> = sim
                .nlist
                .walls
                .iter()
                .filter(|q| {
                    wall_distance(hinv * sim.particles.s[q.i as usize], q.wall, &wd)
                        < sim.particles.radius[q.i as usize]
                })
                .map(|q| (q.i, q.wall))
                .collect();
            v.sort();
            v
        };
        let no_images = |v: Vec<(u32, u32, [i32; 2])>| v.into_iter().filter(|p| p.2 == [0, 0]).collect::<Vec<_>>();
        let mut hb = h;
        for step in 0..300 {
            if step > 0 {
                hb[(0, 0)] -= 2e-3;
                hb[(1, 1)] += 1e-3;
                sim.cell.h0 = hb;
                let max_ds2 = jiggle(&mut sim, &mut rng, 2e-3);
                if sim.nlist.needs_rebuild(&id, &hb, max_ds2, sim.particles.max_radius()) {
                    sim.nlist.rebuild::<false>(&mut sim.particles, &id, &hb, &law, &mut ws).unwrap();
                }
            }
            // Lab positions: brute force with the identity frame, images excluded.
            let mut lab = sim.clone();
            lab.cell.h0 = id;
            assert_eq!(listed_touching(&lab), no_images(brute_touching(&lab)), "gamma {gamma} step {step}");
            assert_eq!(listed_walls(&sim, &hb), brute_walls(&sim, &hb), "gamma {gamma} step {step}");
        }
    }
}

/// Renumbering the discs along space (`sort_spatially`) keeps every contact and spring: the
/// measured state is the same at once, and after 300 steps of a biaxial path the stress agrees
/// to round-off (only the order of the force sums differs), disc by disc through the permutation.
#[test]
fn spatial_renumbering_changes_nothing_but_the_order() {
    let mut a = dense(300, 9);
    let mut c = a.clone();
    // Shuffle first (prepare already returns a sorted packing).
    let mut order: Vec<usize> = (0..a.n()).collect();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
    for k in (1..order.len()).rev() {
        order.swap(k, rng.gen_range(0..=k));
    }
    let mut new_index = vec![0u32; a.n()];
    for (new, &old) in order.iter().enumerate() {
        new_index[old] = new as u32;
    }
    a.particles.permute(&order);
    a.net.permute(&order);
    a.nlist.renumber(&new_index);
    let g0 = Mat2::new(0.2, 0.0, 0.0, -0.2);
    a.set_control(femxdem::dem::Control::hold(a.cell.f).along(g0, Default::default(), 5e-3));
    c.set_control(femxdem::dem::Control::hold(c.cell.f).along(g0, Default::default(), 5e-3));
    let mut b = a.clone();
    b.sort_spatially();
    let (ma, mb) = (femxdem::dem::measure::measure(&a), femxdem::dem::measure::measure(&b));
    assert_eq!((ma.n_contacts, ma.z), (mb.n_contacts, mb.z));
    assert!((ma.p - mb.p).abs() < 1e-12 && (ma.q - mb.q).abs() < 1e-12, "{} {} / {} {}", ma.p, ma.q, mb.p, mb.q);
    let (mut wa, mut wb) = (femxdem::dem::Workspace::default(), femxdem::dem::Workspace::default());
    for _ in 0..300 {
        a.step(&mut wa).unwrap();
        b.step(&mut wb).unwrap();
    }
    let mut wc = femxdem::dem::Workspace::default();
    for _ in 0..300 {
        c.step(&mut wc).unwrap();
    }
    for (x, what) in [(&b, "sorted"), (&c, "unshuffled")] {
        let d = (a.stress - x.stress).norm() / a.stress.norm();
        assert!(d < 1e-9, "{what}: stress differs by {d:e}");
        assert_eq!(a.n_contacts(), x.n_contacts());
    }
    assert_eq!(a.n_contacts(), b.n_contacts());
    // The same discs, matched by their radius and position.
    let mut ka: Vec<(u64, u64)> = (0..a.n()).map(|i| (a.particles.radius[i].to_bits(), 0)).collect();
    let mut kb: Vec<(u64, u64)> = (0..b.n()).map(|i| (b.particles.radius[i].to_bits(), 0)).collect();
    ka.sort();
    kb.sort();
    assert_eq!(ka, kb);
    let order_ok = (0..b.n()).all(|k| {
        let i = (0..a.n()).find(|&i| a.particles.radius[i] == b.particles.radius[k]).unwrap();
        let dx = (a.cell.h() * (a.particles.s[i] - b.particles.s[k])).norm();
        dx < 1e-9
            || (0..a.n()).any(|j| {
                a.particles.radius[j] == b.particles.radius[k]
                    && (a.cell.h() * (a.particles.s[j] - b.particles.s[k])).norm() < 1e-9
            })
    });
    assert!(order_ok, "a disc moved differently after renumbering");
}

/// The equilibrium check's `balance` is the `measure`'s balance, bit for bit (periodic cell
/// and wall box), so that checking it alone settles a run at the same step.
#[test]
fn balance_is_the_measure_balance_bit_for_bit() {
    use femxdem::dem::measure::{balance, measure};
    for mut sim in [dense(300, 3), dense_walls(200, 3)] {
        // Sheared a little, so that the discs carry torques and some contacts slide.
        let shear =
            femxdem::dem::Control::hold(sim.cell.f).along(Mat2::new(0.0, 0.1, 0.0, 0.0), Default::default(), 0.05);
        sim.set_control(shear);
        sim.steps(&mut femxdem::dem::Workspace::default(), 300).unwrap();
        let (b, m) = (balance(&sim), measure(&sim));
        assert_eq!(b.unbalanced.to_bits(), m.unbalanced.to_bits());
        assert_eq!(b.unbalanced_torque.to_bits(), m.unbalanced_torque.to_bits());
        assert_eq!(b.n_contacts, m.n_contacts);
        assert!(b.unbalanced > 0.0 && b.unbalanced_torque > 0.0 && b.n_contacts > sim.n(), "{}", b.n_contacts);
    }
}

/// The memory estimates of REV batches count `STATE_BYTES_PER_DISC` heap bytes per disc and
/// state: prepared packings (periodic and walled), loaded from their files (as FE² points are)
/// and then stepped (the contact list grows with the strain), stay below it.
#[test]
fn a_state_fits_the_memory_estimate_per_disc() {
    use femxdem::dem::sim::STATE_BYTES_PER_DISC;
    for (name, base) in [("periodic", dense(400, 3)), ("walls", dense_walls(200, 4))] {
        let mut sim = base.clone();
        let mut ws = femxdem::dem::Workspace::default();
        sim.control = femxdem::dem::Control::hold(sim.cell.f * Mat2::new(1.002, 0.0, 0.0, 0.998));
        for _ in 0..2000 {
            sim.step(&mut ws).unwrap();
        }
        let reloaded = femxdem::io::snapshot::from_bytes(&femxdem::io::snapshot::to_bytes(&sim).unwrap()).unwrap();
        for (what, s) in [("prepared", &base), ("stepped", &sim), ("reloaded", &reloaded)] {
            let per = s.heap_bytes() as f64 / s.n() as f64;
            assert!(per <= STATE_BYTES_PER_DISC as f64, "{name} {what}: {per:.0} bytes per disc");
            assert!(
                per >= 0.3 * STATE_BYTES_PER_DISC as f64,
                "{name} {what}: {per:.0} bytes per disc: the bound is loose"
            );
        }
    }
}
