"""FE² simple shear of a granular layer (examples/fe2_shear.json) in dolfinx, with femxdem DEM REVs at the quadrature points.

Usage: .venv/bin/python fenics/shear_fe2.py [PROBLEM] [--out DIR] [--material femxdem|ufl]
       mpirun -n 2 .venv/bin/python fenics/shear_fe2.py ...   (each rank evaluates its own points)
Writes DIR/reaction.csv and DIR/gauss.csv in femxdem fe2's format (default DIR: out/dolfinx/<problem>).

The shipped example relaxes each REV to equilibrium (checked every 100 DEM steps) and converges
Newton loosely (rtol 1e-2), so its REVs answer discontinuously to round-off changes of F: measured
here, step 1 matches the native run iteration for iteration (7 each, the same residuals to 4
digits; F within 5e-9, P within 2e-5), and at step 2 one REV of the dolfinx run does not settle
(it flows) where the native one did, and the cut-backs bottom out. The cross-validated copy is
validation/problems/fe2_shear_small.json (fixed-step protocol, Newton to 1e-12): pass it as PROBLEM.
"""
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import femxdem_dolfinx  # noqa: E402

if __name__ == "__main__":
    femxdem_dolfinx.main("examples/fe2_shear.json", __doc__.splitlines()[0])
