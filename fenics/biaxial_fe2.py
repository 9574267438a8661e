"""FE² biaxial compression (a small copy of the biaxial configuration: validation/problems/fe2_biaxial_small.json) in dolfinx, with femxdem DEM REVs at the quadrature points.

Usage: .venv/bin/python fenics/biaxial_fe2.py [PROBLEM] [--out DIR] [--material femxdem|ufl]
       mpirun -n 2 .venv/bin/python fenics/biaxial_fe2.py ...   (each rank evaluates its own points)
Writes DIR/reaction.csv and DIR/gauss.csv in femxdem fe2's format (default DIR: out/dolfinx/<problem>).
"""
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import femxdem_dolfinx  # noqa: E402

if __name__ == "__main__":
    femxdem_dolfinx.main("validation/problems/fe2_biaxial_small.json", __doc__.splitlines()[0])
