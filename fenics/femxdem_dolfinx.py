"""femxdem material points in dolfinx 0.5.2: FE² with a femxdem batch at the quadrature points.

A reusable helper (``Fe2Solver``) for a plane-strain, total-Lagrangian problem in dolfinx
0.5.2 whose material is a femxdem batch (``femxdem.RevBatch``, ``NeoHookeanBatch``, ...) or a
UFL stress law:

- P (first Piola–Kirchhoff) and A = dP/dF live in quadrature spaces (a TensorElement and a
  16-component VectorElement "Quadrature", scheme "default", degree q);
- F = I + grad u is evaluated at the quadrature points of the *owned* cells
  (``fem.Expression.eval``), and the batch is called once per Newton iteration;
- residual R = ∫ P : grad v dX − external work, Jacobian J = ∫ grad v : A : grad du dX,
  follower pressures on the current normal, n da = cof(F) N dA (positive inward, with their
  load stiffness), or dead ones on N dA;
- Newton is PETSc's SNES ("newtonls", full step, LU by MUMPS) with femxdem's pieces as its
  callbacks: Dirichlet rows and columns replaced with a unit diagonal and the prescribed increment
  lifted into the first iteration, femxdem's convergence test (``‖R‖ ≤ max(rtol ‖R0‖, atol)``
  over the free dofs or ``‖δu‖ ≤ increment_rtol ‖u‖``; dolfinx 0.5.2's ``NewtonSolver`` does not
  let Python replace its test), modified Newton (the first Jacobian and its factors kept),
  optional Aitken relaxation (the line search's pre-check);
- what no nonlinear solver holds stays here: load stepping with cut-back (halve on a failed
  increment, regrow ×2, never past the next nominal step), commit on convergence and rollback on
  failure, checkpoints and atomic writes;
- reactions: for each Dirichlet tag, Σ over its nodes of R = f_int − f_ext, the force the
  support exerts on the body (negative y on a top platen that compresses it), as femxdem's
  ``reaction.csv``; ``gauss.csv`` as femxdem's, by global Gauss-point index.

Under MPI each rank evaluates only the points of the cells it owns. A problem file of
``femxdem fe2`` runs as it is through :func:`solve_problem` (the scripts ``biaxial_fe2.py``,
``shear_fe2.py`` and ``neohookean.py`` beside this file); dolfinx quadrature points are
matched to femxdem Gauss points by coordinates (:func:`match_points`), so each REV gets the
seed of the native run's point.
"""

import hashlib
import io
import json
import os
import signal
import sys
import time

import numpy as np
import ufl
import basix
from mpi4py import MPI
from petsc4py import PETSc
import dolfinx
from dolfinx import fem, mesh as dmesh
import dolfinx.fem.petsc  # noqa: F401  (fem.petsc)

import femxdem

REACTION_HEADER = "step,load,tag,reaction_x,reaction_y,newton_iters,wall_s"
GAUSS_HEADER = "step,point,x,y,F11,F12,F21,F22,P11,P12,P21,P22,p,q,detq_min,theta_crit"
NEWTON_DEFAULTS = dict(max_iterations=25, residual_rtol=1e-10, residual_atol=1e-12, increment_rtol=1e-10,
                       modified=False, aitken=False, max_strain_increment=0.0, displacement_rtol=0.0)


def fmt(x):
    """Shortest round-trip form of a float, as femxdem writes it (NaN, inf)."""
    x = float(x)
    if np.isnan(x):
        return "NaN"
    if np.isinf(x):
        return "inf" if x > 0 else "-inf"
    return repr(x)


def owned_cells(msh):
    """Indices of the cells this rank owns (int32)."""
    return np.arange(msh.topology.index_map(msh.topology.dim).size_local, dtype=np.int32)


def quadrature_points(msh, q):
    """Reference positions (m, 2) of the quadrature points (basix default rule of degree q) of
    the owned cells, cell-major: the order of the helper's batch."""
    X, _ = basix.make_quadrature(_basix_cell(msh), q)
    x = fem.Expression(ufl.SpatialCoordinate(msh), X).eval(owned_cells(msh))
    return x.reshape(-1, 2)


def match_points(xq, xg, tol=1e-12):
    """The index in xg (femxdem's Gauss points) of each point of xq (dolfinx's), matched by
    coordinates; fails loudly when a point has no match within tol, or two share one."""
    xq, xg = np.asarray(xq, float), np.asarray(xg, float)
    scale = max(1.0, float(np.abs(xg).max()))
    order = np.lexsort((xg[:, 1], xg[:, 0]))
    keys = xg[order]
    idx = np.empty(len(xq), dtype=np.int64)
    for k, p in enumerate(xq):
        lo = np.searchsorted(keys[:, 0], p[0] - 2 * tol * scale)
        hi = np.searchsorted(keys[:, 0], p[0] + 2 * tol * scale, side="right")
        cand = order[lo:hi]
        d = np.abs(xg[cand] - p).max(axis=1) if len(cand) else np.array([])
        ok = cand[d <= tol * scale] if len(cand) else cand
        if len(ok) != 1:
            near = np.abs(xg - p).max(axis=1).min()
            raise RuntimeError(f"dolfinx quadrature point {k} at {p.tolist()} has {len(ok)} femxdem Gauss "
                               f"point(s) within {tol:g} (nearest at {near:.3e})")
        idx[k] = ok[0]
    if len(np.unique(idx)) != len(idx):
        raise RuntimeError("two dolfinx quadrature points matched the same femxdem Gauss point")
    return idx


def point_tag(on, at):
    """femxdem's name of the point support ``"at": [x, y]`` on tag ``on`` (Rust's number format;
    no comma, so that the name stays one field of reaction.csv)."""
    def num(v):
        v = float(v)
        return str(int(v)) if v == int(v) and abs(v) < 1e15 else repr(v)
    return f"{on}@({num(at[0])} {num(at[1])})"


def _basix_cell(msh):
    return {"triangle": basix.CellType.triangle,
            "quadrilateral": basix.CellType.quadrilateral}[msh.topology.cell_type.name]


class Fe2Solver:
    """A plane-strain total-Lagrangian problem whose material is a femxdem batch (one point
    per owned quadrature point, in the order of :func:`quadrature_points`) or a UFL law.

    Args:
        msh: the dolfinx mesh (reference configuration).
        V: the displacement space (vector Lagrange, 2 components).
        q: quadrature degree (basix's default rule, as femxdem's).
        batch: a femxdem batch, or None with ``stress``.
        stress: a function F ↦ P (UFL) instead of a batch (a UFL material, Jacobian by
            ``ufl.derivative``).
        facet_tags: dolfinx MeshTags of the boundary facets, and ``tag_ids`` {name: marker}.
        dirichlet: femxdem-style supports, ``{"on": name, "ux": v, "uy": v}`` (either may be
            left out), ``{"on": name, "grad": [[..],[..]]}`` (u = λ H X), optionally with
            ``"at": [x, y]`` (only the tag's node at that point); reached at λ = 1.
        pressure: ``{"on": name, "value": p, "follower": bool, "ramp": bool}`` (positive
            inward; held from λ = 0 unless ramp).
        body: ``{"value": [bx, by], "ramp": bool}``, a body force per unit reference area.
        gauss_index: the global femxdem index of each local point (for gauss.csv).
    """

    def __init__(self, msh, V, q, batch=None, stress=None, facet_tags=None, tag_ids=None, dirichlet=(),
                 pressure=(), body=None, gauss_index=None, comm=None):
        if (batch is None) == (stress is None):
            raise ValueError("give either a femxdem batch or a UFL stress law")
        self.msh, self.V, self.q, self.batch = msh, V, q, batch
        self.comm = comm or msh.comm
        self.cells = owned_cells(msh)
        cell = msh.ufl_cell()
        X, _ = basix.make_quadrature(_basix_cell(msh), q)
        self.nq = X.shape[0]
        self.npts = len(self.cells) * self.nq
        if batch is not None and len(batch) != self.npts:
            raise ValueError(f"the batch has {len(batch)} points; this rank owns {self.npts} quadrature points")
        self.xq = quadrature_points(msh, q)
        self.gauss_index = np.arange(self.npts) if gauss_index is None else np.asarray(gauss_index)
        self.u = fem.Function(V, name="u")
        v, du = ufl.TestFunction(V), ufl.TrialFunction(V)
        F = ufl.Identity(2) + ufl.grad(self.u)
        self.F_expr = fem.Expression(F, X)
        dx = ufl.Measure("dx", domain=msh, metadata={"quadrature_degree": q, "quadrature_rule": "default"})
        if batch is not None:
            QP = ufl.TensorElement("Quadrature", cell, degree=q, quad_scheme="default")
            QA = ufl.VectorElement("Quadrature", cell, degree=q, dim=16, quad_scheme="default")
            self.P = fem.Function(fem.FunctionSpace(msh, QP), name="P")
            self.A = fem.Function(fem.FunctionSpace(msh, QA), name="A")
            gdu = ufl.grad(du)
            AdF = ufl.as_tensor([[sum(self.A[8 * i + 4 * J + 2 * k + L] * gdu[k, L] for k in range(2) for L in range(2))
                                  for J in range(2)] for i in range(2)])
            r_int = ufl.inner(self.P, ufl.grad(v)) * dx
            j_int = ufl.inner(AdF, ufl.grad(v)) * dx
            # Where point k's values go in x.array (the quadrature dofmap, cell-major).
            dofs = self.P.function_space.dofmap.list.array.reshape(-1, self.nq)[self.cells].ravel()
            self.iP = (dofs[:, None] * 4 + np.arange(4)).ravel()
            self.iA = (dofs[:, None] * 16 + np.arange(16)).ravel()
        else:
            r_int = ufl.inner(stress(F), ufl.grad(v)) * dx
            j_int = ufl.derivative(r_int, self.u, du)
        # External work: pressures.
        ds = ufl.Measure("ds", domain=msh, subdomain_data=facet_tags,
                         metadata={"quadrature_degree": 2 * V.ufl_element().degree() + 2})
        N = ufl.FacetNormal(msh)
        cof = ufl.det(F) * ufl.inv(F).T
        self.pressure = []
        r_ext = []
        for pl in pressure:
            c = fem.Constant(msh, PETSc.ScalarType(0.0))
            nda = cof * N if pl["follower"] else N
            r_ext.append(c * ufl.inner(nda, v) * ds(tag_ids[pl["on"]]))
            self.pressure.append((pl, c))
        if body is not None:
            self.body = (body, fem.Constant(msh, np.zeros(2)))
            r_ext.append(-ufl.inner(self.body[1], v) * dx)
        else:
            self.body = None
        r = r_int + sum(r_ext) if r_ext else r_int
        follower = [t for t, (pl, _) in zip(r_ext, self.pressure) if pl["follower"]]
        jac = j_int + sum(ufl.derivative(t, self.u, du) for t in follower) if follower else j_int
        self.R_form, self.J_form = fem.form(r), fem.form(jac)
        # Supports: per (tag, component) a bc with a value function in the collapsed space.
        fdim = msh.topology.dim - 1
        self.bcs, self.bc_values = [], []
        bs = V.dofmap.index_map_bs
        self.n_owned = V.dofmap.index_map.size_local * bs
        constrained = np.zeros(len(self.u.x.array), dtype=bool)
        self.subs = [V.sub(c).collapse() for c in range(2)]
        for d in dirichlet:
            facets = facet_tags.find(tag_ids[d["on"]])
            for c in range(2):
                Vc, _ = self.subs[c]
                dofs = fem.locate_dofs_topological((V.sub(c), Vc), fdim, facets)
                if d.get("at") is not None:
                    at = np.asarray(d["at"], float)
                    xd = Vc.tabulate_dof_coordinates()[dofs[1], :2]
                    keep = np.abs(xd - at).max(axis=1) <= 1e-12 * max(1.0, np.abs(at).max())
                    dofs = [dofs[0][keep], dofs[1][keep]]
                    if self.comm.allreduce(int(keep.sum()), op=MPI.SUM) == 0:
                        raise ValueError(f"dirichlet on {d['on']} at {d['at']}: no node of the tag there")
                if d.get("grad") is not None:
                    H = np.asarray(d["grad"], float)
                    val = (lambda H, c: lambda lam: (lambda x: lam * (H[c, 0] * x[0] + H[c, 1] * x[1])))(H, c)
                else:
                    comp = d.get("ux" if c == 0 else "uy")
                    if comp is None:
                        continue
                    val = (lambda w: lambda lam: (lambda x: np.full(x.shape[1], lam * w)))(float(comp))
                g = fem.Function(Vc)
                self.bcs.append(fem.dirichletbc(g, dofs, V.sub(c)))
                self.bc_values.append((g, val))
                constrained[dofs[0]] = True
        self.free_owned = ~constrained[: self.n_owned]
        # Reaction dofs: each Dirichlet tag's nodes (owned), per component.
        self.reaction_tags = []
        for d in dirichlet:
            name = d["on"] if d.get("at") is None else point_tag(d["on"], d["at"])
            if name in [t for t, _ in self.reaction_tags]:
                continue
            facets = facet_tags.find(tag_ids[d["on"]])
            comp = []
            for c in range(2):
                Vc = self.subs[c][0]
                dofs = fem.locate_dofs_topological((V.sub(c), Vc), fdim, facets)
                if d.get("at") is not None:
                    xd = Vc.tabulate_dof_coordinates()[dofs[1], :2]
                    at = np.asarray(d["at"], float)
                    dofs = [dofs[0][np.abs(xd - at).max(axis=1) <= 1e-12 * max(1.0, np.abs(at).max())]]
                comp.append(dofs[0][dofs[0] < self.n_owned])
            self.reaction_tags.append((name, comp))
        # Linear algebra: PETSc's SNES (see _newton).
        self.Jm = fem.petsc.create_matrix(self.J_form)
        self.b = fem.petsc.create_vector(self.R_form)
        self.R = np.zeros(self.n_owned)
        self.snes = self._newton()
        # State.
        self.u_conv = self.u.x.array.copy()
        self.lam, self.step, self.steps, self.dlambda = 0.0, 0, 0, 0.0
        self.F_conv = self.P_conv = None
        self.reactions = []
        self.timers = dict(F=0.0, material=0.0, write=0.0, assemble=0.0, solve=0.0, iterations=0)
        self.log = (lambda m: print(m, file=sys.stderr, flush=True)) if self.comm.rank == 0 else (lambda m: None)

    # -- assembly ------------------------------------------------------------------------------

    def _set_loads(self, lam):
        for pl, c in self.pressure:
            c.value = lam * pl["value"] if pl.get("ramp", False) else pl["value"]
        if self.body is not None:
            b, c = self.body
            c.value = np.asarray(b["value"], float) * (lam if b.get("ramp", False) else 1.0)
        for g, val in self.bc_values:
            g.interpolate(val(lam))
            g.x.scatter_forward()

    def _material(self, tangent):
        """F at the owned points → one batch call → P, A into their quadrature functions. A
        material failure on any rank is raised on every rank."""
        if self.batch is None:
            return
        t0 = time.perf_counter()
        F = self.F_expr.eval(self.cells).reshape(-1, 2, 2)
        t1 = time.perf_counter()
        err, status = None, 0
        try:
            P, A = self.batch.evaluate(F, tangent=tangent)
        except femxdem.Error as e:
            err, status = e, (1 if e.recoverable else 2)
        t2 = time.perf_counter()
        status = self.comm.allreduce(status, op=MPI.MAX)
        if status:
            if err is None:
                err = femxdem.MaterialError("a material point failed on another rank") if status == 1 else \
                    femxdem.RunError("a material point failed on another rank")
            raise err
        self.P.x.array[self.iP] = P.ravel()
        if A is not None:
            self.A.x.array[self.iA] = A.ravel()
        self.F_trial = F
        self.P_trial = P
        t3 = time.perf_counter()
        self.timers["F"] += t1 - t0
        self.timers["material"] += t2 - t1
        self.timers["write"] += t3 - t2

    def _assemble(self, tangent):
        """One material call (with the tangent A or without), then R = f_int − f_ext into self.b
        (all rows, ghosts summed) and its owned rows into self.R (the reactions' source)."""
        self._material(tangent)
        t0 = time.perf_counter()
        with self.b.localForm() as bl:
            bl.set(0.0)
        fem.petsc.assemble_vector(self.b, self.R_form)
        self.b.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
        self.R[:] = self.b.array_r
        self.timers["assemble"] += time.perf_counter() - t0

    def _free_norm(self, vec):
        a = vec.array_r[self.free_owned]
        return float(np.sqrt(self.comm.allreduce(float(a @ a), op=MPI.SUM)))

    def _norm(self, arr):
        a = arr[: self.n_owned]
        return float(np.sqrt(self.comm.allreduce(float(a @ a), op=MPI.SUM)))

    def _reactions(self):
        out = []
        for tag, comp in self.reaction_tags:
            r = [self.comm.allreduce(float(self.R[d].sum()), op=MPI.SUM) for d in comp]
            out.append((tag, r))
        return out

    # -- Newton (PETSc SNES) and load stepping ---------------------------------------------------

    def _newton(self):
        """The SNES of this problem: Newton with the full step ("newtonls" with the "basic" line
        search), LU by MUMPS, and femxdem's pieces through its callbacks: the material call in
        the residual, the lifting of the prescribed increment, the convergence test (`_converged`)
        and Aitken relaxation (`_precheck`). Options with the prefix ``femxdem_`` reach it (e.g.
        ``-femxdem_snes_monitor``)."""
        snes = PETSc.SNES().create(self.comm)
        snes.setOptionsPrefix("femxdem_")
        snes.setType("newtonls")
        opts = PETSc.Options()
        if not opts.hasName("femxdem_snes_linesearch_type"):
            opts["femxdem_snes_linesearch_type"] = "basic"
        ksp = snes.getKSP()
        ksp.setType("preonly")
        ksp.getPC().setType("lu")
        ksp.getPC().setFactorSolverType("mumps")
        snes.setFunction(self._residual, self.b)
        snes.setJacobian(self._jacobian, self.Jm)
        snes.setFromOptions()
        # After setFromOptions, which would otherwise keep PETSc's default test.
        snes.setConvergenceTest(self._converged)
        snes.setLineSearchPreCheck(self._precheck)
        return snes

    def _callback(self, f):
        """Runs a SNES callback's body: its time counts outside the linear solve, and a femxdem
        error is kept for solve_increment to raise (an exception must not unwind through PETSc,
        which would leave the iterate locked) while SNES is told to stop."""
        t0 = time.perf_counter()
        try:
            if self._inc["failure"] is None:
                f()
        except femxdem.Error as e:
            self._inc["failure"] = e
        self._inc["callbacks"] += time.perf_counter() - t0
        return self._inc["failure"] is None

    def _residual(self, snes, x, b):
        """SNES's function: F(x) = R, the prescribed increment lifted into the free rows and
        x − ū on the Dirichlet rows (SNES steps x ← x − J⁻¹F). The lifting is applied at the
        first evaluation of an increment only: afterwards u holds the prescribed values."""
        def body():
            inc = self._inc
            x.copy(self.u.vector)
            self.u.x.scatter_forward()
            first = inc["evaluations"] == 0
            inc["evaluations"] += 1
            inc["tangent"] = first or not inc["settings"]["modified"]
            self._assemble(inc["tangent"])
            if first:
                # The ghost entries hold contributions already summed into their owners:
                # cleared, so that only the lifting's own ghost contributions are summed now.
                with b.localForm() as bl:
                    bl.array[self.n_owned:] = 0.0
                fem.petsc.apply_lifting(b, [self.J_form], bcs=[self.bcs], x0=[self.u.vector], scale=-1.0)
                b.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
            inc["r"] = self._free_norm(b)
            fem.petsc.set_bc(b, self.bcs, x0=self.u.vector, scale=-1.0)
            if first:
                moved = bool(np.any(b.array_r[~self.free_owned] != 0.0))
                inc["moved"] = self.comm.allreduce(moved, op=MPI.LOR)
        if not self._callback(body):
            b.set(np.nan)  # SNES stops on a non-finite norm

    def _jacobian(self, snes, x, A, P):
        """SNES's Jacobian: J = ∫ ∇v : A : ∇du with the tangent of the last material call
        (Dirichlet rows and columns replaced, unit diagonal). Under modified Newton the first
        one is kept: the matrix is left untouched, so PETSc keeps its LU factors."""
        def body():
            if not self._inc["tangent"]:
                return
            t0 = time.perf_counter()
            A.zeroEntries()
            fem.petsc.assemble_matrix(A, self.J_form, bcs=self.bcs, diagonal=1.0)
            A.assemble()
            self._inc["tangent"] = False
            self.timers["assemble"] += time.perf_counter() - t0
        self._callback(body)

    def _precheck(self, x, y):
        """Before the step x ← x − y: Aitken's relaxation ω (from the last two corrections,
        clamped to [0.1, 10]) scales y, and the correction's norm |ω| ‖y‖ is kept for the test."""
        out = [False]

        def body():
            inc = self._inc
            d = y.array_r.copy()
            omega = inc["omega"]
            if inc["settings"]["aitken"]:
                prev = inc["prev"]
                if prev is None:
                    w = 1.0
                else:
                    diff = (d - prev)[self.free_owned]
                    num = self.comm.allreduce(float(prev[self.free_owned] @ diff), op=MPI.SUM)
                    den = self.comm.allreduce(float(diff @ diff), op=MPI.SUM)
                    w = min(max(-omega * num / den, 0.1), 10.0) if den > 0 and np.isfinite(num) else omega
                inc["prev"] = d
                omega = inc["omega"] = w
                if omega != 1.0:
                    y.scale(omega)
                    out[0] = True
            inc["dnorm"] = abs(omega) * self._norm(d)
        self._callback(body)
        return out[0]

    def _converged(self, snes, it, norms):
        """femxdem's test, in place of PETSc's: converged when the residual over the free dofs
        is ≤ max(rtol ‖R0‖, atol), when ‖δu‖ ≤ increment_rtol ‖u‖, or (displacement_rtol > 0) from
        the second iteration on when ‖δu‖ ≤ displacement_rtol ‖u − u_n‖; at once when the first
        residual is ≤ atol and no support moved. A non-finite residual is an error."""
        R = PETSc.SNES.ConvergedReason
        inc = self._inc
        if inc["failure"] is not None:
            return R.DIVERGED_FUNCTION_DOMAIN
        s, r, lam = inc["settings"], inc["r"], inc["lambda"]
        if it == 0:
            inc["rep"]["residuals"].append(r)
            inc["r0"] = r
            inc["t"] = time.perf_counter()
            if not np.isfinite(r):
                inc["failure"] = femxdem.NonFiniteError(f"Newton at λ = {lam}: the first residual is not finite")
                return R.DIVERGED_FNORM_NAN
            if r <= s["residual_atol"] and not inc["moved"]:
                return R.CONVERGED_FNORM_ABS
            return R.ITERATING
        rep, r0, dnorm = inc["rep"], inc["r0"], inc["dnorm"]
        rep["increments"].append(dnorm)
        rep["iterations"] = it
        rep["residuals"].append(r)
        self.timers["iterations"] += 1
        now = time.perf_counter()
        self.log(f"dolfinx:   load {lam:.4f} iteration {it}: residual {r:.3e} ({r / max(r0, 1e-300):.2e} of the "
                 f"first), correction {dnorm:.3e}, {now - inc['t']:.2f} s")
        inc["t"] = now
        if not np.isfinite(r):
            inc["failure"] = femxdem.NonFiniteError(f"Newton at λ = {lam}: non-finite residual at iteration {it}")
            return R.DIVERGED_FNORM_NAN
        if r <= max(s["residual_rtol"] * r0, s["residual_atol"]):
            return R.CONVERGED_FNORM_RELATIVE
        if dnorm <= s["increment_rtol"] * self._norm(self.u.x.array):
            return R.CONVERGED_SNORM_RELATIVE
        # YADE FEMxDEM's stop: the correction against the step's displacement.
        if s["displacement_rtol"] > 0 and it >= 2 and dnorm <= s["displacement_rtol"] * self._norm(self.u.x.array - self.u_conv):
            return R.CONVERGED_SNORM_RELATIVE
        return R.ITERATING

    def solve_increment(self, lam, newton):
        """Newton (PETSc's SNES with femxdem's test) from the converged state to load factor
        lam. Raises a recoverable femxdem.MaterialError (or NotSettledError) when it does not
        converge, and the material's own error when a material point fails."""
        s = {**NEWTON_DEFAULTS, **(newton or {})}
        if s["max_strain_increment"]:
            raise NotImplementedError("newton.max_strain_increment (the trust region) is not mirrored here")
        self.u.x.array[:] = self.u_conv
        self._set_loads(lam)
        rep = dict(iterations=0, residuals=[], increments=[])
        self._inc = {"settings": s, "lambda": lam, "evaluations": 0, "tangent": False, "failure": None,
                     "callbacks": 0.0, "omega": 1.0, "prev": None, "rep": rep, "r": np.nan, "r0": np.nan,
                     "moved": False, "dnorm": 0.0, "t": 0.0}
        self.snes.setTolerances(max_it=s["max_iterations"])
        t0 = time.perf_counter()
        self.snes.solve(None, self.u.vector)
        self.u.x.scatter_forward()
        self.timers["solve"] += time.perf_counter() - t0 - self._inc["callbacks"]
        if self._inc["failure"] is not None:
            raise self._inc["failure"]
        if not np.isfinite(self._inc["r"]):
            # SNES stops on a non-finite norm before it calls the test.
            it = self._inc["evaluations"] - 1
            where = "the first residual is" if it == 0 else f"non-finite residual at iteration {it}"
            raise femxdem.NonFiniteError(f"Newton at λ = {lam}: {where}" + (" not finite" if it == 0 else ""))
        reason = self.snes.getConvergedReason()
        if reason <= 0:
            why = "no convergence in" if reason == PETSc.SNES.ConvergedReason.DIVERGED_MAX_IT else \
                f"SNES stopped (reason {reason}) after"
            raise femxdem.NotSettledError(f"Newton at λ = {lam}: {why} {rep['iterations']} iterations "
                                          f"(residuals {['%.3e' % x for x in rep['residuals']]})")
        return rep

    def _accept(self, lam):
        if self.batch is not None:
            self.batch.commit()
            self.F_conv, self.P_conv = self.F_trial.copy(), self.P_trial.copy()
        else:
            F = self.F_expr.eval(self.cells).reshape(-1, 2, 2)
            self.F_conv = F
            self.P_conv = np.full_like(F, np.nan)
        self.u_conv[:] = self.u.x.array
        self.lam = lam
        self.reactions = self._reactions()

    def _reject(self):
        if self.batch is not None:
            self.batch.rollback()
        self.u.x.array[:] = self.u_conv

    def initial(self):
        """The state at u = 0, λ = 0: stresses at F = I, reactions; committed (femxdem's
        ``Solver::initial``)."""
        self.u.x.array[:] = 0.0
        self._set_loads(0.0)
        self._assemble(False)
        if self.batch is not None:
            self.batch.analyze()
        self._accept(0.0)

    def run(self, steps, newton=None, min_fraction=1.0 / 1024.0, on_step=None):
        """Load stepping to λ = 1 in ``steps`` nominal increments with cut-back; on_step(self, k,
        iterations) after each nominal step."""
        n = steps
        h = 1.0 / n
        if self.steps == 0:
            self.steps, self.dlambda = n, h
        iters, cuts = 0, 0
        while self.step < n:
            boundary = (self.step + 1) / n
            target = self.lam + self.dlambda
            if target >= boundary - 1e-9 * self.dlambda:
                target = boundary
            try:
                rep = self.solve_increment(target, newton)
                if target == boundary and self.batch is not None:
                    self.batch.analyze()
            except femxdem.Error as e:
                if not e.recoverable:
                    self._reject()
                    raise
                self._reject()
                cuts += 1
                tried = target - self.lam
                self.log(f"dolfinx:   cut back: the increment {self.lam:.6f} -> {target:.6f} failed: {e}")
                self.dlambda = 0.5 * tried
                if self.dlambda < min_fraction * h * (1.0 - 1e-9):
                    raise femxdem.RunError(f"load step {self.step + 1} of {n} failed from λ = {self.lam}: "
                                           f"the increment was cut to {tried:g} and still failed: {e}")
                continue
            self._accept(target)
            iters += rep["iterations"]
            self.dlambda = min(2.0 * self.dlambda, h)
            if target == boundary:
                self.step += 1
                if on_step is not None:
                    on_step(self, self.step, iters, cuts)
                iters, cuts = 0, 0

    def global_dofs(self):
        """Global indices of this rank's dofs (owned and ghost, in local order)."""
        im = self.V.dofmap.index_map
        bs = self.V.dofmap.index_map_bs
        nodes = im.local_to_global(np.arange(im.size_local + im.num_ghosts, dtype=np.int32))
        return (nodes[:, None] * bs + np.arange(bs)).ravel()

    # -- outputs -------------------------------------------------------------------------------

    def gauss_rows(self, step):
        """gauss.csv rows of the converged state, gathered on rank 0 by global index."""
        if self.batch is not None:
            dq, th = self.batch.det_q()
        else:
            dq = th = np.full(self.npts, np.nan)
        F, P = self.F_conv.reshape(-1, 4), self.P_conv.reshape(-1, 4)
        local = np.column_stack([self.gauss_index, self.xq, F, P, dq, th])
        allp = self.comm.gather(local, root=0)
        if self.comm.rank != 0:
            return []
        data = np.vstack(allp)
        data = data[np.argsort(data[:, 0], kind="stable")]
        rows = []
        for r in data:
            Fm, Pm = r[3:7].reshape(2, 2), r[7:11].reshape(2, 2)
            sig = Pm @ Fm.T / np.linalg.det(Fm)
            p, qd = -(sig[0, 0] + sig[1, 1]) / 2 + 0.0, (sig[0, 0] - sig[1, 1]) / 2 + 0.0
            vals = [str(step), str(int(r[0]))] + [fmt(x) for x in r[1:11]] + [fmt(p), fmt(qd), fmt(r[11]), fmt(r[12])]
            rows.append(",".join(vals))
        return rows


# -- femxdem problem files ----------------------------------------------------------------------

DEFAULT_DEGREE = {"t3": 1, "t6": 2, "q4": 2, "q9": 4}
ELEMENT = {"t3": ("triangle", 1), "t6": ("triangle", 2), "q4": ("quadrilateral", 1), "q9": ("quadrilateral", 2)}


def rectangle(comm, spec):
    """dolfinx mesh, displacement space and boundary tags (left, right, bottom, top) of a
    femxdem ``"rectangle"`` mesh section."""
    el = spec["element"]
    if el not in ELEMENT:
        raise ValueError(f"element {el!r}: the dolfinx side runs t3, t6, q4 and q9")
    cell, degree = ELEMENT[el]
    lx, ly = spec["size"]
    nx, ny = spec["cells"]
    ct = dmesh.CellType.triangle if cell == "triangle" else dmesh.CellType.quadrilateral
    diag = {"right": dmesh.DiagonalType.right, "left": dmesh.DiagonalType.left}[spec.get("diagonal", "right")]
    msh = dmesh.create_rectangle(comm, [np.array([0.0, 0.0]), np.array([lx, ly])], [nx, ny], cell_type=ct,
                                 diagonal=diag)
    V = fem.VectorFunctionSpace(msh, ("Lagrange", degree))
    fdim = msh.topology.dim - 1
    sides = {"left": lambda x: np.isclose(x[0], 0.0), "right": lambda x: np.isclose(x[0], lx),
             "bottom": lambda x: np.isclose(x[1], 0.0), "top": lambda x: np.isclose(x[1], ly)}
    ids = {"left": 1, "right": 2, "bottom": 3, "top": 4}
    facets, marks = [], []
    for name, f in sides.items():
        e = dmesh.locate_entities_boundary(msh, fdim, f)
        facets.append(e)
        marks.append(np.full(len(e), ids[name], dtype=np.int32))
    facets, marks = np.concatenate(facets), np.concatenate(marks)
    order = np.argsort(facets, kind="stable")
    tags = dmesh.meshtags(msh, fdim, facets[order], marks[order])
    return msh, V, tags, ids


def neo_hookean_ufl(mu, lmbda):
    """The compressible neo-Hookean law in UFL, P = ∂W/∂F with W = μ/2 (tr C − 2) − μ ln J +
    λ/2 (ln J)²."""
    def stress(F):
        F = ufl.variable(F)
        J = ufl.det(F)
        W = mu / 2 * (ufl.tr(F.T * F) - 2) - mu * ufl.ln(J) + lmbda / 2 * ufl.ln(J) ** 2
        return ufl.diff(W, F)
    return stress


# -- checkpoints --------------------------------------------------------------------------------

CHECKPOINT_FORMAT = "femxdem-dolfinx-checkpoint-1"


def problem_key(p, material, ranks):
    """What a checkpoint must have been written by: the problem, the material side, the ranks."""
    text = json.dumps({"problem": p, "material": material, "ranks": ranks}, sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()


def _fault(path):
    """``FEMXDEM_FAULT=kill:FILE[:N]`` (the tests' fault injection, as in femxdem's own writes):
    whether this write of ``path`` is the N-th to that file name, at which the process dies."""
    spec = os.environ.get("FEMXDEM_FAULT", "").split(":")
    if len(spec) < 2 or spec[0] != "kill" or spec[1] != os.path.basename(path):
        return False
    _fault.count = getattr(_fault, "count", 0) + 1
    return _fault.count == (int(spec[2]) if len(spec) > 2 else 1)


def atomic_write(path, data):
    """Writes bytes to ``path`` through a synced temporary file and a rename: a kill leaves the
    old file or the new one, never a part."""
    tmp = path + ".tmp"
    with open(tmp, "wb") as fh:
        if _fault(path):
            fh.write(data[: len(data) // 2])
            fh.flush()
            os.kill(os.getpid(), signal.SIGKILL)
        fh.write(data)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)


def open_table(path, keep, comm):
    """Rank 0's handle on a result table: a new file, or (resuming) the old one cut to the
    ``keep`` bytes the checkpoint counted, so that rows written after it are dropped."""
    if comm.rank != 0:
        return None
    if keep is None:
        return open(path, "w")
    fh = open(path, "r+")
    if os.path.getsize(path) < keep:
        raise femxdem.RunError(f"{path}: shorter ({os.path.getsize(path)} bytes) than its checkpoint says ({keep})")
    fh.truncate(keep)
    fh.seek(keep)
    return fh


class Checkpoint:
    """``OUT/checkpoint/``: after load step k, each rank writes ``step<k>.rank<r>.batch`` (its
    batch's committed states, ``RevBatch.save``) and ``step<k>.rank<r>.npz`` (u, λ, the step
    and its size, the rank's Gauss points and dofs), then rank 0 writes ``checkpoint.json``
    (the step, the problem's key, the table lengths) and only then are step k−1's files
    removed: a kill at any instant leaves a complete checkpoint."""

    def __init__(self, out, key, comm):
        self.dir, self.key, self.comm = os.path.join(out, "checkpoint"), key, comm
        self.index = os.path.join(self.dir, "checkpoint.json")

    def _files(self, k):
        r = self.comm.rank
        return (os.path.join(self.dir, f"step{k}.rank{r}.batch"), os.path.join(self.dir, f"step{k}.rank{r}.npz"))

    def write(self, s, k, reaction_bytes, gauss_bytes):
        if self.comm.rank == 0:
            os.makedirs(self.dir, exist_ok=True)
        self.comm.barrier()
        fb, fs = self._files(k)
        if s.batch is not None:
            s.batch.save(fb)
        buf = io.BytesIO()
        np.savez(buf, u=s.u_conv, lam=s.lam, step=s.step, steps=s.steps, dlambda=s.dlambda,
                 gauss_index=s.gauss_index, dofs=s.global_dofs())
        atomic_write(fs, buf.getvalue())
        self.comm.barrier()
        if self.comm.rank == 0:
            doc = dict(format=CHECKPOINT_FORMAT, key=self.key, step=k, ranks=self.comm.size,
                       reaction_bytes=reaction_bytes, gauss_bytes=gauss_bytes)
            atomic_write(self.index, (json.dumps(doc, indent=1) + "\n").encode())
        self.comm.barrier()
        for old in os.listdir(self.dir):
            if old.startswith("step") and f".rank{self.comm.rank}." in old and not old.startswith(f"step{k}."):
                os.remove(os.path.join(self.dir, old))

    def restore(self, s):
        """Restores the solver and its batch; returns the checkpoint's index (None: none)."""
        doc = None
        if self.comm.rank == 0 and os.path.isfile(self.index):
            with open(self.index) as fh:
                doc = json.load(fh)
        doc = self.comm.bcast(doc, root=0)
        if doc is None:
            return None
        if doc.get("format") != CHECKPOINT_FORMAT or doc.get("key") != self.key:
            raise femxdem.InputError(f"{self.index}: written by another problem, material or number of ranks; "
                                     "run without resume (or into another folder) to start afresh")
        k = doc["step"]
        fb, fs = self._files(k)
        with np.load(fs) as z:
            if not (np.array_equal(z["gauss_index"], s.gauss_index) and np.array_equal(z["dofs"], s.global_dofs())):
                raise femxdem.InputError(f"{fs}: this rank's Gauss points or dofs differ from the checkpoint's "
                                         "(another partition); run without resume to start afresh")
            s.u_conv[:] = z["u"]
            s.u.x.array[:] = s.u_conv
            s.lam, s.step, s.steps, s.dlambda = float(z["lam"]), int(z["step"]), int(z["steps"]), float(z["dlambda"])
        if s.batch is not None:
            s.batch.load(fb)
        return doc

    def remove(self):
        """The run is complete: its checkpoint goes."""
        self.comm.barrier()
        if self.comm.rank == 0 and os.path.isdir(self.dir):
            for f in os.listdir(self.dir):
                os.remove(os.path.join(self.dir, f))
            os.rmdir(self.dir)
        self.comm.barrier()


def load_problem(problem):
    """A problem file (path) or dict → (dict, document for femxdem)."""
    if isinstance(problem, dict):
        return problem, problem
    with open(problem) as fh:
        return json.load(fh), os.fspath(problem)


def solve_problem(problem, out, material="femxdem", comm=MPI.COMM_WORLD, cache=None, resume=False):
    """Runs a ``femxdem fe2`` problem (a rectangle mesh) in dolfinx into the folder ``out``
    (``reaction.csv``, ``gauss.csv``, ``timing.json``). ``material``: "femxdem" (the problem's
    material as a femxdem batch: neo_hookean, linear_elastic or rev) or "ufl" (a neo-Hookean
    material as dolfinx's own UFL form). REV packings are cached in ``cache`` (default
    ``out/packings``). After every load step a checkpoint (``out/checkpoint/``: the batch saved
    by each rank, the solver state, the table lengths) is written; with ``resume`` a killed run
    continues from it to the files an uninterrupted run writes (without it, or when there is no
    checkpoint, the run starts afresh). Returns the solver."""
    p, doc = load_problem(problem)
    t0 = time.perf_counter()
    if "rectangle" not in p["mesh"]:
        raise ValueError("the dolfinx side builds rectangle meshes only")
    spec = p["mesh"]["rectangle"]
    msh, V, tags, ids = rectangle(comm, spec)
    q = p.get("quadrature_degree") or DEFAULT_DEGREE[spec["element"]]
    xq = quadrature_points(msh, q)
    gidx = match_points(xq, femxdem.gauss_points(doc))
    (kind, mat), = p["material"].items()
    batch, stress = None, None
    if material == "ufl":
        if kind != "neo_hookean":
            raise ValueError("material='ufl' runs neo_hookean problems only")
        stress = neo_hookean_ufl(mat["mu"], mat["lambda"])
    elif kind == "neo_hookean":
        batch = femxdem.NeoHookeanBatch(len(xq), mat["mu"], mat["lambda"])
    elif kind == "linear_elastic":
        batch = femxdem.LinearElasticBatch(len(xq), mat["young"], mat["poisson"])
    elif kind == "rev":
        cache = cache or os.path.join(out, "packings")
        batch = femxdem.RevBatch(doc, len(xq), points=gidx.tolist(), cache=cache, x=xq)
    else:
        raise ValueError(f"material {kind!r}")
    s = Fe2Solver(msh, V, q, batch=batch, stress=stress, facet_tags=tags, tag_ids=ids,
                  dirichlet=p.get("dirichlet", []), pressure=p.get("pressure", []), body=p.get("body_force"),
                  gauss_index=gidx, comm=comm)
    if comm.rank == 0:
        os.makedirs(out, exist_ok=True)
    comm.barrier()
    ck = Checkpoint(out, problem_key(p, material, comm.size), comm)
    at = ck.restore(s) if resume else None
    rfile = open_table(os.path.join(out, "reaction.csv"), at and at["reaction_bytes"], comm)
    gfile = open_table(os.path.join(out, "gauss.csv"), at and at["gauss_bytes"], comm)
    t_step = [time.perf_counter()]

    def record(solver, k, iters, cuts):
        wall = time.perf_counter() - t_step[0]
        rows = solver.gauss_rows(k)
        if comm.rank == 0:
            for tag, r in solver.reactions:
                rfile.write(f"{k},{fmt(solver.lam)},{tag},{fmt(r[0])},{fmt(r[1])},{iters},{wall:.6f}\n")
            gfile.write("".join(x + "\n" for x in rows))
            rfile.flush()
            gfile.flush()
        size = (lambda fh: os.fstat(fh.fileno()).st_size if fh else 0)
        ck.write(solver, k, size(rfile), size(gfile))
        solver.log(f"dolfinx: step {k} load {solver.lam:.4f} newton {iters}{f', {cuts} cut-back(s)' if cuts else ''} "
                   f"{wall:.2f} s")
        t_step[0] = time.perf_counter()

    if at is None:
        if comm.rank == 0:
            rfile.write(REACTION_HEADER + "\n")
            gfile.write(GAUSS_HEADER + "\n")
        s.initial()
        record(s, 0, 0, 0)
    else:
        s.log(f"dolfinx: resumed after load step {s.step} from {ck.dir}")
    t_run = time.perf_counter()
    s.run(p.get("steps", 1), newton=p.get("newton"), min_fraction=p.get("min_fraction", 1.0 / 1024.0), on_step=record)
    if comm.rank == 0:
        rfile.close()
        gfile.close()
    ck.remove()
    timers = {k: comm.allreduce(v, op=MPI.MAX) for k, v in s.timers.items()}
    timers.update(wall_s=time.perf_counter() - t0, run_s=time.perf_counter() - t_run, ranks=comm.size,
                  points=comm.allreduce(s.npts, op=MPI.SUM), dofs=V.dofmap.index_map.size_global * 2)
    if comm.rank == 0:
        with open(os.path.join(out, "timing.json"), "w") as fh:
            json.dump(timers, fh, indent=1)
    return s


def main(default_problem, description):
    """Command line of the problem scripts: PROBLEM [--out DIR] [--material femxdem|ufl]."""
    import argparse
    here = os.path.dirname(os.path.abspath(__file__))
    ap = argparse.ArgumentParser(description=description)
    ap.add_argument("problem", nargs="?", default=os.path.join(here, "..", default_problem))
    ap.add_argument("--out", default=None)
    ap.add_argument("--material", choices=["femxdem", "ufl"], default="femxdem")
    ap.add_argument("--cache", default=None, help="folder for prepared REV packings (default OUT/packings)")
    ap.add_argument("--resume", action="store_true", help="continue a killed run from OUT/checkpoint (bit for bit)")
    a = ap.parse_args()
    out = a.out or os.path.join("out", "dolfinx", os.path.splitext(os.path.basename(a.problem))[0])
    solve_problem(a.problem, out, material=a.material, cache=a.cache, resume=a.resume)
