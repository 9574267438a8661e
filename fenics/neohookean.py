"""A neo-Hookean block on T6 elements (examples/fe_neohookean.json) in dolfinx: the material as femxdem's NeoHookeanBatch (--material femxdem) or dolfinx's own UFL form (--material ufl).

Usage: .venv/bin/python fenics/neohookean.py [PROBLEM] [--out DIR] [--material femxdem|ufl]
       mpirun -n 2 .venv/bin/python fenics/neohookean.py ...   (each rank evaluates its own points)
Writes DIR/reaction.csv and DIR/gauss.csv in femxdem fe2's format (default DIR: out/dolfinx/<problem>).
"""
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import femxdem_dolfinx  # noqa: E402

if __name__ == "__main__":
    femxdem_dolfinx.main("examples/fe_neohookean.json", __doc__.splitlines()[0])
