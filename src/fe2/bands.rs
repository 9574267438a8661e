//! Shear bands in the Gauss-point fields of an FE² run: the incremental deviatoric strain of each
//! step, how concentrated it is, and the straight bands it forms.
//!
//! - **Measure.** Between two converged steps with deformation gradients `F₀` and `F₁` at a
//!   point, the incremental strain is the symmetric part of the spatial increment
//!   `ΔL = (F₁ − F₀) F₀⁻¹`, `Δε = ½ (ΔL + ΔLᵀ)`, and its deviatoric magnitude is
//!   `γ = √(2 e:e)` with `e = Δε − ½ tr(Δε) I` (plane strain). A simple-shear increment
//!   `g t⊗n` (t ⊥ n) gives `γ = |g|`; a rotation gives 0.
//! - **Concentration.** `share_top20`: the fraction of the step's total `Σ wᵢ γᵢ` carried by
//!   the 20 % of the area (weights `wᵢ`) where `γ` is largest; a uniform field gives 0.2.
//! - **Bands.** A straight band is a Gaussian ridge of the strain increment across its centre
//!   line, `γ(d) ∝ exp(−4 ln 2 (d/W)²)` in the signed distance `d = (x − c)·n`, whose FWHM is
//!   the width `W`. Candidates come from the maximum over directions of the Radon transform of
//!   the excess `γ − median γ`; each is fitted to the points near its line by
//!   Levenberg–Marquardt over (direction, offset, W, A, b) as `γ² = b + A exp(−8 ln 2 (d/W)²)`:
//!   noise, and strain that is not the band's, add to γ in quadrature, so that fitting γ
//!   itself would narrow the band by the noise. Each is then masked and the next one sought,
//!   and every band is refitted with the others' points left out, so that an X pair's crossing
//!   does not widen either.

use crate::math::Mat2;

/// The deviatoric magnitude `γ = √(2 e:e)` of the incremental strain between `f0` and `f1`
/// (see the module doc); NaN where `f0` is singular.
pub fn deviatoric_increment(f0: &Mat2, f1: &Mat2) -> f64 {
    let Some(inv) = f0.try_inverse() else { return f64::NAN };
    let dl = (f1 - f0) * inv;
    let eps = (dl + dl.transpose()) * 0.5;
    let half_tr = 0.5 * (eps[(0, 0)] + eps[(1, 1)]);
    let (e11, e22, e12) = (eps[(0, 0)] - half_tr, eps[(1, 1)] - half_tr, eps[(0, 1)]);
    (2.0 * (e11 * e11 + e22 * e22 + 2.0 * e12 * e12)).sqrt()
}

/// The fraction of `Σ wᵢ γᵢ` carried by the fraction `top` of the total weight where `γ` is
/// largest (the last point counted in part); `top` for a field without strain.
pub fn share_top(gamma: &[f64], w: &[f64], top: f64) -> f64 {
    let total: f64 = gamma.iter().zip(w).map(|(g, w)| g * w).sum();
    let area: f64 = w.iter().sum();
    if !(total > 0.0) || !(area > 0.0) {
        return top;
    }
    let mut order: Vec<usize> = (0..gamma.len()).collect();
    order.sort_by(|&a, &b| gamma[b].total_cmp(&gamma[a]).then(a.cmp(&b)));
    let (mut left, mut carried) = (top * area, 0.0);
    for i in order {
        let take = w[i].min(left);
        carried += take * gamma[i];
        left -= take;
        if left <= 0.0 {
            break;
        }
    }
    carried / total
}

/// Whether a band goes up to the right (`Rising`) or down (`Falling`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Orientation {
    Rising,
    Falling,
}

/// A straight band: `angle_deg` ∈ (0, 90] between its centre line and the x axis, its
/// orientation, a point `center` on its centre line, its FWHM `width`, and `share`, the fraction
/// of the step's `Σ wγ` carried within half a width of its line.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Band {
    pub angle_deg: f64,
    pub orientation: Orientation,
    pub center: [f64; 2],
    pub width: f64,
    pub share: f64,
}

impl Band {
    /// The distance of `x` from the band's centre line.
    pub fn distance(&self, x: &[f64; 2]) -> f64 {
        let a = self.angle_deg.to_radians();
        let t = [a.cos(), if self.orientation == Orientation::Rising { a.sin() } else { -a.sin() }];
        ((x[0] - self.center[0]) * -t[1] + (x[1] - self.center[1]) * t[0]).abs()
    }
}

/// A fitted ridge: direction `theta` of its line (radians, [0, π)), offset `d0` of the line along
/// the normal `n = (−sin θ, cos θ)`, FWHM `w` of the strain, and amplitude `a` and base `b` of
/// its square.
#[derive(Clone, Copy, Debug)]
struct Ridge {
    theta: f64,
    d0: f64,
    w: f64,
    a: f64,
    b: f64,
}

impl Ridge {
    fn normal(&self) -> [f64; 2] {
        [-self.theta.sin(), self.theta.cos()]
    }
    /// Signed distance of `x` to the centre line.
    fn distance(&self, x: &[f64; 2]) -> f64 {
        let n = self.normal();
        x[0] * n[0] + x[1] * n[1] - self.d0
    }
    /// The model of γ² at `x`.
    fn model(&self, x: &[f64; 2]) -> f64 {
        let d = self.distance(x) / self.w;
        self.b + self.a * (-8.0 * std::f64::consts::LN_2 * d * d).exp()
    }
    fn params(&self) -> [f64; 5] {
        [self.theta, self.d0, self.w.ln(), self.a, self.b]
    }
    fn from_params(p: &[f64; 5]) -> Ridge {
        Ridge { theta: p[0], d0: p[1], w: p[2].exp(), a: p[3], b: p[4] }
    }
}

/// The median of `v` (NaN-free), 0 for none.
fn median(v: &[f64]) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    let m = s.len() / 2;
    if s.len() % 2 == 1 {
        s[m]
    } else {
        0.5 * (s[m - 1] + s[m])
    }
}

/// The cloud the bands are sought in: points, weights, and the typical spacing `h = √(area/n)`
/// of their bounding box.
struct Cloud<'a> {
    x: &'a [[f64; 2]],
    w: &'a [f64],
    gamma: &'a [f64],
    /// γ², what the ridges are fitted to.
    q: Vec<f64>,
    h: f64,
    /// The diagonal and the smaller side of the cloud's bounding box.
    size: f64,
    side: f64,
}

impl<'a> Cloud<'a> {
    fn new(x: &'a [[f64; 2]], w: &'a [f64], gamma: &'a [f64]) -> Self {
        let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
        for p in x {
            for c in 0..2 {
                lo[c] = lo[c].min(p[c]);
                hi[c] = hi[c].max(p[c]);
            }
        }
        let (lx, ly) = ((hi[0] - lo[0]).max(0.0), (hi[1] - lo[1]).max(0.0));
        let h = (lx * ly / x.len().max(1) as f64).sqrt().max(1e-12 * lx.max(ly).max(1.0));
        Cloud { x, w, gamma, q: gamma.iter().map(|g| g * g).collect(), h, size: lx.hypot(ly), side: lx.min(ly) }
    }

    /// The strongest line of the excess `e` (Radon transform over 1° directions and bins of
    /// width h, smoothed): its direction, offset, the peak value and the FWHM of its profile.
    fn radon_peak(&self, e: &[f64]) -> Option<(f64, f64, f64, f64)> {
        let bw = self.h;
        let nb = (2.0 * self.size / bw).ceil() as usize + 3;
        let mut best: Option<(f64, f64, f64, f64)> = None;
        let mut hist = vec![0.0; nb];
        let mut smooth = vec![0.0; nb];
        for k in 0..180 {
            let theta = (k as f64).to_radians();
            let n = [-theta.sin(), theta.cos()];
            hist.iter_mut().for_each(|v| *v = 0.0);
            for (p, &ei) in self.x.iter().zip(e) {
                if ei > 0.0 {
                    let d = p[0] * n[0] + p[1] * n[1];
                    let b = ((d + self.size) / bw + 1.0) as usize;
                    hist[b.min(nb - 1)] += ei;
                }
            }
            for (i, s) in smooth.iter_mut().enumerate() {
                let at = |j: isize| hist.get((i as isize + j) as usize).copied().unwrap_or(0.0);
                *s = 0.25 * at(-1) + 0.5 * at(0) + 0.25 * at(1);
            }
            let (ib, &peak) = smooth.iter().enumerate().max_by(|a, b| a.1.total_cmp(b.1)).unwrap_or((0, &0.0));
            if peak > best.map_or(0.0, |b| b.2) {
                let above = |j: usize| smooth[j] >= 0.5 * peak;
                let (mut l, mut r) = (ib, ib);
                while l > 0 && above(l - 1) {
                    l -= 1;
                }
                while r + 1 < nb && above(r + 1) {
                    r += 1;
                }
                let d0 = (ib as f64 - 0.5) * bw - self.size;
                best = Some((theta, d0, peak, ((r - l + 1) as f64 * bw).max(2.0 * self.h)));
            }
        }
        best
    }

    /// Levenberg–Marquardt fit of a ridge to the points `set` (weights w), from `r`.
    fn fit(&self, mut r: Ridge, set: &[usize]) -> Option<Ridge> {
        let residuals =
            |r: &Ridge| -> f64 { set.iter().map(|&i| self.w[i] * (r.model(&self.x[i]) - self.q[i]).powi(2)).sum() };
        let mut cost = residuals(&r);
        let mut lambda = 1e-3;
        for _ in 0..100 {
            let p = r.params();
            let mut jtj = nalgebra::SMatrix::<f64, 5, 5>::zeros();
            let mut jtr = nalgebra::SVector::<f64, 5>::zeros();
            let scale = r.a.abs().max(r.b.abs()).max(1e-300);
            let steps = [1e-6, 1e-6 * self.size, 1e-6, 1e-6 * scale, 1e-6 * scale];
            for &i in set {
                let m0 = r.model(&self.x[i]);
                let mut g = nalgebra::SVector::<f64, 5>::zeros();
                for k in 0..5 {
                    let mut q = p;
                    q[k] += steps[k];
                    g[k] = (Ridge::from_params(&q).model(&self.x[i]) - m0) / steps[k];
                }
                jtj += self.w[i] * g * g.transpose();
                jtr += self.w[i] * g * (m0 - self.q[i]);
            }
            let mut improved = false;
            for _ in 0..12 {
                let mut a = jtj;
                for k in 0..5 {
                    a[(k, k)] += lambda * jtj[(k, k)].max(1e-300);
                }
                let Some(delta) = a.lu().solve(&(-jtr)) else { break };
                let mut q = p;
                for k in 0..5 {
                    q[k] += delta[k];
                }
                let trial = Ridge::from_params(&q);
                let c = residuals(&trial);
                if c.is_finite() && c < cost {
                    let small = (cost - c) <= 1e-12 * cost;
                    r = trial;
                    cost = c;
                    lambda = (lambda * 0.3).max(1e-12);
                    improved = !small;
                    break;
                }
                lambda *= 10.0;
            }
            if !improved {
                break;
            }
        }
        (r.w.is_finite() && r.a.is_finite() && r.a > 0.0).then_some(r)
    }

    /// The points within `reach` of the ridge's line, leaving out those within half a width of
    /// the `others`' lines.
    fn near(&self, r: &Ridge, reach: f64, others: &[Ridge]) -> Vec<usize> {
        (0..self.x.len())
            .filter(|&i| r.distance(&self.x[i]).abs() <= reach)
            .filter(|&i| others.iter().all(|o| o.distance(&self.x[i]).abs() > 0.5 * o.w))
            .collect()
    }

    /// A candidate from the Radon peak, fitted and refitted on the points of its reach.
    fn ridge_from(&self, e: &[f64], others: &[Ridge]) -> Option<(Ridge, f64)> {
        let (theta, d0, peak, w0) = self.radon_peak(e)?;
        let b = median(&self.q);
        let mut r = Ridge { theta, d0, w: w0, a: 0.0, b };
        let set = self.near(&r, 0.5 * w0, others);
        r.a = (set.iter().map(|&i| self.q[i]).sum::<f64>() / set.len().max(1) as f64 - b).max(1e-300);
        for _ in 0..2 {
            let reach = (2.5 * r.w).max(4.0 * self.h);
            let set = self.near(&r, reach, others);
            if set.len() < 8 {
                return None;
            }
            r = self.fit(r, &set)?;
        }
        Some((r, peak))
    }

    /// The fraction of `Σ wγ` within half a width of the ridge's line.
    fn share(&self, r: &Ridge) -> f64 {
        let total: f64 = self.gamma.iter().zip(self.w).map(|(g, w)| g * w).sum();
        let inside: f64 = (0..self.x.len())
            .filter(|&i| r.distance(&self.x[i]).abs() <= 0.5 * r.w)
            .map(|i| self.w[i] * self.gamma[i])
            .sum();
        if total > 0.0 {
            inside / total
        } else {
            0.0
        }
    }

    /// How much more the points within half a width of the ridge's line strain, on average,
    /// than the others: the ratio of the mean γ (weighted) inside to the mean outside.
    fn contrast(&self, r: &Ridge) -> f64 {
        let (mut gi, mut wi, mut go, mut wo) = (0.0, 0.0, 0.0, 0.0);
        for i in 0..self.x.len() {
            if r.distance(&self.x[i]).abs() <= 0.5 * r.w {
                gi += self.w[i] * self.gamma[i];
                wi += self.w[i];
            } else {
                go += self.w[i] * self.gamma[i];
                wo += self.w[i];
            }
        }
        if wi > 0.0 && wo > 0.0 && go > 0.0 {
            (gi / wi) / (go / wo)
        } else {
            f64::INFINITY
        }
    }

    /// Whether a ridge is a band: narrower than half the smaller side and wider than half the
    /// points' spacing, carrying `MIN_SHARE` of the strain and straining `MIN_CONTRAST` times
    /// the rest.
    fn accepts(&self, r: &Ridge) -> bool {
        r.w < 0.5 * self.side && r.w > 0.5 * self.h && self.share(r) >= MIN_SHARE && self.contrast(r) >= MIN_CONTRAST
    }

    /// A point of the ridge's centre line: the projection of the strain-weighted centroid of the
    /// points within half a width of it.
    fn center(&self, r: &Ridge) -> [f64; 2] {
        let (mut s, mut c) = (0.0, [0.0; 2]);
        for i in (0..self.x.len()).filter(|&i| r.distance(&self.x[i]).abs() <= 0.5 * r.w) {
            let m = self.w[i] * self.gamma[i];
            s += m;
            c[0] += m * self.x[i][0];
            c[1] += m * self.x[i][1];
        }
        if s > 0.0 {
            c = [c[0] / s, c[1] / s];
        }
        let (n, d) = (r.normal(), r.distance(&c));
        [c[0] - d * n[0], c[1] - d * n[1]]
    }
}

/// Candidates after the first must reach this fraction of its Radon peak.
const SECOND_PEAK: f64 = 0.35;
/// A band must carry at least this fraction of the step's strain.
const MIN_SHARE: f64 = 0.05;
/// A band's points must strain at least this much more, on average, than the rest: random
/// lines through noise reach 1.1–1.2, the band of the localization example 1.6.
const MIN_CONTRAST: f64 = 1.4;
/// At most this many bands per step.
const MAX_BANDS: usize = 4;

/// The straight bands of the field `gamma` at points `x` with weights `w` (see the module
/// doc): the strongest first; a candidate after the first is kept when its Radon peak reaches
/// `SECOND_PEAK` (0.35) of the first's, its fit converges to a ridge narrower than half the
/// cloud's smaller side (a wider zone is a barrel, not a band), its points strain on average
/// `MIN_CONTRAST` (1.4) times as much as the rest,
/// and it carries at least `MIN_SHARE` (5 %) of the strain. `share` is the fraction of `Σ wγ` within
/// half a width of the band's line.
pub fn find_bands(x: &[[f64; 2]], w: &[f64], gamma: &[f64]) -> Vec<Band> {
    let cloud = Cloud::new(x, w, gamma);
    let bg = median(gamma);
    let mut e: Vec<f64> = gamma.iter().zip(w).map(|(g, w)| (g - bg).max(0.0) * w).collect();
    let mut ridges: Vec<Ridge> = Vec::new();
    let mut first_peak = 0.0;
    while ridges.len() < MAX_BANDS {
        let Some((r, peak)) = cloud.ridge_from(&e, &ridges) else { break };
        if ridges.is_empty() {
            first_peak = peak;
        } else if peak < SECOND_PEAK * first_peak {
            break;
        }
        if !cloud.accepts(&r) {
            break;
        }
        // Mask the band before seeking the next.
        for i in 0..x.len() {
            if r.distance(&x[i]).abs() <= r.w {
                e[i] = 0.0;
            }
        }
        ridges.push(r);
    }
    // Each band refitted without the others' points.
    let fitted: Vec<Ridge> = (0..ridges.len())
        .map(|k| {
            let others: Vec<Ridge> = ridges.iter().enumerate().filter(|(j, _)| *j != k).map(|(_, r)| *r).collect();
            let set = cloud.near(&ridges[k], (2.5 * ridges[k].w).max(4.0 * cloud.h), &others);
            cloud.fit(ridges[k], &set).unwrap_or(ridges[k])
        })
        .collect();
    // A refit that no longer passes (narrowed onto a few points, say) is dropped.
    fitted.iter().filter(|r| cloud.accepts(r)).map(|r| band_of(&cloud, r)).collect()
}

/// One step's field measured: its `share_top20` (the top fifth of the weight), whether that
/// exceeds `threshold`, and, on a localized step only, its bands ([`find_bands`]).
pub fn measure_step(x: &[[f64; 2]], w: &[f64], gamma: &[f64], threshold: f64) -> (f64, bool, Vec<Band>) {
    let share = share_top(gamma, w, 0.2);
    let localized = share > threshold;
    (share, localized, if localized { find_bands(x, w, gamma) } else { Vec::new() })
}

/// A ridge as a [`Band`]: its direction folded to an acute angle and an orientation.
fn band_of(cloud: &Cloud, r: &Ridge) -> Band {
    let deg = r.theta.to_degrees().rem_euclid(180.0);
    let (angle_deg, orientation) =
        if deg <= 90.0 { (deg, Orientation::Rising) } else { (180.0 - deg, Orientation::Falling) };
    Band { angle_deg, orientation, center: cloud.center(r), width: r.w, share: cloud.share(r) }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn simple_shear_gives_its_shear_and_a_rotation_nothing() {
        let f0 = Mat2::new(1.1, 0.2, -0.1, 0.9);
        let (t, n) = (nalgebra::Vector2::new(0.6, 0.8), nalgebra::Vector2::new(-0.8, 0.6));
        let g = 0.01;
        let f1 = (Mat2::identity() + g * t * n.transpose()) * f0;
        assert!((deviatoric_increment(&f0, &f1) - g).abs() < 1e-14);
        let (c, s) = (0.3f64.cos(), 0.3f64.sin());
        let rot = Mat2::new(c, -s, s, c);
        // sym(R − I) = (cos φ − 1) I: isotropic, no deviator.
        assert!(deviatoric_increment(&f0, &(rot * f0)) < 1e-14);
        // An isotropic stretch has no deviator.
        assert!(deviatoric_increment(&f0, &(f0 * 1.01)) < 1e-15);
    }

    #[test]
    fn a_uniform_field_shares_its_area_fraction() {
        let g = vec![0.3; 10];
        let w = vec![1.0; 10];
        assert!((share_top(&g, &w, 0.2) - 0.2).abs() < 1e-15);
        let mut g = vec![0.0; 10];
        g[3] = 1.0;
        assert!((share_top(&g, &w, 0.2) - 1.0).abs() < 1e-15);
        assert_eq!(share_top(&[0.0; 4], &[1.0; 4], 0.2), 0.2);
    }
}
