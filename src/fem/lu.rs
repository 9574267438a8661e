//! The sparse pattern of a mesh's stiffness (compressed sparse columns, built once) and its LU
//! factorisation with faer: symbolic analysis once per pattern, numeric factorisation per
//! Newton iteration. faer is built without its `rayon` feature, so factorisation and solves
//! are sequential and their results do not depend on the thread count.

use crate::error::{Error, Result};
use faer::sparse::linalg::solvers::{Lu, SymbolicLu};
use faer::sparse::{SparseColMatRef, SymbolicSparseColMat};

/// A square sparsity pattern in CSC form, rows sorted within each column.
pub struct Pattern {
    n: usize,
    sym: SymbolicSparseColMat<usize>,
}

impl Pattern {
    /// The pattern of a mesh with two interleaved dofs per node (`2n`, `2n + 1`): dofs of two
    /// nodes are coupled when the nodes share a cell. Built from node adjacency (nen² entries
    /// per cell), then expanded to dofs.
    pub fn from_cells<'a>(n_nodes: usize, cells: impl Iterator<Item = &'a [usize]>) -> Result<Pattern> {
        let mut adj: Vec<Vec<usize>> = vec![Vec::new(); n_nodes];
        for c in cells {
            for &a in c {
                adj[a].extend_from_slice(c);
            }
        }
        let n = 2 * n_nodes;
        let mut col_ptr = Vec::with_capacity(n + 1);
        let mut row_idx = Vec::new();
        col_ptr.push(0);
        for a in adj.iter_mut() {
            a.sort_unstable();
            a.dedup();
            for _ in 0..2 {
                row_idx.extend(a.iter().flat_map(|&m| [2 * m, 2 * m + 1]));
                col_ptr.push(row_idx.len());
            }
        }
        let sym = SymbolicSparseColMat::new_checked(n, n, col_ptr, None, row_idx);
        Ok(Pattern { n, sym })
    }
    /// Order of the matrix.
    pub fn n(&self) -> usize {
        self.n
    }
    /// Stored entries.
    pub fn nnz(&self) -> usize {
        self.sym.row_idx().len()
    }
    /// Column pointers (CSC).
    pub fn col_ptr(&self) -> &[usize] {
        self.sym.col_ptr()
    }
    /// Row indices (CSC, sorted per column).
    pub fn row_idx(&self) -> &[usize] {
        self.sym.row_idx()
    }
    /// Position of entry (row, col) in the value array.
    pub fn position(&self, row: usize, col: usize) -> Option<usize> {
        let (a, b) = (self.col_ptr()[col], self.col_ptr()[col + 1]);
        self.row_idx()[a..b].binary_search(&row).ok().map(|k| a + k)
    }
}

/// LU factors of matrices of one pattern.
pub struct SparseLu {
    symbolic: SymbolicLu<usize>,
    numeric: Option<Lu<usize, f64>>,
}

impl SparseLu {
    /// Symbolic analysis (fill-reducing ordering, elimination structure) of `pattern`.
    pub fn new(pattern: &Pattern) -> Result<Self> {
        let symbolic = SymbolicLu::try_new(pattern.sym.as_ref())
            .map_err(|e| Error::Runtime(format!("sparse LU: symbolic analysis failed: {e:?}")))?;
        Ok(SparseLu { symbolic, numeric: None })
    }
    /// Numeric factorisation of the matrix with `values` on `pattern`. A structurally or
    /// numerically singular matrix is a [`Error::NonFinite`] failure (a smaller step may cure it).
    pub fn factor(&mut self, pattern: &Pattern, values: &[f64]) -> Result<()> {
        self.numeric = None;
        let a = SparseColMatRef::new(pattern.sym.as_ref(), values);
        let lu = Lu::try_new_with_symbolic(self.symbolic.clone(), a)
            .map_err(|e| Error::NonFinite(format!("sparse LU: the tangent is singular ({e:?})")))?;
        self.numeric = Some(lu);
        Ok(())
    }
    /// Solves `A x = b` in place with the last factors; a non-finite solution (a zero pivot) is
    /// a [`Error::NonFinite`] failure.
    pub fn solve_in_place(&self, b: &mut [f64]) -> Result<()> {
        use faer::linalg::solvers::Solve;
        let lu = self.numeric.as_ref().ok_or_else(|| Error::Runtime("sparse LU: no factors".into()))?;
        let n = b.len();
        lu.solve_in_place(faer::MatMut::from_column_major_slice_mut(b, n, 1));
        if b.iter().all(|v| v.is_finite()) {
            Ok(())
        } else {
            Err(Error::NonFinite("sparse LU: the tangent is singular (non-finite solution)".into()))
        }
    }
}
