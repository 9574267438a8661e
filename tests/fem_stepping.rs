//! Load stepping: cut-back on recoverable material failures lands on the nominal λ values and
//! matches a run with smaller steps; a problem that cannot succeed fails with a typed error;
//! a run resumes from a serialised checkpoint to the same result.

mod fem_common;
use fem_common::*;
use femxdem::fem::{Dirichlet, ElementKind, Loads, Solver, State, Stepping};
use femxdem::material::{Batch, Material, MaterialBatch, NeoHookean, Par, Response, Want};
use femxdem::math::{flat, unflat, Mat2};
use femxdem::{Error, Result};

/// A neo-Hookean point that "does not settle" when the trial F is farther than `max_jump`
/// (Frobenius) from its committed F, as an REV may fail on too large an increment.
#[derive(Clone)]
struct Fragile {
    law: NeoHookean,
    max_jump: f64,
    committed: Mat2,
    trial: Mat2,
}

impl Fragile {
    fn new(max_jump: f64) -> Self {
        Fragile {
            law: NeoHookean { lambda: 3.0, mu: 1.0 },
            max_jump,
            committed: Mat2::identity(),
            trial: Mat2::identity(),
        }
    }
}

impl Material for Fragile {
    type Scratch = ();
    fn evaluate(&mut self, f: &Mat2, want: Want, s: &mut (), par: Par) -> Result<Response> {
        if (f - self.committed).norm() > self.max_jump {
            return Err(Error::NotSettled(format!("increment {} too large", (f - self.committed).norm())));
        }
        self.trial = *f;
        self.law.evaluate(f, want, s, par)
    }
    fn commit(&mut self) {
        self.committed = self.trial;
    }
    fn rollback(&mut self) {
        self.trial = self.committed;
    }
    fn save(&self) -> Result<Vec<u8>> {
        Ok(bincode::serialize(&flat(&self.committed)).unwrap())
    }
    fn restore(&mut self, bytes: &[u8]) -> Result<()> {
        let f: [f64; 4] = bincode::deserialize(bytes).map_err(|e| Error::Runtime(e.to_string()))?;
        self.committed = unflat(&f);
        self.trial = self.committed;
        Ok(())
    }
}

fn problem() -> Solver {
    let mesh = rect(ElementKind::Q4, [1.0, 1.0], [4, 4]);
    let loads = Loads {
        dirichlet: vec![
            Dirichlet::components("bottom", Some(0.0), Some(0.0)),
            Dirichlet::components("top", Some(0.2), Some(-0.2)),
        ],
        ..Default::default()
    };
    Solver::new(mesh, loads, None).unwrap()
}

/// u at each nominal λ, and the accepted steps' (λ, cut-backs).
type Path = (Vec<(f64, Vec<f64>)>, Vec<(f64, usize)>);

/// Runs to λ = 1.
fn run(s: &mut Solver, batch: &mut dyn MaterialBatch, steps: usize) -> Result<Path> {
    let mut nominal = Vec::new();
    let mut all = Vec::new();
    let st = Stepping { steps, ..Default::default() };
    s.run(batch, &st, |s, _, a| {
        all.push((a.lambda, a.cutbacks));
        if a.nominal.is_some() {
            nominal.push((a.lambda, s.displacement().to_vec()));
        }
        Ok(())
    })?;
    Ok((nominal, all))
}

#[test]
fn cut_back_recovers_and_lands_on_the_nominal_values() {
    let mut s = problem();
    let mut batch = Batch::new(vec![Fragile::new(0.06); s.n_points()]);
    let (nominal, all) = run(&mut s, &mut batch, 2).unwrap();
    eprintln!("accepted (λ, cut-backs): {all:?}");
    assert!(all.iter().map(|a| a.1).sum::<usize>() > 0, "the test must need cut-backs");
    assert!(all.len() > 2);
    assert_eq!(nominal.iter().map(|n| n.0).collect::<Vec<_>>(), [0.5, 1.0]);
    // A run with small enough steps needs no cut-back, and agrees at λ = 1/2 and 1.
    let mut s8 = problem();
    let mut batch8 = Batch::new(vec![Fragile::new(0.06); s8.n_points()]);
    let (nominal8, all8) = run(&mut s8, &mut batch8, 16).unwrap();
    assert!(all8.iter().all(|a| a.1 == 0));
    for (lam, u) in &nominal {
        let (_, u8) = nominal8.iter().find(|n| n.0 == *lam).unwrap();
        let d = u.iter().zip(u8).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
        assert!(d < 1e-9, "λ = {lam}: {d:e}");
    }
}

#[test]
fn a_problem_that_cannot_succeed_fails_with_a_typed_error() {
    let mut s = problem();
    let mut batch = Batch::new(vec![Fragile::new(0.0); s.n_points()]);
    let e = run(&mut s, &mut batch, 2).unwrap_err();
    let msg = e.to_string();
    eprintln!("{msg}");
    assert!(matches!(e, Error::Runtime(_)) && !e.is_recoverable(), "{e:?}");
    assert!(msg.contains("load step 1 of 2") && msg.contains("λ = 0"), "{msg}");
    assert_eq!(s.lambda(), 0.0);
}

#[test]
fn a_run_resumes_from_a_checkpoint() {
    // Uninterrupted.
    let mut s = problem();
    let mut batch = Batch::new(vec![Fragile::new(0.06); s.n_points()]);
    run(&mut s, &mut batch, 4).unwrap();
    let u_ref = s.displacement().to_vec();
    // Stopped after the second nominal step, its state serialised, resumed in a new solver.
    let mut s1 = problem();
    let mut batch1 = Batch::new(vec![Fragile::new(0.06); s1.n_points()]);
    let mut saved = None;
    let st = Stepping { steps: 4, ..Default::default() };
    let e = s1
        .run(&mut batch1 as &mut dyn MaterialBatch, &st, |s, b, a| {
            if a.nominal == Some(2) {
                saved = Some(serde_json::to_string(&s.state(b)?).unwrap());
                return Err(Error::Stopped("checkpoint".into()));
            }
            Ok(())
        })
        .unwrap_err();
    assert!(matches!(e, Error::Stopped(_)));
    let state: State = serde_json::from_str(&saved.unwrap()).unwrap();
    assert_eq!((state.step, state.lambda), (2, 0.5));
    let mut s2 = problem();
    let mut batch2 = Batch::new(vec![Fragile::new(0.06); s2.n_points()]);
    s2.restore(&state, &mut batch2).unwrap();
    let (nominal, _) = run(&mut s2, &mut batch2, 4).unwrap();
    assert_eq!(nominal.iter().map(|n| n.0).collect::<Vec<_>>(), [0.75, 1.0]);
    assert!(s2.displacement().iter().zip(&u_ref).all(|(a, b)| a.to_bits() == b.to_bits()));
}

/// A body without supports has a singular tangent (rigid-body modes): the run ends with a
/// typed error once the cut-back is exhausted, at once, not with a panic or a hang.
#[test]
fn a_body_without_supports_is_refused_before_any_solve() {
    let mesh = rect(ElementKind::Q4, [1.0, 1.0], [3, 3]);
    let pressure = vec![femxdem::fem::Pressure { tag: "top".into(), p: 0.1, follower: false, ramp: true }];
    let e = Solver::new(mesh.clone(), Loads { pressure, ..Default::default() }, None).err().unwrap();
    assert!(matches!(&e, Error::Input { field, .. } if field == "dirichlet") && e.to_string().contains("in x"), "{e}");
    // Rollers on the bottom only (u_y = 0): free in x.
    let rollers = vec![femxdem::fem::Dirichlet::components("bottom", None, Some(0.0))];
    let e = Solver::new(mesh.clone(), Loads { dirichlet: rollers, ..Default::default() }, None).err().unwrap();
    assert!(e.to_string().contains("in x") && e.exit_code() == 2, "{e}");
    // Both sides held in x only: free in y.
    let sides = vec![
        femxdem::fem::Dirichlet::components("left", Some(0.0), None),
        femxdem::fem::Dirichlet::components("right", Some(0.01), None),
    ];
    let e = Solver::new(mesh.clone(), Loads { dirichlet: sides, ..Default::default() }, None).err().unwrap();
    assert!(e.to_string().contains("in y"), "{e}");
    // The bottom on rollers and one corner pinned in x: well posed, and it solves.
    let mut m = mesh;
    m.add_point_tag("pin", "bottom", [0.0, 0.0]).unwrap();
    let ok = vec![
        femxdem::fem::Dirichlet::components("bottom", None, Some(0.0)),
        femxdem::fem::Dirichlet::components("pin", Some(0.0), None),
        femxdem::fem::Dirichlet::components("top", None, Some(-0.01)),
    ];
    let mut s = Solver::new(m, Loads { dirichlet: ok, ..Default::default() }, None).unwrap();
    let mut batch = Batch::new(vec![NeoHookean { lambda: 2.0, mu: 1.0 }; s.n_points()]);
    s.run(&mut batch as &mut dyn MaterialBatch, &Stepping::default(), |_, _, _| Ok(())).unwrap();
}

/// A mesh whose parts are joined at one node only is a mechanism (a hinge): refused before any
/// solve, by the stiffness of a reference material, though each part's rigid modes are held.
#[test]
fn a_hinged_mesh_is_refused_as_a_mechanism() {
    // Two unit squares (Q4) sharing the node (1, 1): the upper one can rotate about it.
    let nodes = vec![[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0], [2.0, 1.0], [2.0, 2.0], [1.0, 2.0]];
    let cells = vec![0, 1, 2, 3, 2, 4, 5, 6];
    let mut tags = std::collections::BTreeMap::new();
    tags.insert("bottom".to_string(), vec![vec![0, 1]]);
    let mesh = femxdem::fem::Mesh::new("(hinge)", ElementKind::Q4, nodes, cells, tags).unwrap();
    let fix = vec![femxdem::fem::Dirichlet::components("bottom", Some(0.0), Some(0.0))];
    let e = Solver::new(mesh, Loads { dirichlet: fix, ..Default::default() }, None).err().unwrap();
    assert!(e.exit_code() == 2 && e.to_string().contains("mechanism"), "{e}");
}

/// A rule too weak for the element (T6 with one point) is refused naming quadrature_degree.
#[test]
fn a_rule_too_weak_for_the_element_is_refused() {
    let mesh = rect(ElementKind::T6, [1.0, 1.0], [2, 2]);
    let fix = vec![femxdem::fem::Dirichlet::components("bottom", Some(0.0), Some(0.0))];
    let e = Solver::new(mesh.clone(), Loads { dirichlet: fix.clone(), ..Default::default() }, Some(1)).err().unwrap();
    assert!(matches!(&e, Error::Input { field, .. } if field == "quadrature_degree"), "{e}");
    assert!(Solver::new(mesh, Loads { dirichlet: fix, ..Default::default() }, Some(2)).is_ok());
}

/// A point whose tangent vanishes (a mechanism of the material, not of the data): the Newton
/// solve meets a singular matrix, every cut-back meets it again, and the run fails with a
/// runtime error (exit 1) naming the load step, never with displacements of 1e11.
#[derive(Clone)]
struct Floppy;

impl Material for Floppy {
    type Scratch = ();
    fn evaluate(&mut self, f: &Mat2, _: Want, _: &mut (), _: Par) -> Result<Response> {
        Ok(Response { p: (f - Mat2::identity()) * 1e-3, b: Some([0.0; 16]) })
    }
    fn commit(&mut self) {}
    fn rollback(&mut self) {}
    fn save(&self) -> Result<Vec<u8>> {
        Ok(Vec::new())
    }
    fn restore(&mut self, _: &[u8]) -> Result<()> {
        Ok(())
    }
}

#[test]
fn a_singular_material_tangent_fails_with_a_runtime_error_naming_the_step() {
    let mut s = problem();
    let mut batch = Batch::new(vec![Floppy; s.n_points()]);
    let st = Stepping { steps: 2, ..Default::default() };
    let e = s.run(&mut batch as &mut dyn MaterialBatch, &st, |_, _, _| Ok(())).unwrap_err();
    assert_eq!(e.exit_code(), 1, "{e}");
    assert!(e.to_string().contains("load step 1 of 2") && e.to_string().contains("singular"), "{e}");
    assert!(s.displacement().iter().all(|u| *u == 0.0), "no step was accepted");
}

/// A step that fails again and again is given up after `max_cutbacks` cut-backs, naming the
/// step and the setting: a `min_fraction` of 1e-6 with regrowth would otherwise loop for long.
#[test]
fn cut_backs_are_bounded_per_step() {
    let mut s = problem();
    let mut batch = Batch::new(vec![Fragile::new(1e-9); s.n_points()]);
    let st = Stepping { steps: 2, min_fraction: 1e-6, max_cutbacks: 5, ..Default::default() };
    let e = s.run(&mut batch as &mut dyn MaterialBatch, &st, |_, _, _| Ok(())).unwrap_err();
    assert_eq!(e.exit_code(), 1, "{e}");
    assert!(
        e.to_string().contains("6 cut-backs (max_cutbacks = 5)") && e.to_string().contains("load step 1 of 2"),
        "{e}"
    );
    let st = Stepping { steps: 2, min_fraction: 1e-7, ..Default::default() };
    assert_eq!(s.run(&mut batch as &mut dyn MaterialBatch, &st, |_, _, _| Ok(())).unwrap_err().exit_code(), 2);
}

/// Every state a run passes inside its steps: after each Newton iteration that did not end its
/// solve, the state of the last accepted (sub)step and where the step stood, serialised; and
/// every accepted step.
#[derive(Default)]
struct Record {
    inside: Vec<Vec<u8>>,
    accepted: Vec<femxdem::fem::AcceptedStep>,
}

impl femxdem::fem::StepHooks for Record {
    fn accepted(&mut self, _: &Solver, _: &dyn MaterialBatch, a: &femxdem::fem::AcceptedStep) -> Result<()> {
        self.accepted.push(a.clone());
        Ok(())
    }
    fn iteration(&mut self, s: &Solver, b: &dyn MaterialBatch, it: &femxdem::fem::Iterate) -> Result<()> {
        self.inside.push(bincode::serialize(&(s.state(b)?, s.in_step(it))).unwrap());
        Ok(())
    }
}

/// An accepted step without its count in the run that accepted it.
fn without_count(a: &femxdem::fem::AcceptedStep) -> femxdem::fem::AcceptedStep {
    femxdem::fem::AcceptedStep { count: 0, ..a.clone() }
}

#[test]
fn a_run_resumes_inside_a_step_at_its_newton_iterate_bit_for_bit() {
    let st = Stepping {
        steps: 2,
        newton: femxdem::fem::NewtonSettings { residual_rtol: 1e-12, aitken: true, ..Default::default() },
        ..Default::default()
    };
    let mut s = problem();
    let mut batch = Batch::new(vec![Fragile::new(0.06); s.n_points()]);
    let mut full = Record::default();
    s.run_with(&mut batch, &st, &mut full).unwrap();
    let cut = full.accepted.iter().filter(|a| a.cutbacks > 0).count();
    let sub = full.accepted.iter().filter(|a| a.nominal.is_none()).count();
    assert!(cut > 0 && sub > 0 && full.inside.len() > 6, "the test must cut back and iterate");
    for (k, bytes) in full.inside.iter().enumerate() {
        let (state, at): (State, femxdem::fem::InStep) = bincode::deserialize(bytes).unwrap();
        let it = at.iterate.as_ref().unwrap();
        let mut s2 = problem();
        let mut batch2 = Batch::new(vec![Fragile::new(0.06); s2.n_points()]);
        s2.restore(&state, &mut batch2).unwrap();
        s2.restore_in_step(&at, &mut batch2).unwrap();
        let mut resumed = Record::default();
        s2.run_with(&mut batch2, &st, &mut resumed).unwrap();
        // The resumed run accepts the steps the full run accepted after the checkpoint, the
        // same in every bit: λ, cut-backs, the Newton report (residuals from R_0), reactions.
        let tail = &full.accepted[full.accepted.len() - resumed.accepted.len()..];
        assert!(tail[0].lambda > state.lambda && tail[0].newton.iterations >= it.report.iterations, "checkpoint {k}");
        let (a, b): (Vec<_>, Vec<_>) =
            (resumed.accepted.iter().map(without_count).collect(), tail.iter().map(without_count).collect());
        assert_eq!(a, b, "checkpoint {k}");
        assert!(s2.displacement().iter().zip(s.displacement()).all(|(x, y)| x.to_bits() == y.to_bits()));
        // And passes through the same states inside its steps, after the one it resumed at.
        assert_eq!(resumed.inside, full.inside[k + 1..], "checkpoint {k}");
    }
}

#[test]
fn an_inconsistent_newton_iterate_is_refused() {
    let st = Stepping { steps: 2, ..Default::default() };
    let mut s = problem();
    let mut batch = Batch::new(vec![Fragile::new(0.06); s.n_points()]);
    let mut full = Record::default();
    s.run_with(&mut batch, &st, &mut full).unwrap();
    let (state, at): (State, femxdem::fem::InStep) = bincode::deserialize(&full.inside[0]).unwrap();
    let edit = |f: &dyn Fn(&mut femxdem::fem::SavedIterate)| {
        let mut at = at.clone();
        f(at.iterate.as_mut().unwrap());
        let mut s2 = problem();
        let mut batch2 = Batch::new(vec![Fragile::new(0.06); s2.n_points()]);
        s2.restore(&state, &mut batch2).unwrap();
        s2.restore_in_step(&at, &mut batch2).and_then(|_| s2.run_with(&mut batch2, &st, &mut Record::default()))
    };
    let short = edit(&|i| i.u.pop().map_or((), |_| ())).unwrap_err();
    assert!(short.exit_code() == 2 && short.to_string().contains("in_step.iterate.u"), "{short}");
    let report = edit(&|i| i.report.residuals.clear()).unwrap_err();
    assert!(report.exit_code() == 2 && report.to_string().contains("inconsistent Newton iterate"), "{report}");
    let mut many = at.clone();
    many.attempts = st.max_cutbacks + 1;
    let mut s2 = problem();
    let mut batch2 = Batch::new(vec![Fragile::new(0.06); s2.n_points()]);
    s2.restore(&state, &mut batch2).unwrap();
    s2.restore_in_step(&many, &mut batch2).unwrap();
    let e = s2.run_with(&mut batch2, &st, &mut Record::default()).unwrap_err();
    assert!(e.exit_code() == 2 && e.to_string().contains("in_step.attempts"), "{e}");
    let other = edit(&|i| i.lambda *= 0.75).unwrap_err();
    assert!(other.exit_code() == 2 && other.to_string().contains("towards λ"), "{other}");
}
