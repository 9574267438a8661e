//! Contact-force stage: loops over the persistent pairs, applies the pair law, and
//! accumulates disc forces, torques and the Love stress sum `Σ f⊗l`.

use super::contact::{pair_force, ContactLaw};
use super::isa::multiversion;
use super::neighbours::Pair;
use super::particles::{NetForces, Particles};
use super::workspace::{Kin, Workspace};
use crate::math::{Mat2, Vec2};

/// What the force kernels read at one step, as one value: the contact law, the discs, the cell
/// `H` and its rate `Ḣ`, the time step, and the lab kinematics `ws.kin` (a disc's `x = H s`,
/// `v = Ḣ s + H ṡ` and its spin `ω r`). The kernels write only the pairs' springs and the net
/// forces, which they take beside it.
#[derive(Clone, Copy)]
pub(crate) struct ForceContext<'a> {
    pub law: &'a ContactLaw,
    pub p: &'a Particles,
    pub h: Mat2,
    pub hdot: Mat2,
    pub dt: f64,
    pub ws: &'a Workspace,
}

/// Lab kinematics `x = P s`, `v = Ṗ s + P ṡ` (after a neighbour rebuild has wrapped `s`; the
/// predictor computes them otherwise).
pub fn lab_kinematics(p: &Particles, h: &Mat2, hdot: &Mat2, ws: &mut Workspace) {
    for (i, k) in ws.kin[..p.len()].iter_mut().enumerate() {
        k.set_motion(h * p.s[i], hdot * p.s[i] + h * p.s1[i]);
        k.r = p.radius[i];
        k.wr = p.th1[i] * p.radius[i];
    }
}

multiversion! {
    /// Contact forces for all pairs into the net forces `net` (reset first); returns
    /// `Σ f_i ⊗ l_ij` (force on i, branch i→j). The branch vector through image `k` is
    /// `x_j + H k − x_i`, its rate `v_j + Ḣ k − v_i`; wall boxes (`PERIODIC = false`) have no
    /// images and skip that arithmetic. The torque arm is `r` (`CONTACT_ARM = false`) or
    /// `r − δ/2` (true), see [`super::contact::TorqueArm`].
    ///
    /// On baseline x86-64 the pairs go one at a time through `pair_loop`; where the CPU has
    /// AVX2 (x86-64-v3 and v4, [`super::isa`]), four at a time through `avx2::body`. Both give
    /// the same bits (`tests` below, and `tests/pinned.rs` at each level).
    pub fn contact_forces<const CLIP: bool, const PERIODIC: bool, const CONTACT_ARM: bool>(
        cx: &ForceContext<'_>, pairs: &mut [Pair], net: &mut NetForces,
    ) -> Mat2 => forces_body, avx2 forces_avx2
}

#[cfg(target_arch = "x86_64")]
use avx2::body as forces_avx2;

#[inline(always)]
fn forces_body<const CLIP: bool, const PERIODIC: bool, const CONTACT_ARM: bool>(
    cx: &ForceContext<'_>,
    pairs: &mut [Pair],
    net: &mut NetForces,
) -> Mat2 {
    let n = cx.p.len();
    let (force, torque) = reset(net, n);
    let (kin, h, hdot) = (&cx.ws.kin[..n], &cx.h, &cx.hdot);
    let love = pair_loop::<CLIP, PERIODIC, CONTACT_ARM>(cx.law, pairs, kin, force, torque, h, hdot, cx.dt, [0.0; 4]);
    Mat2::new(love[0], love[1], love[2], love[3])
}

/// Zeroes the net forces of `n` discs and hands out their columns.
#[inline(always)]
fn reset(net: &mut NetForces, n: usize) -> (&mut [Vec2], &mut [f64]) {
    net.force.clear();
    net.force.resize(n, Vec2::zeros());
    net.torque.clear();
    net.torque.resize(n, 0.0);
    (&mut net.force[..n], &mut net.torque[..n])
}

/// The torque arm of a disc of radius `r` in a contact of overlap `delta`.
#[inline(always)]
fn arm<const CONTACT_ARM: bool>(r: f64, delta: f64) -> f64 {
    if CONTACT_ARM {
        r - 0.5 * delta
    } else {
        r
    }
}

/// The pair law over `pairs`, one pair after the other, adding into `force`, `torque` and the
/// Love sum `love = [Σxx, Σxy, Σyx, Σyy]`, which it returns.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn pair_loop<const CLIP: bool, const PERIODIC: bool, const CONTACT_ARM: bool>(
    law: &ContactLaw,
    pairs: &mut [Pair],
    kin: &[Kin],
    force: &mut [Vec2],
    torque: &mut [f64],
    h: &Mat2,
    hdot: &Mat2,
    dt: f64,
    love: [f64; 4],
) -> [f64; 4] {
    let (h00, h10, h01, h11) = (h[(0, 0)], h[(1, 0)], h[(0, 1)], h[(1, 1)]);
    let (g00, g10, g01, g11) = (hdot[(0, 0)], hdot[(1, 0)], hdot[(0, 1)], hdot[(1, 1)]);
    let [mut sxx, mut sxy, mut syx, mut syy] = love;
    for pr in pairs.iter_mut() {
        let (i, j) = (pr.i as usize, pr.j as usize);
        let (ki, kj) = (&kin[i], &kin[j]);
        // Interior pairs (image [0, 0], most of them) skip the image terms: `x + 0·h` is `x`
        // bitwise except for x = −0, which leaves the same sums.
        let boundary = PERIODIC && pr.image != [0, 0];
        let (k0, k1) = (pr.image[0] as f64, pr.image[1] as f64);
        let (dx, dy) = if boundary {
            (kj.x + h00 * k0 + h01 * k1 - ki.x, kj.y + h10 * k0 + h11 * k1 - ki.y)
        } else {
            (kj.x - ki.x, kj.y - ki.y)
        };
        let (ri, rj) = (ki.r, kj.r);
        let rs = ri + rj;
        let dist2 = dx * dx + dy * dy;
        if dist2 >= rs * rs {
            pr.ft = 0.0;
            pr.fnorm = 0.0;
            continue;
        }
        let dist = dist2.sqrt();
        let (nx, ny) = (dx / dist, dy / dist);
        // t = perp(n) = (−n_y, n_x).
        let (wx, wy) = if boundary {
            (kj.vx + g00 * k0 + g01 * k1 - ki.vx, kj.vy + g10 * k0 + g11 * k1 - ki.vy)
        } else {
            (kj.vx - ki.vx, kj.vy - ki.vy)
        };
        let vn = wx * nx + wy * ny;
        let vt = (wx * -ny + wy * nx) - (ki.wr + kj.wr);
        let delta = rs - dist;
        let pf = pair_force::<CLIP>(law, delta, vn, vt, pr.cn, pr.ft, dt);
        pr.fnorm = pf.fnorm;
        pr.ft = pf.ft;
        let (fx, fy) = (nx * pf.fnorm + -ny * pf.ft, ny * pf.fnorm + nx * pf.ft);
        force[j].x += fx;
        force[j].y += fy;
        force[i].x -= fx;
        force[i].y -= fy;
        torque[i] -= arm::<CONTACT_ARM>(ri, delta) * pf.ft;
        torque[j] -= arm::<CONTACT_ARM>(rj, delta) * pf.ft;
        // Love sum with the force on i (−fj) and branch d: tension-positive.
        sxx -= fx * dx;
        sxy -= fx * dy;
        syx -= fy * dx;
        syy -= fy * dy;
    }
    [sxx, sxy, syx, syy]
}

/// The pair loop four pairs at a time in AVX2 registers, bitwise equal to [`pair_loop`]:
/// - each lane does the scalar loop's operations in its order (no FMA, no reordering);
/// - a lane whose pair does not touch gives `+0` for every sum it feeds, and adding `+0` leaves
///   any sum unchanged (sums start at `+0` and round-to-nearest never makes one `−0`);
/// - the sums into the discs and into the Love sum are taken lane by lane, in pair order.
#[cfg(target_arch = "x86_64")]
mod avx2 {
    use super::*;
    use std::arch::x86_64::*;

    /// Consts of the pair law and of the images, in registers.
    #[derive(Clone, Copy)]
    struct Consts {
        c0: __m256d,
        c1: __m256d,
        kn: __m256d,
        kt: __m256d,
        mu: __m256d,
        dt: __m256d,
    }

    /// Four pairs up to the forces: the geometry and the relative motion, lanes = pairs.
    #[derive(Clone, Copy)]
    struct Front {
        dx: __m256d,
        dy: __m256d,
        nx: __m256d,
        ny: __m256d,
        vn: __m256d,
        vt: __m256d,
        delta: __m256d,
        touch: __m256d,
        cn: __m256d,
        ft_old: __m256d,
        ri: __m256d,
        rj: __m256d,
    }

    const SIGN: f64 = -0.0;

    /// Byte offsets in a [`Pair`] (C layout) of the `[cn, ft]` and `[ft, fnorm]` couples.
    const CN: usize = std::mem::offset_of!(Pair, cn);
    const FT: usize = std::mem::offset_of!(Pair, ft);
    const _: () = assert!(FT == CN + 8 && std::mem::offset_of!(Pair, fnorm) == FT + 8);

    /// The address of the f64 at byte `offset` of pair `p`.
    #[inline(always)]
    fn spring(p: &Pair, offset: usize) -> *const f64 {
        (p as *const Pair).cast::<u8>().wrapping_add(offset).cast::<f64>()
    }

    /// As [`spring`], to write.
    #[inline(always)]
    fn spring_mut(p: &mut Pair, offset: usize) -> *mut f64 {
        (p as *mut Pair).cast::<u8>().wrapping_add(offset).cast::<f64>()
    }

    /// Loads, transposes and the geometry of pairs `c[0..4]` (their sqrt and divisions are the
    /// long latencies, started one chunk ahead of the forces that need them).
    #[inline(always)]
    unsafe fn front<const PERIODIC: bool>(c: &[Pair], kin: &[Kin], k: &Consts) -> Front {
        let zero = _mm256_setzero_pd();
        let mut d = [zero; 4];
        let (mut ra, mut rb) = ([_mm_setzero_pd(); 4], [_mm_setzero_pd(); 4]);
        for m in 0..4 {
            let pr = &c[m];
            let (i, j) = (pr.i as usize, pr.j as usize);
            let (ki, kj): (*const f64, *const f64) = ((&kin[i] as *const Kin).cast(), (&kin[j] as *const Kin).cast());
            // [x, y, vx, vy] of each disc, then [r, ωr]: 64-byte aligned lines.
            let a = _mm256_load_pd(ki);
            let mut b = _mm256_load_pd(kj);
            if PERIODIC && pr.image != [0, 0] {
                let (k0, k1) = (_mm256_set1_pd(pr.image[0] as f64), _mm256_set1_pd(pr.image[1] as f64));
                b = _mm256_add_pd(_mm256_add_pd(b, _mm256_mul_pd(k.c0, k0)), _mm256_mul_pd(k.c1, k1));
            }
            d[m] = _mm256_sub_pd(b, a);
            (ra[m], rb[m]) = (_mm_load_pd(ki.add(4)), _mm_load_pd(kj.add(4)));
        }
        // Lanes = pairs: [dx, dy, wx, wy], and r and ωr of each end, transposed.
        let (t0, t1) = (_mm256_unpacklo_pd(d[0], d[1]), _mm256_unpackhi_pd(d[0], d[1]));
        let (t2, t3) = (_mm256_unpacklo_pd(d[2], d[3]), _mm256_unpackhi_pd(d[2], d[3]));
        let dx = _mm256_permute2f128_pd::<0x20>(t0, t2);
        let wx = _mm256_permute2f128_pd::<0x31>(t0, t2);
        let dy = _mm256_permute2f128_pd::<0x20>(t1, t3);
        let wy = _mm256_permute2f128_pd::<0x31>(t1, t3);
        let (lo, hi) = (_mm256_set_m128d(ra[2], ra[0]), _mm256_set_m128d(ra[3], ra[1]));
        let (ri, wri) = (_mm256_unpacklo_pd(lo, hi), _mm256_unpackhi_pd(lo, hi));
        let (lo, hi) = (_mm256_set_m128d(rb[2], rb[0]), _mm256_set_m128d(rb[3], rb[1]));
        let (rj, wrj) = (_mm256_unpacklo_pd(lo, hi), _mm256_unpackhi_pd(lo, hi));
        let rs = _mm256_add_pd(ri, rj);
        let wsum = _mm256_add_pd(wri, wrj);
        let dist2 = _mm256_add_pd(_mm256_mul_pd(dx, dx), _mm256_mul_pd(dy, dy));
        // Touching: not `dist2 >= rs²` (a NaN touches, as in the scalar loop).
        let touch = _mm256_cmp_pd::<_CMP_NGE_UQ>(dist2, _mm256_mul_pd(rs, rs));
        let dist = _mm256_sqrt_pd(dist2);
        let nx = _mm256_div_pd(dx, dist);
        let ny = _mm256_div_pd(dy, dist);
        let mny = _mm256_xor_pd(ny, _mm256_set1_pd(SIGN));
        let vn = _mm256_add_pd(_mm256_mul_pd(wx, nx), _mm256_mul_pd(wy, ny));
        let vt = _mm256_sub_pd(_mm256_add_pd(_mm256_mul_pd(wx, mny), _mm256_mul_pd(wy, nx)), wsum);
        let delta = _mm256_sub_pd(rs, dist);
        // [cn, ft] of each pair, transposed.
        let q = |m: usize| _mm_loadu_pd(spring(&c[m], CN));
        let (lo, hi) = (_mm256_set_m128d(q(2), q(0)), _mm256_set_m128d(q(3), q(1)));
        let (cn, ft_old) = (_mm256_unpacklo_pd(lo, hi), _mm256_unpackhi_pd(lo, hi));
        Front { dx, dy, nx, ny, vn, vt, delta, touch, cn, ft_old, ri, rj }
    }

    /// The pair law of `f`'s four pairs, their new spring values into `c`, and their sums into
    /// the discs and the Love sum, pair by pair.
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    unsafe fn back<const CLIP: bool, const CONTACT_ARM: bool>(
        f: &Front,
        c: &mut [Pair],
        force: &mut [Vec2],
        torque: &mut [f64],
        k: &Consts,
        love: &mut __m256d,
    ) {
        let zero = _mm256_setzero_pd();
        let sign = _mm256_set1_pd(SIGN);
        let touch = f.touch;
        // pair_force, lane by lane: max(0, fn) keeps −0 and NaN as `if fn < 0 { fn = 0 }` does.
        let mut fnorm = _mm256_sub_pd(_mm256_mul_pd(k.kn, f.delta), _mm256_mul_pd(f.cn, f.vn));
        if CLIP {
            fnorm = _mm256_max_pd(zero, fnorm);
        }
        let ft = _mm256_sub_pd(f.ft_old, _mm256_mul_pd(_mm256_mul_pd(k.kt, f.vt), k.dt));
        let fmax = _mm256_mul_pd(k.mu, if CLIP { fnorm } else { _mm256_andnot_pd(sign, fnorm) });
        let over = _mm256_cmp_pd::<_CMP_GT_OQ>(_mm256_andnot_pd(sign, ft), fmax);
        let capped = _mm256_or_pd(_mm256_andnot_pd(sign, fmax), _mm256_and_pd(sign, ft));
        let ft = _mm256_blendv_pd(ft, capped, over);
        let (fnorm, ft) = (_mm256_and_pd(fnorm, touch), _mm256_and_pd(ft, touch));
        let mny = _mm256_xor_pd(f.ny, sign);
        let fx = _mm256_and_pd(_mm256_add_pd(_mm256_mul_pd(f.nx, fnorm), _mm256_mul_pd(mny, ft)), touch);
        let fy = _mm256_and_pd(_mm256_add_pd(_mm256_mul_pd(f.ny, fnorm), _mm256_mul_pd(f.nx, ft)), touch);
        // Love terms [fx dx, fx dy, fy dx, fy dy] of each pair, subtracted in pair order.
        let pxx = _mm256_and_pd(_mm256_mul_pd(fx, f.dx), touch);
        let pxy = _mm256_and_pd(_mm256_mul_pd(fx, f.dy), touch);
        let pyx = _mm256_and_pd(_mm256_mul_pd(fy, f.dx), touch);
        let pyy = _mm256_and_pd(_mm256_mul_pd(fy, f.dy), touch);
        let (u0, u1) = (_mm256_unpacklo_pd(pxx, pxy), _mm256_unpackhi_pd(pxx, pxy));
        let (u2, u3) = (_mm256_unpacklo_pd(pyx, pyy), _mm256_unpackhi_pd(pyx, pyy));
        let mut l = *love;
        l = _mm256_sub_pd(l, _mm256_permute2f128_pd::<0x20>(u0, u2));
        l = _mm256_sub_pd(l, _mm256_permute2f128_pd::<0x20>(u1, u3));
        l = _mm256_sub_pd(l, _mm256_permute2f128_pd::<0x31>(u0, u2));
        l = _mm256_sub_pd(l, _mm256_permute2f128_pd::<0x31>(u1, u3));
        *love = l;
        // Torques in registers too (a masked lane: ft = +0 and a finite arm give +0).
        let (ai, aj) = if CONTACT_ARM {
            let hd = _mm256_mul_pd(_mm256_set1_pd(0.5), _mm256_and_pd(f.delta, touch));
            (_mm256_sub_pd(f.ri, hd), _mm256_sub_pd(f.rj, hd))
        } else {
            (f.ri, f.rj)
        };
        let mut out = [[0.0f64; 4]; 2];
        _mm256_storeu_pd(out[0].as_mut_ptr(), _mm256_mul_pd(ai, ft));
        _mm256_storeu_pd(out[1].as_mut_ptr(), _mm256_mul_pd(aj, ft));
        let [ti, tj] = out;
        // Per pair [fx, fy] and [ft, fn] (lanes 0, 2 in the low halves' unpacks, 1, 3 in the high).
        let (f02, f13) = (_mm256_unpacklo_pd(fx, fy), _mm256_unpackhi_pd(fx, fy));
        let (p02, p13) = (_mm256_unpacklo_pd(ft, fnorm), _mm256_unpackhi_pd(ft, fnorm));
        let fq = [
            _mm256_castpd256_pd128(f02),
            _mm256_castpd256_pd128(f13),
            _mm256_extractf128_pd::<1>(f02),
            _mm256_extractf128_pd::<1>(f13),
        ];
        let pq = [
            _mm256_castpd256_pd128(p02),
            _mm256_castpd256_pd128(p13),
            _mm256_extractf128_pd::<1>(p02),
            _mm256_extractf128_pd::<1>(p13),
        ];
        for m in 0..4 {
            let (i, j) = (c[m].i as usize, c[m].j as usize);
            _mm_storeu_pd(spring_mut(&mut c[m], FT), pq[m]);
            let fj = (&mut force[j] as *mut Vec2).cast::<f64>();
            _mm_storeu_pd(fj, _mm_add_pd(_mm_loadu_pd(fj), fq[m]));
            let fi = (&mut force[i] as *mut Vec2).cast::<f64>();
            _mm_storeu_pd(fi, _mm_sub_pd(_mm_loadu_pd(fi), fq[m]));
            torque[i] -= ti[m];
            torque[j] -= tj[m];
        }
    }

    /// [`super::contact_forces`] four pairs at a time (inlined into its v3 and v4 compilations).
    #[inline(always)]
    pub unsafe fn body<const CLIP: bool, const PERIODIC: bool, const CONTACT_ARM: bool>(
        cx: &ForceContext<'_>,
        pairs: &mut [Pair],
        net: &mut NetForces,
    ) -> Mat2 {
        let (law, h, hdot, dt) = (cx.law, &cx.h, &cx.hdot, cx.dt);
        let n = cx.p.len();
        let (force, torque) = reset(net, n);
        let kin = &cx.ws.kin[..n];
        let k = Consts {
            // Image shifts of [x, y, vx, vy]: H k and Ḣ k, column by column.
            c0: _mm256_setr_pd(h[(0, 0)], h[(1, 0)], hdot[(0, 0)], hdot[(1, 0)]),
            c1: _mm256_setr_pd(h[(0, 1)], h[(1, 1)], hdot[(0, 1)], hdot[(1, 1)]),
            kn: _mm256_set1_pd(law.kn),
            kt: _mm256_set1_pd(law.kt),
            mu: _mm256_set1_pd(law.mu),
            dt: _mm256_set1_pd(dt),
        };
        let mut love = _mm256_setzero_pd();
        let chunks = pairs.len() / 4;
        if chunks > 0 {
            // Software-pipelined: the front of chunk c + 1 (its loads, sqrt and divisions) is
            // issued before the back of chunk c; the backs run in chunk order.
            let chunk = |c: usize| 4 * c..4 * c + 4;
            let mut f = front::<PERIODIC>(&pairs[chunk(0)], kin, &k);
            for c in 1..chunks {
                let g = front::<PERIODIC>(&pairs[chunk(c)], kin, &k);
                back::<CLIP, CONTACT_ARM>(&f, &mut pairs[chunk(c - 1)], force, torque, &k, &mut love);
                f = g;
            }
            back::<CLIP, CONTACT_ARM>(&f, &mut pairs[chunk(chunks - 1)], force, torque, &k, &mut love);
        }
        let mut acc = [0.0f64; 4];
        _mm256_storeu_pd(acc.as_mut_ptr(), love);
        let love = pair_loop::<CLIP, PERIODIC, CONTACT_ARM>(
            law,
            &mut pairs[4 * chunks..],
            kin,
            force,
            torque,
            h,
            hdot,
            dt,
            acc,
        );
        Mat2::new(love[0], love[1], love[2], love[3])
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dem::contact::TorqueArm;
    use rand::{Rng, SeedableRng};

    /// A random scene for the pair loop: discs crowded in a small cell (most pairs touch, deep or
    /// shallow; pairs through images, some of a disc with itself, touch or not), sliding and
    /// sticking springs, approaching and separating pairs.
    fn scene(n: usize, npairs: usize, seed: u64, periodic: bool) -> (Vec<Pair>, Particles, Workspace, Mat2, Mat2) {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let radius: Vec<f64> = (0..n).map(|_| rng.gen_range(0.5..1.6)).collect();
        let p = Particles::new(radius.clone(), vec![Vec2::zeros(); n], 1.0);
        let h = Mat2::new(2.6, 0.3, -0.2, 2.5);
        let hdot = Mat2::new(0.01, -0.02, 0.003, -0.01);
        let mut ws = Workspace::default();
        ws.fit(n);
        for (k, r) in ws.kin.iter_mut().zip(&radius) {
            let x = h * Vec2::new(rng.gen_range(0.0..1.0), rng.gen_range(0.0..1.0));
            let v = Vec2::new(rng.gen_range(-1.0..1.0), rng.gen_range(-1.0..1.0));
            k.set_motion(x, v);
            k.r = *r;
            k.wr = rng.gen_range(-0.5..0.5) * r;
        }
        let pairs = (0..npairs)
            .map(|_| {
                let i = rng.gen_range(0..n);
                // Wall boxes have no images: no pair of a disc with itself.
                let j = if periodic && rng.gen_bool(0.1) { i } else { rng.gen_range(0..n) };
                let j = if !periodic && j == i { (i + 1) % n } else { j };
                // A disc meets itself only through an image (as in a neighbour list).
                let image = if !periodic {
                    [0, 0]
                } else if i == j {
                    [1, 0]
                } else if rng.gen_bool(0.3) {
                    [1, rng.gen_range(-1..=1)]
                } else {
                    [0, 0]
                };
                let ft = rng.gen_range(-2.0..2.0) * if rng.gen_bool(0.3) { 1e3 } else { 1.0 };
                Pair { i: i as u32, j: j as u32, image, cn: rng.gen_range(0.0..5.0), ft, fnorm: 0.0 }
            })
            .collect();
        (pairs, p, ws, h, hdot)
    }

    fn run<const CLIP: bool, const PERIODIC: bool, const ARM: bool>(seed: u64, npairs: usize) {
        let (pairs, p, ws, h, hdot) = scene(40, npairs, seed, PERIODIC);
        let torque_arm = if ARM { TorqueArm::ContactPoint } else { TorqueArm::Radius };
        let law = ContactLaw { kn: 1e3, kt: 1e3, zeta: 0.1, mu: 0.5, clip_tension: CLIP, torque_arm };
        let (mut pa, mut pb) = (pairs.clone(), pairs);
        let (mut na, mut nb) = (NetForces::default(), NetForces::default());
        let cx = ForceContext { law: &law, p: &p, h, hdot, dt: 1e-3, ws: &ws };
        let la = forces_body::<CLIP, PERIODIC, ARM>(&cx, &mut pa, &mut na);
        let lb = contact_forces::<CLIP, PERIODIC, ARM>(&cx, &mut pb, &mut nb);
        let bits = |x: f64| x.to_bits();
        let what = format!("CLIP={CLIP} PERIODIC={PERIODIC} ARM={ARM} seed={seed} pairs={npairs}");
        assert!(la.iter().all(|x| x.is_finite()), "{what}: Love sum {la}");
        assert!(la.iter().zip(lb.iter()).all(|(a, b)| bits(*a) == bits(*b)), "{what}: Love sum {la} vs {lb}");
        for (k, (a, b)) in pa.iter().zip(&pb).enumerate() {
            assert_eq!((bits(a.fnorm), bits(a.ft)), (bits(b.fnorm), bits(b.ft)), "{what}: pair {k}: {a:?} vs {b:?}");
        }
        for i in 0..p.len() {
            let (fa, fb) = (na.force[i], nb.force[i]);
            assert_eq!((bits(fa.x), bits(fa.y)), (bits(fb.x), bits(fb.y)), "{what}: force on {i}");
            assert_eq!(bits(na.torque[i]), bits(nb.torque[i]), "{what}: torque on {i}");
        }
        let touching = pa.iter().filter(|q| q.fnorm != 0.0).count();
        let self_touching = pa.iter().filter(|q| q.i == q.j && q.fnorm != 0.0).count();
        assert!(!PERIODIC || self_touching > 0, "{what}: no disc touches its image");
        let sliding = pa.iter().filter(|q| q.fnorm != 0.0 && law.is_sliding(q.ft, q.fnorm.abs())).count();
        assert!(touching > npairs / 4 && touching < npairs, "{what}: {touching} touching");
        assert!(sliding > 0 && sliding < touching, "{what}: {sliding} sliding");
    }

    fn all(seed: u64, npairs: usize) {
        run::<true, true, false>(seed, npairs);
        run::<true, true, true>(seed, npairs);
        run::<true, false, false>(seed, npairs);
        run::<true, false, true>(seed, npairs);
        run::<false, true, false>(seed, npairs);
        run::<false, true, true>(seed, npairs);
        run::<false, false, false>(seed, npairs);
        run::<false, false, true>(seed, npairs);
    }

    /// The dispatched pair loop (AVX2 at v3/v4) gives the bits of the scalar one.
    #[test]
    fn the_avx2_pair_loop_gives_the_bits_of_the_scalar_one() {
        // Pair counts with every remainder mod 4 (the scalar tail) and a long run.
        for (seed, npairs) in [(1, 400), (2, 401), (3, 402), (4, 403), (5, 2000)] {
            all(seed, npairs);
        }
    }
}
