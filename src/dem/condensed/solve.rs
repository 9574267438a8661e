//! The condensation of the linearised network (see the parent module's doc): `K = −A_u`
//! assembled in compressed sparse columns, regularised where it has no stiffness, factorised
//! (Cholesky or LU, the symbolic analyses kept in the scratch), solved for the four load
//! columns with one step of iterative refinement, and `Σ_F + Σ_u K⁻¹ A_F`.

use super::{CondensedScratch, Operator};
use crate::error::{Error, Result};
use faer::sparse::linalg::solvers::{Llt, Lu, SymbolicLlt, SymbolicLu};
use faer::sparse::{SparseColMatRef, SymbolicSparseColMat};

/// What a condensation gives: `∂Σ/∂F = Σ_F + Σ_u K⁻¹ A_F` (row m = Σ component, column kL),
/// the solution `X = K⁻¹ A_F` (the unknowns per `ΔF_kL`, four columns, column-major), the
/// relative residual of the unregularised equations, and the unknowns without stiffness.
pub(super) struct Condensation {
    pub dsig: [[f64; 4]; 4],
    pub x: Vec<f64>,
    pub residual: f64,
    pub floppy: usize,
}

/// The condensation of `op` (see [`Condensation`]).
pub(super) fn condense(op: &Operator, scratch: &mut CondensedScratch) -> Result<Condensation> {
    let n = op.dofs;
    if n == 0 {
        return Ok(Condensation { dsig: op.sf, x: Vec::new(), residual: 0.0, floppy: 0 });
    }
    let k = assemble_k(op);
    let diag: Vec<usize> = (0..n)
        .map(|c| (k.col_ptr[c]..k.col_ptr[c + 1]).find(|&e| k.row_idx[e] == c).expect("a diagonal entry"))
        .collect();
    // Unknowns without stiffness (below 1e-8 of kn, or kn·r² for a rotation).
    let floppy: Vec<bool> = (0..n).map(|c| !(k.vals[diag[c]].abs() > 1e2 * op.reg[c])).collect();
    let n_floppy = floppy.iter().filter(|&&f| f).count();
    let same = scratch.col_ptr == k.col_ptr && scratch.row_idx == k.row_idx;
    if !same {
        // A new pattern: the symbolic analyses of the old one do not apply.
        scratch.col_ptr.clone_from(&k.col_ptr);
        scratch.row_idx.clone_from(&k.row_idx);
        scratch.lu = None;
        scratch.llt = None;
    }
    let sym = SymbolicSparseColMat::new_checked(n, n, k.col_ptr.clone(), None, k.row_idx.clone());
    let (x, everywhere) = solve_regularised(scratch, op, &sym, &k.vals, &diag, &floppy)?;
    let residual = unregularised_residual(op, &k, &x);
    let dsig = condensed_sum(op, &x);
    Ok(Condensation { dsig, x, residual, floppy: n_floppy + if everywhere { n } else { 0 } })
}

/// K in compressed sparse columns (rows sorted in each column, one entry per position).
struct Csc {
    col_ptr: Vec<usize>,
    row_idx: Vec<usize>,
    vals: Vec<f64>,
}

/// `K = −A_u`, summed per entry in the order of the triplets sorted by column, then row, with an
/// explicit (zero) diagonal entry in every column for the regularisation.
fn assemble_k(op: &Operator) -> Csc {
    let n = op.dofs;
    let mut trip: Vec<(usize, usize, f64)> = op.au.iter().map(|&(r, c, v)| (c, r, -v)).collect();
    trip.extend((0..n).map(|k| (k, k, 0.0)));
    trip.sort_by_key(|a| (a.0, a.1));
    let mut col_ptr = vec![0usize; n + 1];
    let (mut row_idx, mut vals): (Vec<usize>, Vec<f64>) = (Vec::with_capacity(trip.len()), Vec::new());
    let mut last = (usize::MAX, usize::MAX);
    for &(c, r, v) in &trip {
        if (c, r) == last {
            *vals.last_mut().expect("an entry") += v;
        } else {
            row_idx.push(r);
            vals.push(v);
            col_ptr[c + 1] = row_idx.len();
            last = (c, r);
        }
    }
    for c in 0..n {
        col_ptr[c + 1] = col_ptr[c + 1].max(col_ptr[c]);
    }
    Csc { col_ptr, row_idx, vals }
}

/// `K X = A_F` regularised on the floppy unknowns only (the others keep the exact equations,
/// and B its exact symmetry); if K is singular even so (a mechanism of several unknowns), on
/// every unknown. Returns X (four columns, column-major) and whether every unknown was
/// regularised.
fn solve_regularised(
    scratch: &mut CondensedScratch,
    op: &Operator,
    sym: &SymbolicSparseColMat<usize>,
    vals: &[f64],
    diag: &[usize],
    floppy: &[bool],
) -> Result<(Vec<f64>, bool)> {
    for all in [false, true] {
        let mut kreg = vals.to_vec();
        for c in 0..op.dofs {
            if all || floppy[c] {
                kreg[diag[c]] += op.reg[c];
            }
        }
        match solve_refined(scratch, op, sym, &kreg) {
            Ok((v, res)) if v.iter().all(|x| x.is_finite()) && (all || res <= 1e-8) => return Ok((v, all)),
            _ if !all => continue,
            Ok(_) => break,
            Err(e) => return Err(e),
        }
    }
    Err(Error::NonFinite("condensed tangent: the network's equations have no finite solution".into()))
}

/// The relative residual of the unregularised equations `K X = A_F`: the largest over the four
/// load columns kL (with a load) of `‖K X_kL − A_F,kL‖ / ‖A_F,kL‖`.
fn unregularised_residual(op: &Operator, k: &Csc, x: &[f64]) -> f64 {
    let n = op.dofs;
    let Csc { col_ptr, row_idx, vals } = k;
    let mut res: f64 = 0.0;
    for kl in 0..4 {
        let xs = &x[kl * n..(kl + 1) * n];
        let mut r: Vec<f64> = op.af.iter().map(|a| -a[kl]).collect();
        for c in 0..n {
            for e in col_ptr[c]..col_ptr[c + 1] {
                r[row_idx[e]] += vals[e] * xs[c];
            }
        }
        let num = r.iter().map(|v| v * v).sum::<f64>().sqrt();
        let den = op.af.iter().map(|a| a[kl] * a[kl]).sum::<f64>().sqrt();
        if den > 0.0 {
            res = res.max(num / den);
        }
    }
    res
}

/// `∂Σ_m/∂F_kL = Σ_F[m][kL] + Σ_c Σ_u[c][m] X_kL[c]`, from the solution X of `K X = A_F`.
fn condensed_sum(op: &Operator, x: &[f64]) -> [[f64; 4]; 4] {
    let n = op.dofs;
    let mut out = op.sf;
    for kl in 0..4 {
        let xs = &x[kl * n..(kl + 1) * n];
        for (c, su) in op.su.iter().enumerate() {
            for m in 0..4 {
                out[m][kl] += su[m] * xs[c];
            }
        }
    }
    out
}

/// `kreg X = A_F` (four columns, column-major), with one step of iterative refinement (the
/// solve's round-off, which cond(K) amplifies, would otherwise show in B), and the relative
/// residual left.
fn solve_refined(
    scratch: &mut CondensedScratch,
    op: &Operator,
    sym: &SymbolicSparseColMat<usize>,
    kreg: &[f64],
) -> Result<(Vec<f64>, f64)> {
    use faer::linalg::solvers::Solve;
    let n = op.dofs;
    let a = SparseColMatRef::new(sym.as_ref(), kreg);
    let f = factor(scratch, op.report.symmetric, sym, a)?;
    let solve = |v: &mut [f64]| {
        let m = faer::MatMut::from_column_major_slice_mut(v, n, 4);
        match &f {
            Factor::Llt(l) => l.solve_in_place(m),
            Factor::Lu(l) => l.solve_in_place(m),
        }
    };
    let rhs: Vec<f64> = (0..4).flat_map(|kl| op.af.iter().map(move |r| r[kl])).collect();
    let mut x = rhs.clone();
    solve(&mut x);
    let (col_ptr, row_idx) = (sym.col_ptr(), sym.row_idx());
    // r = A_F − kreg X, column by column.
    let residual = |x: &[f64]| {
        let mut r = rhs.clone();
        for kl in 0..4 {
            let (xs, rs) = (&x[kl * n..(kl + 1) * n], &mut r[kl * n..(kl + 1) * n]);
            for c in 0..n {
                for k in col_ptr[c]..col_ptr[c + 1] {
                    rs[row_idx[k]] -= kreg[k] * xs[c];
                }
            }
        }
        r
    };
    let mut d = residual(&x);
    solve(&mut d);
    x.iter_mut().zip(&d).for_each(|(xv, dv)| *xv += dv);
    let left = residual(&x);
    let den = rhs.iter().map(|v| v * v).sum::<f64>().sqrt().max(f64::MIN_POSITIVE);
    let res = left.iter().map(|v| v * v).sum::<f64>().sqrt() / den;
    Ok((x, if res.is_finite() { res } else { f64::INFINITY }))
}

/// A numeric factorisation of K.
// One value per evaluation, held on the stack for its solves: boxing the larger variant would
// only add an allocation.
#[allow(clippy::large_enum_variant)]
enum Factor {
    Llt(Llt<usize, f64>),
    Lu(Lu<usize, f64>),
}

/// The factorisation of `a`: Cholesky where `symmetric` (LU if it is not positive definite
/// after all, e.g. a tensile unclipped contact), else LU; the symbolic analyses kept in `scratch`.
fn factor(
    scratch: &mut CondensedScratch,
    symmetric: bool,
    sym: &SymbolicSparseColMat<usize>,
    a: SparseColMatRef<'_, usize, f64>,
) -> Result<Factor> {
    let bad = |e: String| Error::NonFinite(format!("condensed tangent: {e}"));
    if symmetric {
        if scratch.llt.is_none() {
            scratch.llt =
                Some(SymbolicLlt::try_new(sym.as_ref(), faer::Side::Lower).map_err(|e| bad(format!("{e:?}")))?);
            scratch.analyses += 1;
        }
        let s = scratch.llt.clone().expect("a symbolic factorisation");
        if let Ok(llt) = Llt::try_new_with_symbolic(s, a, faer::Side::Lower) {
            return Ok(Factor::Llt(llt));
        }
    }
    if scratch.lu.is_none() {
        scratch.lu = Some(SymbolicLu::try_new(sym.as_ref()).map_err(|e| bad(format!("{e:?}")))?);
        scratch.analyses += 1;
    }
    let s = scratch.lu.clone().expect("a symbolic factorisation");
    Lu::try_new_with_symbolic(s, a).map(Factor::Lu).map_err(|e| bad(format!("singular network ({e:?})")))
}
