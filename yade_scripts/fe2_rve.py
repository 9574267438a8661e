"""A femxdem packing as the RVE of YADE's FEMxDEM (Guo & Zhao's msFEM2D + simDEM).

    yade -n -x yade_scripts/fe2_rve.py PACKING.json OUT_DIR

PACKING is a periodic femxdem packing (`femxdem-packing-1`, as an FE² run writes it under
DIR/packings/); its summary gives the law's numbers (kn, kt, damping ratio, mu, dt), which the
RVE takes: femxdem_yade.Rev builds the same discs, contacts (tangential springs restored),
velocities and law as the REV cross-validation (FrictViscoMat, CundallStrackVisco, NewtonIntegrator(damping=0),
dt = femxdem's). Writes OUT_DIR/0.yade.gz, the scene simDEM.initLoad reads, and
OUT_DIR/rve_params.json: the mapping and the cell depth d.

YADE's stresses are per unit volume of a 3D cell of depth d (femxdem's are per unit area), so an
FEMxDEM driver on this RVE applies tractions of sigma/d and multiplies the stresses and forces it
reads by d: the FE problem is linear in the stress scale, so its displacements are those of the
unscaled problem. A packing prepared with femxdem's default law (tension clipped, torque arm r)
is noted on stderr: the RVE runs YADE's CundallStrackVisco, which is femxdem's "clip_tension":
false, "torque_arm": "contact_point", and the femxdem side of a comparison must run that law. A
packing of a wall box is refused (exit 2).
"""
import json
import math
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(sys.argv[0])))
import femxdem_yade as fy  # noqa: E402

from yade import O, utils  # noqa: E402


class RveParams:
    """What femxdem_yade.Rev reads, from the packing's summary (the law it was prepared with)."""

    def __init__(self, packing, path):
        s, lab = packing["summary"], packing["lab"]
        if s.get("boundary") != "periodic":
            raise fy.InputError("%s: a %s packing; an FEMxDEM RVE is a periodic cell" % (path, s.get("boundary")))
        if s.get("clip_tension", True) or s.get("torque_arm", "radius") != "contact_point":
            print("fe2_rve: note: %s was prepared with clip_tension = %s, torque_arm = %r; the RVE runs YADE's law "
                  "(clip_tension = false, torque_arm = 'contact_point'), which femxdem's side must run too"
                  % (path, s.get("clip_tension"), s.get("torque_arm")), file=sys.stderr)
        self.boundary = "periodic"
        self.mu_wall = 0.0
        self.sigma0 = float(s["sigma0"])
        self.kn = float(s["kn"])
        self.kt = float(s["kt"])
        self.zeta = float(s["damping_ratio"])
        self.mu = float(s["mu"])
        self.radius = [float(r) for r in lab["radius"]]
        self.mass = [float(m) for m in lab["mass"]]
        self.n = len(self.radius)
        self.dt = float(s["dt"])
        self.cell = [float(x) for x in lab["cell"]]


def main(argv):
    if len(argv) != 3:
        print("usage: yade -n -x %s PACKING.json OUT_DIR" % os.path.basename(argv[0]), file=sys.stderr)
        sys.exit(2)
    path, out = argv[1], argv[2]
    try:
        packing = fy.read_packing(path)
        prm = RveParams(packing, path)
    except (fy.InputError, KeyError, TypeError, ValueError) as e:
        print("fe2_rve: invalid input: %s" % e, file=sys.stderr)
        sys.exit(2)
    os.makedirs(out, exist_ok=True)
    fy.Rev(prm, packing)
    depth = O.cell.hSize[2, 2]
    contacts = sum(1 for i in O.interactions if i.isReal and i.geom.penetrationDepth >= 0)
    # The RVE's stress as msFEM2D will read it (per unit volume), times the depth: femxdem's
    # stress per unit area of the same state.
    st = utils.getStress()
    stress = [depth * st[0, 0], depth * st[0, 1], depth * st[1, 0], depth * st[1, 1]]
    O.save(os.path.join(out, "0.yade.gz"))
    info = {"packing": os.path.abspath(path), "n": prm.n, "depth": depth, "dt": O.dt, "kn": prm.kn, "kt": prm.kt,
            "damping_ratio (betan)": prm.zeta, "mu": prm.mu, "frictionAngle": math.atan(prm.mu),
            "sigma0": prm.sigma0, "contacts": contacts, "cell": prm.cell, "stress_times_depth": stress,
            "p": -0.5 * (stress[0] + stress[3]), "q": 0.5 * (stress[0] - stress[3]),
            "law": "FrictViscoMat + CundallStrackVisco (tension not clipped, torque arm r - delta/2)",
            "integrator": "NewtonIntegrator(damping=0), leapfrog"}
    with open(os.path.join(out, "rve_params.json"), "w") as f:
        json.dump(info, f, indent=1)
    print("fe2_rve: %d discs, %d contacts, depth %.6g -> %s" % (prm.n, contacts, depth, out))


main(sys.argv)
