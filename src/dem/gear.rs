//! Third-order Gear predictor–corrector for second-order equations (Allen & Tildesley,
//! four values r, ṙ, r̈, r⃛), corrector coefficients (1/6, 5/6, 1, 1/3).
//!
//! Predictor: the Taylor series to third order. Corrector, with `Δa = a(r_p) − r̈_p`:
//! `r += c0·Δa·dt²/2`, `ṙ += c1·Δa·dt/2`, `r̈ += c2·Δa`, `r⃛ += 3c3·Δa/dt`.

use super::isa::multiversion;
use super::particles::{NetForces, Particles};
use super::workspace::Kin;
use crate::math::{Mat2, Vec2};
use std::ops::Range;

pub const C0: f64 = 1.0 / 6.0;
pub const C1: f64 = 5.0 / 6.0;
pub const C2: f64 = 1.0;
pub const C3: f64 = 1.0 / 3.0;

#[inline(always)]
fn predict1<T>(r: &mut T, r1: &mut T, r2: &mut T, r3: T, dt: f64)
where
    T: Copy + std::ops::Add<Output = T> + std::ops::Mul<f64, Output = T>,
{
    let (h2, h3) = (dt * dt * 0.5, dt * dt * dt / 6.0);
    *r = *r + *r1 * dt + *r2 * h2 + r3 * h3;
    *r1 = *r1 + *r2 * dt + r3 * h2;
    *r2 = *r2 + r3 * dt;
}

multiversion! {
    /// Predictor stage for all discs, fused with the lab kinematics of the predicted state
    /// (`x = P s`, `v = Ṗ s + P ṡ`, `r` and `ω·r` into `kin`): one pass over the columns
    /// instead of two. Returns the largest radius (for the Verlet test, read in the same pass).
    ///
    /// Compiled for each instruction-set level, chosen at run time ([`super::isa`]).
    pub fn predict<>(
        p: &mut Particles, dt: f64, frame: &Mat2, frame_dot: &Mat2, kin: &mut [Kin],
    ) -> f64 => predict_body, avx2 predict_avx2
}

#[inline(always)]
fn predict_body(p: &mut Particles, dt: f64, frame: &Mat2, frame_dot: &Mat2, kin: &mut [Kin]) -> f64 {
    predict_range(p, 0..p.len(), &Predictor { dt, frame: *frame, frame_dot: *frame_dot }, kin)
}

/// The predictor of discs `r` (rotations, then translations with their lab kinematics); returns
/// their largest radius.
#[inline(always)]
fn predict_range(p: &mut Particles, r: Range<usize>, q: &Predictor, kin: &mut [Kin]) -> f64 {
    predict_rotations(p, r.clone(), q.dt);
    predict_translations(p, r, q.dt, &q.frame, &q.frame_dot, kin, 0.0)
}

/// What the predictor reads besides the discs: `dt` and the frame `P`, `Ṗ` of the predicted
/// state.
pub struct Predictor {
    pub dt: f64,
    pub frame: Mat2,
    pub frame_dot: Mat2,
}

/// The predictor of the rotations of discs `r`, in a loop of its own: plain f64 columns, which
/// the compiler packs several discs at a time.
#[inline(always)]
fn predict_rotations(p: &mut Particles, r: Range<usize>, dt: f64) {
    let (th, th1, th2, th3) = (&mut p.th[r.clone()], &mut p.th1[r.clone()], &mut p.th2[r.clone()], &p.th3[r]);
    for i in 0..th.len() {
        predict1(&mut th[i], &mut th1[i], &mut th2[i], th3[i], dt);
    }
}

/// The predictor of the translations of discs `r`, with their lab kinematics (after
/// [`predict_rotations`], whose ω it reads); returns the largest radius of them and `rmax`.
#[inline(always)]
fn predict_translations(
    p: &mut Particles,
    r: Range<usize>,
    dt: f64,
    frame: &Mat2,
    frame_dot: &Mat2,
    kin: &mut [Kin],
    mut rmax: f64,
) -> f64 {
    let n = p.len();
    let (s, s1, s2, s3) = (&mut p.s[..n], &mut p.s1[..n], &mut p.s2[..n], &p.s3[..n]);
    let (radius, th1, kin) = (&p.radius[..n], &p.th1[..n], &mut kin[..n]);
    for i in r {
        predict1(&mut s[i], &mut s1[i], &mut s2[i], s3[i], dt);
        let k = &mut kin[i];
        k.set_motion(frame * s[i], frame_dot * s[i] + frame * s1[i]);
        k.r = radius[i];
        k.wr = th1[i] * radius[i];
        rmax = rmax.max(radius[i]);
    }
    rmax
}

multiversion! {
    /// Corrector stage, fused with the accelerations at the predicted state: the reduced
    /// acceleration `s̈ = P⁻¹f/m` (`finv = P⁻¹`) and `θ̈ = τ/I` from the net forces. Returns the
    /// largest squared reduced displacement from `s_ref` (for the Verlet-skin test), NaN if the
    /// state is not finite.
    ///
    /// Compiled for each instruction-set level, chosen at run time ([`super::isa`]).
    pub fn correct<>(
        p: &mut Particles, finv: &Mat2, net: &NetForces, dt: f64, s_ref: &[Vec2],
    ) -> f64 => correct_body, avx2 correct_avx2
}

#[inline(always)]
fn correct_body(p: &mut Particles, finv: &Mat2, net: &NetForces, dt: f64, s_ref: &[Vec2]) -> f64 {
    let (max_d2, finite) = correct_range(p, 0..p.len(), &Corrector { finv: *finv, net, dt, s_ref });
    finish(max_d2, finite)
}

/// The corrector of discs `r` (translations, then rotations); returns their largest d² and
/// whether they are finite.
#[inline(always)]
fn correct_range(p: &mut Particles, r: Range<usize>, c: &Corrector) -> (f64, bool) {
    let (max_d2, finite) = correct_translations(p, r.clone(), &c.finv, c.net, c.dt, c.s_ref, 0.0, true);
    let spins = correct_rotations(p, r, c.net, c.dt);
    (max_d2, finite && spins)
}

/// Discs per block of [`correct_predict`]: a block's Gear columns (about 200 B a disc) stay in
/// L1/L2 between its corrector and its predictor.
const FUSED_BLOCK: usize = 256;

/// What the corrector reads besides the discs: `finv = P⁻¹` of the step being corrected, the
/// net forces, `dt` and the Verlet reference positions.
pub struct Corrector<'a> {
    pub finv: Mat2,
    pub net: &'a NetForces,
    pub dt: f64,
    pub s_ref: &'a [Vec2],
}

/// What a fused corrector–predictor pass reads besides the discs: the corrector's inputs and
/// the predictor's, the latter with the frame of the next step.
pub struct Handover<'a> {
    pub correct: Corrector<'a>,
    pub predict: Predictor,
}

multiversion! {
    /// One step's corrector ([`correct`]) and the next step's predictor ([`predict`]), block by
    /// block over the discs, so that each block is read and written once instead of twice: the
    /// bits of the two passes, since every disc's update is its own and a largest value does
    /// not depend on the order. Returns `(largest d² or NaN, largest radius)`.
    pub fn correct_predict<>(p: &mut Particles, h: &Handover, kin: &mut [Kin]) -> (f64, f64)
        => correct_predict_body, avx2 correct_predict_avx2
}

#[inline(always)]
fn correct_predict_body(p: &mut Particles, h: &Handover, kin: &mut [Kin]) -> (f64, f64) {
    // SAFETY: the scalar kernels need nothing of the CPU.
    unsafe { fused::<Scalar>(p, h, kin) }
}

/// The corrector and predictor of a range of discs at one instruction-set level.
trait RangeKernels {
    /// # Safety
    /// The CPU has what the level needs.
    unsafe fn correct(p: &mut Particles, r: Range<usize>, h: &Handover) -> (f64, bool);
    /// # Safety
    /// As for `correct`.
    unsafe fn predict(p: &mut Particles, r: Range<usize>, h: &Handover, kin: &mut [Kin]) -> f64;
}

/// `impl RangeKernels for $level` by its range corrector and predictor.
macro_rules! range_kernels {
    ($level:ident => $correct:ident, $predict:ident) => {
        impl RangeKernels for $level {
            #[inline(always)]
            unsafe fn correct(p: &mut Particles, r: Range<usize>, h: &Handover) -> (f64, bool) {
                $correct(p, r, &h.correct)
            }
            #[inline(always)]
            unsafe fn predict(p: &mut Particles, r: Range<usize>, h: &Handover, kin: &mut [Kin]) -> f64 {
                $predict(p, r, &h.predict, kin)
            }
        }
    };
}

struct Scalar;
range_kernels!(Scalar => correct_range, predict_range);

/// [`correct_predict`]'s loop over blocks with the kernels of level `K`. (A loop, not a
/// closure: the AVX2 kernels must stay in their caller's compilation.)
///
/// # Safety
/// As for `K`'s kernels.
#[inline(always)]
unsafe fn fused<K: RangeKernels>(p: &mut Particles, h: &Handover, kin: &mut [Kin]) -> (f64, f64) {
    let mut acc = Blocks::default();
    for r in acc.ranges(p.len()) {
        let (m, f) = K::correct(p, r.clone(), h);
        acc.add(m, f, K::predict(p, r, h, kin));
    }
    acc.finish()
}

/// The blocks of [`correct_predict`] and the fold of their `(largest d², finite, largest
/// radius)`.
struct Blocks {
    max_d2: f64,
    finite: bool,
    rmax: f64,
}

impl Default for Blocks {
    fn default() -> Self {
        Blocks { max_d2: 0.0, finite: true, rmax: 0.0 }
    }
}

impl Blocks {
    #[inline(always)]
    fn ranges(&self, n: usize) -> impl Iterator<Item = Range<usize>> {
        (0..n).step_by(FUSED_BLOCK).map(move |lo| lo..(lo + FUSED_BLOCK).min(n))
    }
    #[inline(always)]
    fn add(&mut self, max_d2: f64, finite: bool, rmax: f64) {
        self.max_d2 = self.max_d2.max(max_d2);
        self.finite &= finite;
        self.rmax = self.rmax.max(rmax);
    }
    /// `(largest d² or NaN, largest radius)`.
    #[inline(always)]
    fn finish(&self) -> (f64, f64) {
        (finish(self.max_d2, self.finite), self.rmax)
    }
}

/// The corrector's gains `(c0 dt²/2, c1 dt/2, 3 c3/dt)`.
#[inline(always)]
fn gains(dt: f64) -> (f64, f64, f64) {
    (C0 * dt * dt * 0.5, C1 * dt * 0.5, 3.0 * C3 / dt)
}

/// The corrector of the translations of discs `r`; returns the largest d² of them and
/// `max_d2`, and whether they and `finite` are finite.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn correct_translations(
    p: &mut Particles,
    r: Range<usize>,
    finv: &Mat2,
    net: &NetForces,
    dt: f64,
    s_ref: &[Vec2],
    mut max_d2: f64,
    mut finite: bool,
) -> (f64, bool) {
    let (k0, k1, k3) = gains(dt);
    let n = p.len();
    let (force, s_ref, mass) = (&net.force[..n], &s_ref[..n], &p.mass[..n]);
    let (s, s1, s2, s3) = (&mut p.s[..n], &mut p.s1[..n], &mut p.s2[..n], &mut p.s3[..n]);
    for i in r {
        let da = finv * force[i] / mass[i] - s2[i];
        s[i] += da * k0;
        s1[i] += da * k1;
        s2[i] += da * C2;
        s3[i] += da * k3;
        let d2 = (s[i] - s_ref[i]).norm_squared();
        finite &= d2.is_finite();
        max_d2 = max_d2.max(d2);
    }
    (max_d2, finite)
}

/// The corrector of the rotations of discs `r`, in a loop of its own (plain f64 columns, packed
/// several discs at a time); returns whether the spins are finite.
#[inline(always)]
fn correct_rotations(p: &mut Particles, r: Range<usize>, net: &NetForces, dt: f64) -> bool {
    let (k0, k1, k3) = gains(dt);
    let (torque, inertia) = (&net.torque[r.clone()], &p.inertia[r.clone()]);
    let (th, th1, th2, th3) = (&mut p.th[r.clone()], &mut p.th1[r.clone()], &mut p.th2[r.clone()], &mut p.th3[r]);
    let mut finite = true;
    for i in 0..th.len() {
        let dw = torque[i] / inertia[i] - th2[i];
        th[i] += dw * k0;
        th1[i] += dw * k1;
        th2[i] += dw * C2;
        th3[i] += dw * k3;
        finite &= th1[i].is_finite();
    }
    finite
}

/// The corrector's result: the largest d², or NaN if the state is not finite.
#[inline(always)]
fn finish(max_d2: f64, finite: bool) -> f64 {
    if finite {
        max_d2
    } else {
        f64::NAN
    }
}

/// Two discs' `[x, y]` in one AVX2 register, for [`predict1`]'s arithmetic lane by lane. A
/// `Two` is only ever built by AVX2 code (in [`predict_avx2`]), so its operators run only where
/// the CPU has AVX2.
#[cfg(target_arch = "x86_64")]
#[derive(Clone, Copy)]
struct Two(std::arch::x86_64::__m256d);

#[cfg(target_arch = "x86_64")]
impl std::ops::Add for Two {
    type Output = Two;
    #[inline(always)]
    fn add(self, o: Two) -> Two {
        // SAFETY: a `Two` exists only where AVX2 is present (see the type).
        Two(unsafe { std::arch::x86_64::_mm256_add_pd(self.0, o.0) })
    }
}

#[cfg(target_arch = "x86_64")]
impl std::ops::Mul<f64> for Two {
    type Output = Two;
    #[inline(always)]
    fn mul(self, k: f64) -> Two {
        // SAFETY: as for `add`.
        Two(unsafe { std::arch::x86_64::_mm256_mul_pd(self.0, std::arch::x86_64::_mm256_set1_pd(k)) })
    }
}

/// The 2×2 matrix `m` times two discs' vectors `[a, b]` (lanes `[a_x, a_y, b_x, b_y]`), each as
/// nalgebra forms it: `m₀₀ v_x + m₀₁ v_y`, `m₁₀ v_x + m₁₁ v_y`.
#[cfg(target_arch = "x86_64")]
#[inline(always)]
unsafe fn mat_two(m: &Mat2, v: std::arch::x86_64::__m256d) -> std::arch::x86_64::__m256d {
    use std::arch::x86_64::*;
    let c0 = _mm256_setr_pd(m[(0, 0)], m[(1, 0)], m[(0, 0)], m[(1, 0)]);
    let c1 = _mm256_setr_pd(m[(0, 1)], m[(1, 1)], m[(0, 1)], m[(1, 1)]);
    _mm256_add_pd(_mm256_mul_pd(c0, _mm256_permute_pd::<0b0000>(v)), _mm256_mul_pd(c1, _mm256_permute_pd::<0b1111>(v)))
}

/// [`predict_body`] two discs at a time in AVX2 registers, the same operations lane by lane.
#[cfg(target_arch = "x86_64")]
#[inline(always)]
unsafe fn predict_avx2(p: &mut Particles, dt: f64, frame: &Mat2, frame_dot: &Mat2, kin: &mut [Kin]) -> f64 {
    predict_range_avx2(p, 0..p.len(), &Predictor { dt, frame: *frame, frame_dot: *frame_dot }, kin)
}

/// [`predict_range`] two discs at a time in AVX2 registers.
#[cfg(target_arch = "x86_64")]
#[inline(always)]
unsafe fn predict_range_avx2(p: &mut Particles, r: Range<usize>, q: &Predictor, kin: &mut [Kin]) -> f64 {
    use std::arch::x86_64::*;
    let (dt, frame, frame_dot) = (q.dt, &q.frame, &q.frame_dot);
    predict_rotations(p, r.clone(), dt);
    let (s, s1, s2, s3) = (&mut p.s[r.clone()], &mut p.s1[r.clone()], &mut p.s2[r.clone()], &p.s3[r.clone()]);
    let (radius, th1, kin_r) = (&p.radius[r.clone()], &p.th1[r.clone()], &mut kin[r.clone()]);
    let mut rmax = _mm_setzero_pd();
    let pairs = s.len() / 2;
    for k in 0..pairs {
        let i = 2 * k;
        // Vec2 is two contiguous f64: discs i and i + 1 in one register.
        let col = |c: &[Vec2]| c[i..i + 2].as_ptr().cast::<f64>();
        let (mut r, mut r1, mut r2) =
            (Two(_mm256_loadu_pd(col(s))), Two(_mm256_loadu_pd(col(s1))), Two(_mm256_loadu_pd(col(s2))));
        predict1(&mut r, &mut r1, &mut r2, Two(_mm256_loadu_pd(col(s3))), dt);
        _mm256_storeu_pd(s[i..i + 2].as_mut_ptr().cast(), r.0);
        _mm256_storeu_pd(s1[i..i + 2].as_mut_ptr().cast(), r1.0);
        _mm256_storeu_pd(s2[i..i + 2].as_mut_ptr().cast(), r2.0);
        let x = mat_two(frame, r.0);
        let v = _mm256_add_pd(mat_two(frame_dot, r.0), mat_two(frame, r1.0));
        let rad = _mm_loadu_pd(radius[i..i + 2].as_ptr());
        let wr = _mm_mul_pd(_mm_loadu_pd(th1[i..i + 2].as_ptr()), rad);
        let (ka, kb): (*mut f64, *mut f64) =
            ((&mut kin_r[i] as *mut Kin).cast(), (&mut kin_r[i + 1] as *mut Kin).cast());
        _mm256_store_pd(ka, _mm256_permute2f128_pd::<0x20>(x, v));
        _mm256_store_pd(kb, _mm256_permute2f128_pd::<0x31>(x, v));
        _mm_store_pd(ka.add(4), _mm_unpacklo_pd(rad, wr));
        _mm_store_pd(kb.add(4), _mm_unpackhi_pd(rad, wr));
        // max(rad, m) returns m for a NaN radius, as f64::max does.
        rmax = _mm_max_pd(rad, rmax);
    }
    let mut m = [0.0f64; 2];
    _mm_storeu_pd(m.as_mut_ptr(), rmax);
    predict_translations(p, r.start + 2 * pairs..r.end, dt, frame, frame_dot, kin, m[0].max(m[1]))
}

/// [`correct_body`] two discs at a time in AVX2 registers, the same operations lane by lane
/// (the largest d² is order-free on finite values, and a non-finite one gives NaN either way).
#[cfg(target_arch = "x86_64")]
#[inline(always)]
unsafe fn correct_avx2(p: &mut Particles, finv: &Mat2, net: &NetForces, dt: f64, s_ref: &[Vec2]) -> f64 {
    let (max_d2, finite) = correct_range_avx2(p, 0..p.len(), &Corrector { finv: *finv, net, dt, s_ref });
    finish(max_d2, finite)
}

/// [`correct_range`] two discs at a time in AVX2 registers.
#[cfg(target_arch = "x86_64")]
#[inline(always)]
unsafe fn correct_range_avx2(p: &mut Particles, r: Range<usize>, c: &Corrector) -> (f64, bool) {
    use std::arch::x86_64::*;
    let (finv, net, dt, s_ref) = (&c.finv, c.net, c.dt, c.s_ref);
    let (k0, k1, k3) = gains(dt);
    let (force, s_ref_n, mass) = (&net.force[r.clone()], &s_ref[r.clone()], &p.mass[r.clone()]);
    let (s, s1, s2, s3) = (&mut p.s[r.clone()], &mut p.s1[r.clone()], &mut p.s2[r.clone()], &mut p.s3[r.clone()]);
    let (vk0, vk1, vc2, vk3) = (_mm256_set1_pd(k0), _mm256_set1_pd(k1), _mm256_set1_pd(C2), _mm256_set1_pd(k3));
    let inf = _mm256_set1_pd(f64::INFINITY);
    let mut vmax = _mm256_setzero_pd();
    let mut fin = _mm256_castsi256_pd(_mm256_set1_epi64x(-1));
    let pairs = s.len() / 2;
    for k in 0..pairs {
        let i = 2 * k;
        let col = |c: &[Vec2]| c[i..i + 2].as_ptr().cast::<f64>();
        let m = _mm256_permute4x64_pd::<0b01_01_00_00>(_mm256_castpd128_pd256(_mm_loadu_pd(mass[i..i + 2].as_ptr())));
        let da = _mm256_sub_pd(_mm256_div_pd(mat_two(finv, _mm256_loadu_pd(col(force))), m), _mm256_loadu_pd(col(s2)));
        let add = |c: &mut [Vec2], kx: __m256d| {
            let q = c[i..i + 2].as_mut_ptr().cast::<f64>();
            let y = _mm256_add_pd(_mm256_loadu_pd(q), _mm256_mul_pd(da, kx));
            _mm256_storeu_pd(q, y);
            y
        };
        let snew = add(s, vk0);
        add(s1, vk1);
        add(s2, vc2);
        add(s3, vk3);
        let d = _mm256_sub_pd(snew, _mm256_loadu_pd(col(s_ref_n)));
        let dd = _mm256_mul_pd(d, d);
        // [d²_i, d²_i, d²_{i+1}, d²_{i+1}] with d² = dx² + dy².
        let d2 = _mm256_hadd_pd(dd, dd);
        fin = _mm256_and_pd(fin, _mm256_cmp_pd::<_CMP_LT_OQ>(d2, inf));
        vmax = _mm256_max_pd(d2, vmax);
    }
    let (mut mx, mut ok) = ([0.0f64; 4], [0.0f64; 4]);
    _mm256_storeu_pd(mx.as_mut_ptr(), vmax);
    _mm256_storeu_pd(ok.as_mut_ptr(), fin);
    let finite = ok.iter().all(|x| x.to_bits() != 0);
    let (max_d2, finite) =
        correct_translations(p, r.start + 2 * pairs..r.end, finv, net, dt, s_ref, mx[0].max(mx[2]), finite);
    let spins = correct_rotations(p, r, net, dt);
    (max_d2, finite && spins)
}

/// The AVX2 range kernels (two discs per register).
#[cfg(target_arch = "x86_64")]
struct Avx2;

#[cfg(target_arch = "x86_64")]
range_kernels!(Avx2 => correct_range_avx2, predict_range_avx2);

/// [`correct_predict_body`] with the AVX2 corrector and predictor.
#[cfg(target_arch = "x86_64")]
#[inline(always)]
unsafe fn correct_predict_avx2(p: &mut Particles, h: &Handover, kin: &mut [Kin]) -> (f64, f64) {
    fused::<Avx2>(p, h, kin)
}

/// Spectral radius of the Gear amplification matrix for `ẍ = −ω²x − 2ζωẋ` at `h = ω·dt`,
/// forces taken at the predicted state as in [`predict`]/[`correct`].
pub fn amplification_radius(h: f64, zeta: f64) -> f64 {
    // Scaled variables r_k = hᵏ/k! x⁽ᵏ⁾ (ω = 1); Δ = A·r_p with a(r_p) scaled by h²/2.
    let p = [[1.0, 1.0, 1.0, 1.0], [0.0, 1.0, 2.0, 3.0], [0.0, 0.0, 1.0, 3.0], [0.0, 0.0, 0.0, 1.0]];
    let c = [C0, C1, C2, C3];
    let a = [-h * h * 0.5, -zeta * h, -1.0, 0.0];
    let mut m = [[0.0; 4]; 4];
    for i in 0..4 {
        for j in 0..4 {
            let mut v = 0.0;
            for k in 0..4 {
                let e = if i == k { 1.0 } else { 0.0 } + c[i] * a[k];
                v += e * p[k][j];
            }
            m[i][j] = v;
        }
    }
    nalgebra::Matrix4::from_fn(|i, j| m[i][j]).complex_eigenvalues().iter().map(|z| z.norm()).fold(0.0, f64::max)
}

/// Largest `h = ω·dt` for which the Gear scheme is stable on a damped oscillator of ratio ζ
/// (bisection on [`amplification_radius`] ≤ 1). ζ = 0 gives √2.
pub fn stability_limit(zeta: f64) -> f64 {
    let stable = |h: f64| amplification_radius(h, zeta) <= 1.0 + 1e-9;
    // The stable set is [0, h*]: scan up for the first unstable h, then bisect.
    let mut lo = 0.0;
    let mut hi = 0.01;
    while stable(hi) && hi < 4.0 {
        lo = hi;
        hi += 0.01;
    }
    for _ in 0..50 {
        let mid = 0.5 * (lo + hi);
        if stable(mid) {
            lo = mid
        } else {
            hi = mid
        }
    }
    lo
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    /// Random Gear columns for `n` discs (some entries exactly ±0).
    fn discs(n: usize, seed: u64) -> (Particles, NetForces, Vec<Vec2>) {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let x = |rng: &mut rand_chacha::ChaCha8Rng| match rng.gen_range(0..10) {
            0 => 0.0,
            1 => -0.0,
            _ => rng.gen_range(-2.0..2.0),
        };
        let v2 = |rng: &mut rand_chacha::ChaCha8Rng| Vec2::new(x(rng), x(rng));
        let radius = (0..n).map(|_| rng.gen_range(0.5..1.25)).collect();
        let mut p = Particles::new(radius, (0..n).map(|_| v2(&mut rng)).collect(), 1.3);
        for c in [&mut p.s1, &mut p.s2, &mut p.s3] {
            *c = (0..n).map(|_| v2(&mut rng)).collect();
        }
        for c in [&mut p.th, &mut p.th1, &mut p.th2, &mut p.th3] {
            *c = (0..n).map(|_| x(&mut rng)).collect();
        }
        let net =
            NetForces { force: (0..n).map(|_| v2(&mut rng)).collect(), torque: (0..n).map(|_| x(&mut rng)).collect() };
        let s_ref = (0..n).map(|_| v2(&mut rng)).collect();
        (p, net, s_ref)
    }

    fn same_bits(a: &Particles, b: &Particles) -> bool {
        let v = |x: &[Vec2]| x.iter().flat_map(|v| [v.x.to_bits(), v.y.to_bits()]).collect::<Vec<_>>();
        let f = |x: &[f64]| x.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
        [(&a.s, &b.s), (&a.s1, &b.s1), (&a.s2, &b.s2), (&a.s3, &b.s3)].iter().all(|(x, y)| v(x) == v(y))
            && [(&a.th, &b.th), (&a.th1, &b.th1), (&a.th2, &b.th2), (&a.th3, &b.th3)].iter().all(|(x, y)| f(x) == f(y))
    }

    /// The dispatched kernels (AVX2 at v3/v4) give the bits of the scalar bodies, for odd and
    /// even disc counts.
    #[test]
    fn predictor_and_corrector_give_the_scalar_bits_at_every_level() {
        let frame = Mat2::new(1.7, 0.3, -0.2, 1.4);
        let frame_dot = Mat2::new(0.01, -0.03, 0.002, -0.01);
        for (n, seed) in [(1, 1), (2, 2), (37, 3), (64, 4)] {
            let (p0, net, s_ref) = discs(n, seed);
            let (mut a, mut b) = (p0.clone(), p0.clone());
            let (mut ka, mut kb) = (vec![Kin::default(); n], vec![Kin::default(); n]);
            let ra = predict_body(&mut a, 1e-3, &frame, &frame_dot, &mut ka);
            let rb = predict(&mut b, 1e-3, &frame, &frame_dot, &mut kb);
            assert!(same_bits(&a, &b) && ra.to_bits() == rb.to_bits(), "predict, n = {n}");
            let kbits = |k: &[Kin]| {
                k.iter().flat_map(|k| [k.x, k.y, k.vx, k.vy, k.r, k.wr].map(f64::to_bits)).collect::<Vec<_>>()
            };
            assert_eq!(kbits(&ka), kbits(&kb), "predict kinematics, n = {n}");
            let finv = frame.try_inverse().unwrap();
            let ca = correct_body(&mut a, &finv, &net, 1e-3, &s_ref);
            let cb = correct(&mut b, &finv, &net, 1e-3, &s_ref);
            assert!(same_bits(&a, &b) && ca.to_bits() == cb.to_bits() && ca > 0.0, "correct, n = {n}: {ca} {cb}");
            // A non-finite force gives NaN from both.
            let mut bad = net.clone();
            bad.force[n - 1].y = f64::INFINITY;
            let (mut a2, mut b2) = (p0.clone(), p0);
            assert!(
                correct_body(&mut a2, &finv, &bad, 1e-3, &s_ref).is_nan()
                    && correct(&mut b2, &finv, &bad, 1e-3, &s_ref).is_nan()
            );
            assert!(same_bits(&a2, &b2), "correct with a non-finite force, n = {n}");
        }
    }
    /// One pass of the corrector and the next predictor, block by block, gives the bits of the
    /// two passes, at every level, across block boundaries and with a non-finite force.
    #[test]
    fn the_fused_corrector_and_predictor_give_the_bits_of_the_two_passes() {
        let frame = Mat2::new(1.7, 0.3, -0.2, 1.4);
        let finv = frame.try_inverse().unwrap();
        let (next, next_dot) = (Mat2::new(1.70001, 0.3002, -0.2, 1.39999), Mat2::new(0.01, -0.03, 0.002, -0.01));
        for (n, seed) in [(1, 5), (3, 6), (FUSED_BLOCK, 7), (2 * FUSED_BLOCK + 37, 8)] {
            let (p0, net, s_ref) = discs(n, seed);
            let mut bad = net.clone();
            bad.force[n / 2].x = f64::NAN;
            for net in [&net, &bad] {
                let mut two = p0.clone();
                let mut k2 = vec![Kin::default(); n];
                let d2 = correct_body(&mut two, &finv, net, 1e-3, &s_ref);
                let r2 = predict_body(&mut two, 1e-3, &next, &next_dot, &mut k2);
                let kbits = |k: &[Kin]| {
                    k.iter().flat_map(|k| [k.x, k.y, k.vx, k.vy, k.r, k.wr].map(f64::to_bits)).collect::<Vec<_>>()
                };
                type Fused = fn(&mut Particles, &Handover, &mut [Kin]) -> (f64, f64);
                let correct = Corrector { finv, net, dt: 1e-3, s_ref: &s_ref };
                let h = Handover { correct, predict: Predictor { dt: 1e-3, frame: next, frame_dot: next_dot } };
                for (name, f) in [("body", correct_predict_body as Fused), ("dispatched", correct_predict as Fused)] {
                    let mut one = p0.clone();
                    let mut k1 = vec![Kin::default(); n];
                    let (d1, r1) = f(&mut one, &h, &mut k1);
                    assert!(same_bits(&one, &two), "{name}, n = {n}");
                    assert_eq!(kbits(&k1), kbits(&k2), "{name} kinematics, n = {n}");
                    assert_eq!((d1.is_nan(), r1.to_bits()), (d2.is_nan(), r2.to_bits()), "{name}, n = {n}");
                    assert!(d1.is_nan() || d1.to_bits() == d2.to_bits(), "{name}, n = {n}: {d1} {d2}");
                }
            }
        }
    }
    #[test]
    fn undamped_limit_is_sqrt2() {
        assert!((stability_limit(0.0) - 2f64.sqrt()).abs() < 2e-3, "{}", stability_limit(0.0));
    }
    #[test]
    fn damping_shrinks_the_stable_step() {
        let a = stability_limit(0.1);
        let b = stability_limit(0.7);
        assert!(b < a && b > 0.3 && b < 0.4, "{a} {b}");
    }
}
