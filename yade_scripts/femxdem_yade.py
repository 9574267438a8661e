"""The YADE side of the femxdem cross-validation (run inside `yade -n -x`).

It reads a femxdem scene and the packing that femxdem wrote (`prepare` or `final.json`; it never
generates one), builds the same 2D REV in YADE and runs the same path, equilibrium criterion and
4-perturbation tangent (or, for a scene whose tangent kind is "condensed", exports its relaxed states at the
tangent rows for `femxdem condense`), writing `path.csv` with femxdem's columns wherever YADE can compute them.
Threads are YADE's: `yade -j N` when it starts (one without it); the scripts take no thread option.

Mapping (printed and written to OUT/yade_params.json by every run):
- discs: spheres in the plane z = 0, blockedDOFs 'zXY', mass m = rho*pi*r^2 and inertia m r^2/2 from
  the packing (set before any contact forms: the dashpot is computed from state.mass then);
- law: FrictViscoMat(frictionAngle = atan(mu), betan = zeta) with
  Ip2_FrictViscoMat_FrictViscoMat_FrictViscoPhys(kn = kappa*sigma0, kRatio = kt/kn) and
  Law2_ScGeom_FrictViscoPhys_CundallStrackVisco: fn = kn*delta - cn*vn with cn = 2 zeta sqrt(m_eff kn),
  not clipped in tension, |ft| <= mu*|fn|, torque arm r - delta/2.  femxdem reproduces it with
  "clip_tension": false and "torque_arm": "contact_point";
- integrator: NewtonIntegrator(damping = 0), dt = dt_factor*sqrt(m_min/kn) as in femxdem;
- path: F(alpha) = I + alpha*G0 with femxdem's step count and alpha rate; the periodic cell follows
  it through velGrad L = (F_{n+1} F_n^-1 - I)/dt set before every step (YADE's cell update is
  hSize += dt*L*hSize), the wall box through the velocities of its moving walls;
- measures: Love stress (contacts only, tension-positive), P = J sigma F^-T, femxdem's unbalanced
  force and torque ratios (mean |net force| / mean |contact force|).
"""
import collections
import json
import math
import os
import sys
import time

# Before `from yade import *`, which rebinds __file__.
_HERE = os.path.dirname(os.path.abspath(__file__))

from yade import *  # noqa: F401,F403  (O, engines, Vector3, Matrix3 ...)
from yade import utils
from yade.minieigenHP import Matrix3, Vector3

# femxdem's path.csv columns, from the one list both codes read.
with open(os.path.join(_HERE, "..", "src", "io", "path_columns.csv")) as _f:
    COLUMNS = _f.read().strip().split(",")


class InputError(Exception):
    """Invalid input (exit code 2)."""


class Contact(collections.namedtuple("Contact", "force branch fn ft id1 id2 wall")):
    """A touching contact, as Rev.contacts gives it.

    force: the contact force on body id1 (lab axes, Vector3); branch: from the centre of id1 to that of
    id2 (periodic image included), or for a wall contact to the contact point on the wall; fn, ft: normal
    force (compression positive, a tensile fn < 0 kept) and |tangential force|; id1, id2: YADE body ids;
    wall: True when id2 is a wall (id1 is then the disc)."""

    __slots__ = ()


# ---------------------------------------------------------------- small 2x2 algebra (lists [a, b, c, d])
def mmul(a, b):
    return [a[0] * b[0] + a[1] * b[2], a[0] * b[1] + a[1] * b[3], a[2] * b[0] + a[3] * b[2], a[2] * b[1] + a[3] * b[3]]


def minv(a):
    det = a[0] * a[3] - a[1] * a[2]
    return [a[3] / det, -a[1] / det, -a[2] / det, a[0] / det]


def mdet(a):
    return a[0] * a[3] - a[1] * a[2]


def piola(s, f):
    """P = J sigma F^-T."""
    fi = minv(f)
    fit = [fi[0], fi[2], fi[1], fi[3]]
    j = mdet(f)
    return [j * x for x in mmul(s, fit)]


def pressure_deviator(s):
    """p = -tr(sigma)/2 (compression positive), q = (sigma_11 - sigma_22)/2 (femxdem's math::deviator)."""
    return -0.5 * (s[0] + s[3]), 0.5 * (s[0] - s[3])


def strain_rate_per_alpha(g):
    """Largest |eigenvalue| of sym(G) (femxdem's path::strain_rate_per_alpha, all strain-controlled)."""
    a, b, d = g[0], 0.5 * (g[1] + g[2]), g[3]
    mean = 0.5 * (a + d)
    r = math.sqrt(0.25 * (a - d) ** 2 + b * b)
    return max(abs(mean + r), abs(mean - r))


def mat_diff_norm(a):
    return math.sqrt(sum(x * x for x in a))


def outer_sum(pairs):
    """sum of a (x) b over pairs of 2-vectors (the first two components of each), as [xx, xy, yx, yy]."""
    s = [0.0, 0.0, 0.0, 0.0]
    for a, b in pairs:
        s[0] += a[0] * b[0]
        s[1] += a[0] * b[1]
        s[2] += a[1] * b[0]
        s[3] += a[1] * b[1]
    return s


# ---------------------------------------------------------------- inputs
def load_json(path, what):
    try:
        with open(path) as f:
            return json.load(f)
    except (OSError, ValueError) as e:
        raise InputError("%s: cannot read the %s: %s" % (path, what, e))


def read_scene(path):
    scene = load_json(path, "scene")
    if "packing" not in scene or not scene["packing"]:
        raise InputError("%s: field 'packing' is required: YADE runs femxdem's packings, it makes none" % path)
    pk = scene["packing"]
    if not os.path.isabs(pk):
        pk = os.path.join(os.path.dirname(os.path.abspath(path)), pk)
    scene["packing"] = pk
    comps = [c for row in scene["loading"].get("control", [["strain", "strain"], ["strain", "strain"]]) for c in row]
    if any(c != "strain" for c in comps):
        raise InputError("%s: loading.control = %s: the YADE scripts run strain-controlled paths only" % (path, comps))
    return scene


def read_packing(path):
    d = load_json(path, "packing")
    if d.get("format") != "femxdem-packing-1":
        raise InputError("%s: format = %r, expected 'femxdem-packing-1'" % (path, d.get("format")))
    return d


class Params:
    """Every parameter of the YADE run, derived from the scene and packing with femxdem's formulas."""

    def __init__(self, scene, packing, boundary):
        c, prep, num, load = scene["contact"], scene["preparation"], scene["numerics"], scene["loading"]
        lab = packing["lab"]
        self.boundary = boundary
        b = scene.get("boundary", "periodic")
        self.mu_wall = float(b["walls"].get("mu", 0.0)) if isinstance(b, dict) and "walls" in b else 0.0
        self.sigma0 = float(prep["sigma0"])
        self.kn = float(c["kappa"]) * self.sigma0
        self.kt = float(c["kt_over_kn"]) * self.kn
        self.zeta = float(c["damping_ratio"])
        self.mu = float(c["mu"])
        self.clip_tension = bool(c.get("clip_tension", True))
        self.torque_arm = c.get("torque_arm", "radius")
        if self.clip_tension or self.torque_arm != "contact_point":
            print("femxdem_yade: warning: contact.clip_tension = %s, contact.torque_arm = %r: femxdem's law then "
                  "differs from YADE's (false and 'contact_point' match it)" % (self.clip_tension, self.torque_arm))
        self.radius = [float(r) for r in lab["radius"]]
        self.mass = [float(m) for m in lab["mass"]]
        self.n = len(self.radius)
        self.dt = float(num["dt_factor"]) * math.sqrt(min(self.mass) / self.kn)
        self.mean_mass = sum(self.mass) / self.n
        self.t_ref = math.sqrt(self.mean_mass / self.sigma0)
        self.cell = [float(x) for x in lab["cell"]]
        g = load["g0"]
        self.g0 = [float(g[0][0]), float(g[0][1]), float(g[1][0]), float(g[1][1])]
        self.inertial = float(load["inertial_number"])
        self.alpha_end = float(load["alpha_end"])
        self.output_every = float(load["output_every"])
        eq = load["equilibrium"]
        self.check_every = int(eq["check_every"])
        self.max_steps = int(eq["max_steps"])
        t = scene.get("tangent", {})
        self.t_every = int(t.get("every", 0))
        self.t_df = float(t.get("df", 0.1))
        self.t_eps = float(t.get("eps", 2e-6))
        self.t_scheme = t.get("scheme", "forward")
        self.t_inertial = float(t.get("inertial", 1e-4))
        self.t_unbalanced = float(t.get("unbalanced", 1e-4))
        # "condensed": YADE has no condensed operator; at the tangent rows the script relaxes a copy
        # and exports it (OUT/states/row_K.json) for `femxdem condense`.
        self.t_kind = t.get("kind", "condensed")
        if self.t_kind not in ("perturbation", "condensed") and self.t_every > 0:
            raise InputError("tangent.kind = %r: the YADE scripts run the perturbation tangent or export the states "
                             "of the condensed one" % self.t_kind)
        if self.t_kind == "condensed" and self.t_every > 0 and boundary != "periodic":
            raise InputError("tangent.kind = 'condensed' with walls: the states are exported from periodic cells only")
        if boundary == "walls" and (self.g0[1] != 0.0 or self.g0[2] != 0.0):
            raise InputError("loading.g0 = %s: YADE's walls are axis-aligned, a wall box takes a diagonal G0" % g)
        # femxdem's path_steps: outputs land on exact steps, the last on alpha_end.
        per_alpha = strain_rate_per_alpha(self.g0)
        if not per_alpha > 0:
            raise InputError("loading.g0 = %s: no strain rate" % g)
        rate = self.inertial / self.t_ref / per_alpha
        steps = math.ceil(self.alpha_end / (rate * self.dt))
        n_out = max(int(round(self.alpha_end / self.output_every)), 1)
        self.every = max(int(math.ceil(steps / n_out)), 1)
        self.steps = self.every * n_out
        self.alpha_rate = self.alpha_end / (self.steps * self.dt)

    def mapping(self):
        return {
            "code": "yade", "yade_version": yade_version(), "boundary": self.boundary, "n": self.n,
            "kn": self.kn, "kt": self.kt, "zeta (betan)": self.zeta, "mu (tan frictionAngle)": self.mu,
            "frictionAngle": math.atan(self.mu),
            "mu_wall (tan of the wall material's frictionAngle; YADE takes the smaller angle)": self.mu_wall, "cn": "2*betan*sqrt(m_eff*kn), m_eff = m1 m2/(m1+m2) (disc mass at walls)",
            "tension": "not clipped (CundallStrackVisco); |ft| <= mu |fn|",
            "torque arm": "r - delta/2",
            "femxdem_clip_tension_in_scene": self.clip_tension,
            "femxdem_torque_arm_in_scene": self.torque_arm,
            "dt": self.dt, "integrator": "NewtonIntegrator(damping=0), leapfrog",
            "mass": "rho*pi*r^2 from the packing; inertia m r^2/2; blockedDOFs zXY",
            "g0": self.g0, "alpha_rate": self.alpha_rate, "steps": self.steps, "output_every_steps": self.every,
            "inertial_number": self.inertial,
            "tangent": {"kind": self.t_kind, "every": self.t_every, "df": self.t_df, "eps": self.t_eps, "scheme": self.t_scheme,
                        "inertial": self.t_inertial, "unbalanced": self.t_unbalanced},
        }


def yade_version():
    try:
        return version  # noqa: F405 (yade global)
    except NameError:
        return "unknown"


# ---------------------------------------------------------------- the REV in YADE
def step_at_zero_dt():
    """One YADE step at dt = 0: it moves nothing, but it creates the interactions of touching bodies and
    makes a velGrad just set from Python act at once (YADE applies it at the end of the next step)."""
    dt = O.dt
    O.dt = 0.0
    O.step()
    O.dt = dt


class Rev:
    def __init__(self, prm, packing):
        self.prm = prm
        lab = packing["lab"]
        O.reset()
        O.dt = prm.dt
        periodic = prm.boundary == "periodic"
        O.periodic = periodic
        h = prm.cell
        if periodic:
            # Depth beyond two diameters, so that no disc meets its own image along z (stresses are
            # computed here per unit thickness from the in-plane area).
            O.cell.hSize = Matrix3(h[0], h[1], 0, h[2], h[3], 0, 0, 0, 4.0 * max(prm.radius) + 1.0)
            O.cell.trsf = Matrix3.Identity
            O.cell.velGrad = Matrix3.Zero
        mat = O.materials.append(FrictViscoMat(frictionAngle=math.atan(prm.mu), betan=prm.zeta, density=1.0,
                                               young=1.0, poisson=1.0))
        self.wall_mat = O.materials.append(FrictViscoMat(frictionAngle=math.atan(prm.mu_wall), betan=prm.zeta, density=1.0,
                                                         young=1.0, poisson=1.0))
        ids = []
        for i, (x, r, m) in enumerate(zip(lab["x"], prm.radius, prm.mass)):
            b = utils.sphere(Vector3(x[0], x[1], 0.0), r, material=mat)
            b.state.blockedDOFs = "zXY"
            b.state.mass = m
            inertia = 0.5 * m * r * r
            b.state.inertia = Vector3(inertia, inertia, inertia)
            b.state.vel = Vector3(lab["v"][i][0], lab["v"][i][1], 0.0)
            b.state.angVel = Vector3(0.0, 0.0, lab["omega"][i])
            ids.append(O.bodies.append(b))
        self.ids = ids
        self.walls = []
        bo1 = [Bo1_Sphere_Aabb()]
        ig2 = [Ig2_Sphere_Sphere_ScGeom()]
        if not periodic:
            # Walls 0..3 as in femxdem: x = 0, x = H11, y = 0, y = H22 (box from the packing).
            self.h0 = [h[0], h[3]]
            for pos, axis in ((0.0, 0), (h[0], 0), (0.0, 1), (h[3], 1)):
                w = utils.wall(pos, axis, material=self.wall_mat)
                self.walls.append(O.bodies.append(w))
            bo1.append(Bo1_Wall_Aabb())
            ig2.append(Ig2_Wall_Sphere_ScGeom())
        O.engines = [
            ForceResetter(),
            InsertionSortCollider(bo1),
            InteractionLoop(
                ig2,
                [Ip2_FrictViscoMat_FrictViscoMat_FrictViscoPhys(kn=MatchMaker(algo="val", val=prm.kn),
                                                                kRatio=MatchMaker(algo="val", val=prm.kt / prm.kn))],
                [Law2_ScGeom_FrictViscoPhys_CundallStrackVisco()],
            ),
            NewtonIntegrator(damping=0.0, gravity=(0, 0, 0)),
        ]
        self.f = [1.0, 0.0, 0.0, 1.0]  # F of the wall box (the periodic cell keeps it in O.cell.trsf)
        self.l_eff = [0.0, 0.0, 0.0, 0.0]
        self.restore_shear_springs(lab)
        self.solid = sum(math.pi * r * r for r in prm.radius)

    def restore_shear_springs(self, lab):
        """One step at dt = 0 creates YADE's interactions without moving anything; the tangential
        springs of a packing written mid-path are then set on them."""
        springs = {}
        for c in lab.get("contacts", []):
            if c["ft"] != 0.0:
                springs[(min(c["i"], c["j"]), max(c["i"], c["j"]))] = c["ft"]
        step_at_zero_dt()
        set_ = 0
        for I in O.interactions:
            if not I.isReal:
                continue
            key = (min(I.id1, I.id2), max(I.id1, I.id2))
            if key in springs:
                n = I.geom.normal
                t = Vector3(-n[1], n[0], 0.0)
                I.phys.shearForce = t * springs[key]
                set_ += 1
        if springs:
            print("femxdem_yade: restored %d of %d tangential springs" % (set_, len(springs)))

    # ---- kinematics
    # YADE applies a velGrad assigned from Python at the end of the next step (Cell.nextVelGrad), so the
    # periodic cell is driven one step ahead: before each step the rate of the following one is set,
    # from the F that the effective rate L_eff will give, F_{n+1} = (I + dt L_eff) F_n. A change of rate
    # that must act at once (start of a drive, hold) is flushed by one step at dt = 0, which moves
    # nothing.
    def F(self):
        if O.periodic:
            t = O.cell.trsf
            return [t[0, 0], t[0, 1], t[1, 0], t[1, 1]]
        return list(self.f)

    def _rate(self, f_from, f_to):
        m = mmul(f_to, minv(f_from))
        dt = O.dt
        return [(m[0] - 1) / dt, m[1] / dt, m[2] / dt, (m[3] - 1) / dt]

    def _flush(self, rate):
        O.cell.velGrad = Matrix3(rate[0], rate[1], 0, rate[2], rate[3], 0, 0, 0, 0)
        step_at_zero_dt()
        self.l_eff = list(rate)

    def begin(self, f_first):
        """Makes the first step of a driven sequence reach F = f_first."""
        if O.periodic:
            self._flush(self._rate(self.F(), f_first))

    def step_to(self, f_next, f_follow):
        """One time step that ends at F = f_next (set up by the previous call or by begin); f_follow
        is the target of the step after it (None: hold F after this step)."""
        dt = O.dt
        f = self.F()
        if O.periodic:
            le = self.l_eff
            pred = mmul([1 + dt * le[0], dt * le[1], dt * le[2], 1 + dt * le[3]], f)
            nxt = self._rate(pred, f_follow) if f_follow is not None else [0.0, 0.0, 0.0, 0.0]
            O.cell.velGrad = Matrix3(nxt[0], nxt[1], 0, nxt[2], nxt[3], 0, 0, 0, 0)
            O.step()
            self.l_eff = nxt
        else:
            # Walls 1 (x = H11) and 3 (y = H22) move; 0 and 2 stay at the origin. A wall's velocity
            # acts in the step it is set in.
            O.bodies[self.walls[1]].state.vel = Vector3((f_next[0] - f[0]) * self.h0[0] / dt, 0, 0)
            O.bodies[self.walls[3]].state.vel = Vector3(0, (f_next[3] - f[3]) * self.h0[1] / dt, 0)
            O.step()
            self.f = list(f_next)
            if f_follow is None:
                self.hold()

    def hold(self):
        if O.periodic:
            if any(x != 0.0 for x in self.l_eff):
                self._flush([0.0, 0.0, 0.0, 0.0])
        else:
            for w in self.walls:
                O.bodies[w].state.vel = Vector3.Zero

    def drive(self, target, inertial):
        """femxdem's rev::material::drive: F linearly to `target` at inertial number `inertial`."""
        f0 = self.F()
        df = [a - b for a, b in zip(target, f0)]
        per_alpha = max(strain_rate_per_alpha(df), mat_diff_norm(df) / math.sqrt(2.0))
        if per_alpha <= 0:
            return 0
        steps = max(int(math.ceil(per_alpha * self.prm.t_ref / (inertial * O.dt))), 1)
        target_of = lambda k: [a + b * k / steps for a, b in zip(f0, df)]  # noqa: E731
        self.begin(target_of(1))
        for k in range(1, steps + 1):
            self.step_to(target_of(k), target_of(k + 1) if k < steps else None)
        return steps

    def relax(self, unbalanced):
        """Steps with F held until the unbalanced force and torque ratios are <= `unbalanced` (checked
        every check_every steps, as in femxdem)."""
        self.hold()
        n = 0
        while True:
            for _ in range(self.prm.check_every):
                O.step()
            n += self.prm.check_every
            uf, ut = self.unbalanced()
            if max(uf, ut) <= unbalanced:
                return n
            if n >= self.prm.max_steps:
                raise RuntimeError("equilibrium not reached in %d steps (unbalanced %.3e, torque %.3e, limit %.1e)"
                                   % (n, uf, ut, unbalanced))

    # ---- measures
    def contacts(self):
        """A Contact for every touching contact (a tensile fn < 0 included: it is part of the Love stress as
        in femxdem)."""
        out = []
        walls = set(self.walls)
        hs = O.cell.hSize if O.periodic else None
        for I in O.interactions:
            if not I.isReal:
                continue
            if I.geom.penetrationDepth < 0:
                continue
            n = I.geom.normal
            fnv = I.phys.normalForce
            fn = fnv.dot(n)
            fs = I.phys.shearForce
            ft = math.sqrt(fs[0] ** 2 + fs[1] ** 2)
            f1 = -(fnv + fs)  # force on id1 (YADE applies -(Fn + Fs) to body 1)
            b1, b2 = O.bodies[I.id1], O.bodies[I.id2]
            if I.id1 in walls or I.id2 in walls:
                w, s = (I.id1, I.id2) if I.id1 in walls else (I.id2, I.id1)
                fs_ = f1 if s == I.id1 else -f1
                xs = O.bodies[s].state.pos
                k = self.walls.index(w)
                xw = O.bodies[w].state.pos
                xc = Vector3(xw[0], xs[1], 0) if k < 2 else Vector3(xs[0], xw[1], 0)
                out.append(Contact(fs_, xc - xs, fn, ft, s, w, True))
                continue
            x1, x2 = b1.state.pos, b2.state.pos
            if O.periodic:
                cd = I.cellDist
                shift = hs * Vector3(cd[0], cd[1], cd[2])
                branch = x2 + shift - x1
            else:
                branch = x2 - x1
            out.append(Contact(f1, branch, fn, ft, I.id1, I.id2, False))
        return out

    def area(self):
        if O.periodic:
            h = O.cell.hSize
            return abs(h[0, 0] * h[1, 1] - h[0, 1] * h[1, 0])
        return self.f[0] * self.h0[0] * self.f[3] * self.h0[1]

    def stress(self, contacts=None):
        """Love stress (1/S) sum f1 (x) l over force-carrying contacts (tension-positive). In the wall box the
        wall contacts count with their branch disc centre -> wall point, as in femxdem."""
        cs = self.contacts() if contacts is None else contacts
        s = outer_sum((c.force, c.branch) for c in cs)
        a = self.area()
        return [x / a for x in s]

    def unbalanced(self, contacts=None):
        cs = [c for c in (self.contacts() if contacts is None else contacts) if c.fn > 0]
        if not cs:
            return float("inf"), float("inf")
        fmean = sum(math.sqrt(c.fn * c.fn + c.ft * c.ft) for c in cs) / len(cs)
        fsum = tsum = 0.0
        for i, r in zip(self.ids, self.prm.radius):
            f = O.forces.f(i)
            fsum += math.sqrt(f[0] ** 2 + f[1] ** 2)
            tsum += abs(O.forces.t(i)[2]) / r
        n = len(self.ids)
        return fsum / n / fmean, tsum / n / fmean

    def piola(self):
        return piola(self.stress(), self.F())

    def fluctuating_velocities(self):
        """v - L x in a periodic cell (YADE's velocities carry the affine field L x), v in the wall box."""
        le = self.l_eff if O.periodic else [0.0, 0.0, 0.0, 0.0]
        out = []
        for i in self.ids:
            st = O.bodies[i].state
            x, v = st.pos, st.vel
            out.append((v[0] - le[0] * x[0] - le[1] * x[1], v[1] - le[2] * x[0] - le[3] * x[1]))
        return out

    def rattlers(self, cs):
        """femxdem's rule: discs with fewer than 2 (frictional) or 3 force-carrying contacts, walls
        included, peeled iteratively."""
        min_c = 2 if self.prm.mu > 0 else 3
        idx = {b: k for k, b in enumerate(self.ids)}
        n = len(self.ids)
        count = [0] * n
        adj = [[] for _ in range(n)]
        for c in cs:
            if c.fn <= 0:
                continue
            if c.wall:
                count[idx[c.id1]] += 1
            else:
                a, b = idx[c.id1], idx[c.id2]
                count[a] += 1
                count[b] += 1
                adj[a].append(b)
                adj[b].append(a)
        ratt = [c < min_c for c in count]
        work = [i for i in range(n) if ratt[i]]
        while work:
            i = work.pop()
            for b in adj[i]:
                if not ratt[b]:
                    count[b] -= 1
                    if count[b] < min_c:
                        ratt[b] = True
                        work.append(b)
        return ratt, idx

    def wall_stress(self, cs):
        """(1/S) sum f (x) x_c over wall contacts, f on the disc, x_c on the wall (femxdem's wall stress)."""
        def contact_point(c):
            xs = O.bodies[c.id1].state.pos
            return (xs[0] + c.branch[0], xs[1] + c.branch[1])

        w = outer_sum((c.force, contact_point(c)) for c in cs if c.wall)
        ar = self.area()
        return [x / ar for x in w]

    def row(self, step, time_, alpha, tangent=None):
        cs = self.contacts()
        s = self.stress(cs)
        f = self.F()
        p = piola(s, f)
        pp, q = pressure_deviator(s)
        uf, ut = self.unbalanced(cs)
        nc = sum(1 for c in cs if not c.wall and c.fn > 0)
        vf = self.fluctuating_velocities()
        kin = 0.0
        ks = [0.0, 0.0, 0.0, 0.0]
        for i, (vx, vy) in zip(self.ids, vf):
            st = O.bodies[i].state
            kin += 0.5 * st.mass * (vx * vx + vy * vy) + 0.5 * st.inertia[2] * st.angVel[2] ** 2
            ks = [ks[0] - st.mass * vx * vx, ks[1] - st.mass * vx * vy, ks[2] - st.mass * vy * vx,
                  ks[3] - st.mass * vy * vy]
        ar = self.area()
        ratt, idx = self.rattlers(cs)
        n_r = sum(ratt)
        nc_nr = sum(1 for c in cs if not c.wall and c.fn > 0 and not ratt[idx[c.id1]] and not ratt[idx[c.id2]])
        z = 2.0 * nc_nr / (len(self.ids) - n_r) if len(self.ids) > n_r else 0.0
        z_all = 2.0 * nc / len(self.ids)
        sliding = sum(1 for c in cs if not c.wall and c.fn > 0 and self.prm.mu > 0
                      and c.ft >= self.prm.mu * c.fn * (1 - 1e-12))
        v = {
            "step": str(step), "time": repr(time_), "alpha": repr(alpha),
            "F11": repr(f[0]), "F12": repr(f[1]), "F21": repr(f[2]), "F22": repr(f[3]),
            "sxx": repr(s[0]), "sxy": repr(s[1]), "syx": repr(s[2]), "syy": repr(s[3]),
            "P11": repr(p[0]), "P12": repr(p[1]), "P21": repr(p[2]), "P22": repr(p[3]),
            "p": repr(pp), "q": repr(q), "q_over_p": repr(q / pp if pp != 0 else 0.0),
            "phi": repr(self.solid / self.area()), "unbalanced": repr(uf), "unbalanced_torque": repr(ut),
            "kinetic": repr(kin), "z_all": repr(z_all), "n_contacts": str(nc), "z": repr(z),
            "rattlers": repr(n_r / len(self.ids)),
            "kxx": repr(ks[0] / ar), "kxy": repr(ks[1] / ar), "kyx": repr(ks[2] / ar), "kyy": repr(ks[3] / ar),
            "sliding": repr(sliding / nc if nc else 0.0),
        }
        if not O.periodic:
            ws = self.wall_stress(cs)
            v.update({"wxx": repr(ws[0]), "wxy": repr(ws[1]), "wyx": repr(ws[2]), "wyy": repr(ws[3])})
        if tangent is not None:
            b, detq, theta = tangent
            v["detq_min"] = repr(detq)
            v["theta_crit"] = repr(theta)
            for k, name in enumerate(COLUMNS[COLUMNS.index("B1111"):]):
                v[name] = repr(b[k])
        return ",".join(v.get(c, "") for c in COLUMNS)

    # ---- states for femxdem's condensed tangent
    def lab_state(self, alpha):
        """The relaxed state in femxdem's lab-state format (io::lab_state): F, the cell, positions,
        fluctuating velocities, spins and every touching contact with fn and the tangential spring ft
        (along t = perp(n), on id2; YADE's shearForce acts on id2), YADE's unbalanced ratio and stress."""
        cs = self.contacts()
        idx = {b: k for k, b in enumerate(self.ids)}
        h = O.cell.hSize
        contacts = []
        for I in O.interactions:
            if not I.isReal or I.geom.penetrationDepth < 0:
                continue
            n = I.geom.normal
            t = Vector3(-n[1], n[0], 0.0)
            cd = I.cellDist
            contacts.append({"i": idx[I.id1], "j": idx[I.id2], "image": [int(cd[0]), int(cd[1])],
                             "fn_": I.phys.normalForce.dot(n), "ft": I.phys.shearForce.dot(t)})
        vf = self.fluctuating_velocities()
        bodies = [O.bodies[i].state for i in self.ids]
        return {
            "format": "femxdem-lab-state-1", "code": "yade", "alpha": alpha, "f": self.F(),
            "unbalanced": self.unbalanced(cs)[0], "stress": self.stress(cs),
            "lab": {"cell": [h[0, 0], h[0, 1], h[1, 0], h[1, 1]], "radius": self.prm.radius, "mass": self.prm.mass,
                    "x": [[st.pos[0], st.pos[1]] for st in bodies], "v": [list(v) for v in vf],
                    "omega": [st.angVel[2] for st in bodies], "contacts": contacts, "wall_contacts": []},
        }

    def export_state(self, path, alpha):
        """Relaxes a copy of the path state as femxdem's condensed path rows do (F held, to the tangent's
        unbalanced ratio), writes it to `path` (atomically) and restores the path state."""
        f_saved, l_saved = list(self.f), list(self.l_eff)
        O.saveTmp("femxdem_path")
        self.relax(self.prm.t_unbalanced)
        tmp = path + ".tmp"
        with open(tmp, "w") as fh:
            json.dump(self.lab_state(alpha), fh)
        os.replace(tmp, path)
        O.loadTmp("femxdem_path")
        self.f, self.l_eff = f_saved, l_saved

    # ---- the paper's tangent (femxdem's rev::material::tangent)
    def tangent(self, increment):
        """Relax (tangent criterion), main step df*increment, 4 perturbations eps*Delta^{kL}, each
        relaxed; B_iJkL = (P(kL) - P(main))/eps (central: (P(+) - P(-))/(2 eps)). The path state is
        restored afterwards (saveTmp/loadTmp)."""
        prm = self.prm
        f_saved, l_saved = list(self.f), list(self.l_eff)
        O.saveTmp("femxdem_path")
        self.relax(prm.t_unbalanced)
        if prm.t_df > 0 and mat_diff_norm(increment) > 0:
            target = [a + prm.t_df * b for a, b in zip(self.F(), increment)]
            self.drive(target, prm.t_inertial)
            self.relax(prm.t_unbalanced)
        p_main = self.piola()
        f_main, l_main = list(self.f), list(self.l_eff)
        O.saveTmp("femxdem_main")
        signs = [1.0] if prm.t_scheme == "forward" else [1.0, -1.0]
        b = [0.0] * 16
        for kl in range(4):
            if not O.periodic and kl in (1, 2):
                # YADE's walls are axis-aligned planes: the box cannot shear, B..12 and B..21 are unknown.
                for i in range(2):
                    for j in range(2):
                        b[8 * i + 4 * j + 2 * (kl // 2) + kl % 2] = float("nan")
                continue
            answers = []
            for sg in signs:
                O.loadTmp("femxdem_main")
                self.f, self.l_eff = list(f_main), list(l_main)
                target = self.F()
                target[kl] += sg * prm.t_eps
                self.drive(target, prm.t_inertial)
                self.relax(prm.t_unbalanced)
                answers.append(self.piola())
            if prm.t_scheme == "forward":
                dp = [(a - m) / prm.t_eps for a, m in zip(answers[0], p_main)]
            else:
                dp = [(a - m) / (2 * prm.t_eps) for a, m in zip(answers[0], answers[1])]
            k, l_ = kl // 2, kl % 2
            for i in range(2):
                for j in range(2):
                    b[8 * i + 4 * j + 2 * k + l_] = dp[2 * i + j]
        O.loadTmp("femxdem_path")
        self.f, self.l_eff = f_saved, l_saved
        detq, theta = min_det_q(b) if O.periodic else (float("nan"), float("nan"))
        return b, detq, theta


def det_q(b, theta):
    n = (math.cos(theta), math.sin(theta))
    q = [[sum(b[8 * i + 4 * j + 2 * k + l] * n[j] * n[l] for j in range(2) for l in range(2)) for k in range(2)]
         for i in range(2)]
    return q[0][0] * q[1][1] - q[0][1] * q[1][0]


def min_det_q(b):
    """min over theta of det Q(N): dense scan of 360 directions on [0, pi), then golden-section refinement."""
    m = 360
    thetas = [math.pi * k / m for k in range(m)]
    vals = [det_q(b, t) for t in thetas]
    k = min(range(m), key=lambda i: vals[i])
    lo, hi = thetas[k] - math.pi / m, thetas[k] + math.pi / m
    g = (math.sqrt(5) - 1) / 2
    a, c = hi - g * (hi - lo), lo + g * (hi - lo)
    fa, fc = det_q(b, a), det_q(b, c)
    for _ in range(60):
        if fa < fc:
            hi, c, fc = c, a, fa
            a = hi - g * (hi - lo)
            fa = det_q(b, a)
        else:
            lo, a, fa = a, c, fc
            c = lo + g * (hi - lo)
            fc = det_q(b, c)
    t = 0.5 * (lo + hi)
    return det_q(b, t), t % math.pi


# ---------------------------------------------------------------- the run
def run(boundary, argv):
    """yade -n [-j N] -x rev_<boundary>.py SCENE.json OUT_DIR

    The script takes no thread option: YADE fixes its thread count when it starts (`yade -j N`, one
    thread without it; compare_yade.py runs `yade -n -j1`), and a script cannot change it afterwards.
    Any argument beyond the two is refused (exit 2), so that nothing given to the script is silently
    ignored."""
    args = argv[1:]
    if len(args) != 2:
        print("usage: yade -n [-j N] -x %s SCENE.json OUT_DIR   (threads: yade's -j N)" % os.path.basename(argv[0]),
              file=sys.stderr)
        sys.exit(2)
    scene_path, out = args
    try:
        scene = read_scene(scene_path)
        packing = read_packing(scene["packing"])
        want = "periodic" if boundary == "periodic" else "walls"
        got = packing["summary"]["boundary"]
        if got != want:
            raise InputError("%s: a %s packing, this script runs %s" % (scene["packing"], got, want))
        prm = Params(scene, packing, boundary)
    except (InputError, KeyError, TypeError, ValueError) as e:
        print("femxdem_yade: invalid input: %s" % e, file=sys.stderr)
        sys.exit(2)
    os.makedirs(out, exist_ok=True)
    mp = prm.mapping()
    print("femxdem_yade: parameter mapping:")
    for k, v in mp.items():
        print("  %s = %s" % (k, v))
    with open(os.path.join(out, "yade_params.json"), "w") as f:
        json.dump(mp, f, indent=1)
    rev = Rev(prm, packing)
    t0 = time.time()
    steps_run = 0
    with open(os.path.join(out, "path.csv"), "w") as csv:
        csv.write(",".join(COLUMNS) + "\n")

        def emit(k, row):
            alpha = prm.alpha_end if k == prm.steps else prm.alpha_end * k / prm.steps
            tan = None
            if prm.t_every > 0 and row % prm.t_every == 0 and prm.t_kind == "condensed":
                states = os.path.join(out, "states")
                os.makedirs(states, exist_ok=True)
                try:
                    rev.export_state(os.path.join(states, "row_%04d.json" % row), alpha)
                except RuntimeError as e:
                    print("femxdem_yade: state at alpha = %g not exported: %s" % (alpha, e), file=sys.stderr)
            elif prm.t_every > 0 and row % prm.t_every == 0:
                inc = [g * prm.output_every * max(prm.t_every, 1) for g in prm.g0]
                try:
                    tan = rev.tangent(inc)
                except RuntimeError as e:
                    print("femxdem_yade: tangent at alpha = %g failed, written as NaN: %s" % (alpha, e), file=sys.stderr)
                    tan = ([float("nan")] * 16, float("nan"), float("nan"))
            csv.write(rev.row(k, k * O.dt, alpha, tan) + "\n")
            csv.flush()

        def f_of(k):
            alpha = prm.alpha_end if k == prm.steps else prm.alpha_end * k / prm.steps
            return [(1.0 if c in (0, 3) else 0.0) + alpha * prm.g0[c] for c in range(4)]

        emit(0, 0)
        t_path = time.time()
        rev.begin(f_of(1))
        for k in range(1, prm.steps + 1):
            rev.step_to(f_of(k), f_of(k + 1) if k < prm.steps else None)
            steps_run += 1
            if k % prm.every == 0 or k == prm.steps:
                emit(k, k // prm.every)
        path_seconds = time.time() - t_path
    timing = {"seconds": time.time() - t0, "path_seconds_incl_outputs": path_seconds, "path_steps": steps_run,
              "n": prm.n}
    with open(os.path.join(out, "yade_timing.json"), "w") as f:
        json.dump(timing, f, indent=1)
    print("femxdem_yade: %d path steps of %d discs in %.1f s -> %s/path.csv" % (steps_run, prm.n, timing["seconds"], out))


def bench(boundary, argv):
    """Engine cost alone: the biaxial path's steps with velGrad held, no Python per step."""
    scene = read_scene(argv[2])
    packing = read_packing(scene["packing"])
    prm = Params(scene, packing, boundary)
    rev = Rev(prm, packing)
    steps = int(argv[3])
    d = prm.alpha_rate * O.dt
    rev.begin([1 + d * prm.g0[0], d * prm.g0[1], d * prm.g0[2], 1 + d * prm.g0[3]])
    if not O.periodic:
        for w, c, h in ((1, 0, 0), (3, 3, 1)):
            O.bodies[rev.walls[w]].state.vel = Vector3(*[prm.alpha_rate * prm.g0[c] * rev.h0[h] if a == h else 0 for a in range(3)])
    t = time.time()
    O.run(steps, True)
    s = time.time() - t
    print(json.dumps({"n": prm.n, "steps": steps, "seconds": s, "ns_per_particle_step": 1e9 * s / (steps * prm.n)}))


def main(boundary, argv):
    """Entry of rev_periodic.py / rev_walls.py: a run, or `--bench SCENE STEPS`."""
    if len(argv) > 1 and argv[1] == "--bench":
        try:
            bench(boundary, argv)
        except (InputError, IndexError, KeyError, ValueError) as e:
            print("femxdem_yade: invalid input: %s (usage: --bench SCENE.json STEPS)" % e, file=sys.stderr)
            sys.exit(2)
    else:
        run(boundary, argv)
