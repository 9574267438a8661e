//! Per-cell maps of the Gauss-point fields: averages of P, σ, p and q/p, and the smallest
//! det Q of the cell with its sign (the localisation map).

use crate::math::{deviator, flat, pressure, Mat2};

/// Cauchy stress `σ = P Fᵀ / J` from F and P.
pub fn cauchy(f: &Mat2, p: &Mat2) -> Mat2 {
    p * f.transpose() / f.determinant()
}

/// `p = −(σxx+σyy)/2` and `q = (σxx−σyy)/2` of a Cauchy stress.
pub fn p_q(sigma: &Mat2) -> (f64, f64) {
    // + 0.0: an unloaded point reports p = 0, not −0.
    (pressure(sigma) + 0.0, deviator(sigma) + 0.0)
}

/// Cell fields: the mean over the cell's Gauss points of P, σ, p and q/p (of the mean σ), and
/// the smallest det Q with its sign ([`detq_class`] of the smallest: +1 elliptic, −1 lost
/// somewhere in the cell, 0 singular within round-off, NaN before any tangent). P and σ are flat, row-major `[11, 12, 21, 22]`, as the VTU writes them.
#[derive(Clone, Debug, Default)]
pub struct CellMaps {
    pub piola: Vec<[f64; 4]>,
    pub sigma: Vec<[f64; 4]>,
    pub p: Vec<f64>,
    pub q_over_p: Vec<f64>,
    pub detq_min: Vec<f64>,
    pub detq_sign: Vec<f64>,
}

/// det Q counts as lost only below `−DETQ_ROUNDOFF ×` the median |det Q| of the step's points:
/// a tangent that vanishes in some direction gives det Q = 0 up to round-off (−1e-23 against a
/// median of 1e3 has been seen), whose sign is noise, not a loss of ellipticity.
pub const DETQ_ROUNDOFF: f64 = 1e-6;

/// The round-off band of a step's det Q: `DETQ_ROUNDOFF ×` the median finite |det Q| of its
/// points `(min det Q, θ*)` (0 when none is finite).
pub fn detq_floor(dq: &[(f64, f64)]) -> f64 {
    let mut mags: Vec<f64> = dq.iter().map(|d| d.0.abs()).filter(|m| m.is_finite()).collect();
    if mags.is_empty() {
        return 0.0;
    }
    let mid = mags.len() / 2;
    let (_, median, _) = mags.select_nth_unstable_by(mid, f64::total_cmp);
    DETQ_ROUNDOFF * *median
}

/// The sign of a det Q against the round-off band `floor` ([`detq_floor`]): +1 elliptic
/// (`d > floor`), −1 lost (`d < −floor`, or `d ≤ 0` when the band is 0: every point singular),
/// 0 singular within round-off, NaN without a tangent.
pub fn detq_class(d: f64, floor: f64) -> f64 {
    if d.is_nan() {
        f64::NAN
    } else if d < -floor || (floor == 0.0 && d <= 0.0) {
        -1.0
    } else if d > floor {
        1.0
    } else {
        0.0
    }
}

/// The maps of cells of `per_cell` consecutive Gauss points each.
pub fn cell_maps(per_cell: usize, f: &[Mat2], p: &[Mat2], detq: &[(f64, f64)]) -> CellMaps {
    let n = f.len() / per_cell.max(1);
    let mut m = CellMaps::default();
    let floor = detq_floor(detq);
    for e in 0..n {
        let r = e * per_cell..(e + 1) * per_cell;
        let mean = |v: &[Mat2]| {
            let mut a = [0.0; 4];
            for x in v {
                for (c, x) in flat(x).iter().enumerate() {
                    a[c] += x / per_cell as f64;
                }
            }
            a
        };
        let sig: Vec<Mat2> = r.clone().map(|g| cauchy(&f[g], &p[g])).collect();
        let s = mean(&sig);
        let (pp, q) = p_q(&crate::math::unflat(&s));
        let dq = detq[r].iter().map(|d| d.0).fold(f64::NAN, |a: f64, b| if a.is_nan() || b < a { b } else { a });
        m.piola.push(mean(&p[e * per_cell..(e + 1) * per_cell]));
        m.sigma.push(s);
        m.p.push(pp);
        m.q_over_p.push(if pp != 0.0 { q / pp } else { f64::NAN });
        m.detq_min.push(dq);
        m.detq_sign.push(detq_class(dq, floor));
    }
    m
}
