"""Any `femxdem fe2` problem with a rectangle mesh (t3, t6, q4, q9) in dolfinx 0.5.2, its material as a femxdem batch (--material femxdem) or, for neo-Hookean problems, dolfinx's own UFL form (--material ufl).

Usage: .venv/bin/python fenics/femxdem_problem.py PROBLEM [--out DIR] [--material femxdem|ufl] [--cache DIR]
       mpirun -n 2 .venv/bin/python fenics/femxdem_problem.py PROBLEM ...   (each rank evaluates its own points)
Writes DIR/reaction.csv, DIR/gauss.csv (femxdem fe2's format) and DIR/timing.json.
"""
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import femxdem_dolfinx  # noqa: E402

if __name__ == "__main__":
    femxdem_dolfinx.main("examples/fe_neohookean.json", __doc__.splitlines()[0])
