//! `femxdem bands` on synthetic Gauss-point fields with known bands: single bands from 30° to
//! 75° in both orientations, X pairs, on a structured 16 × 32 Q4 cloud (2 × 2 Gauss points) and
//! on an unstructured one, with noise of 5 and 10 % of the band's amplitude on every component
//! of ΔF. Step 1 is uniform (no band), step 2 has the bands: the angle within 1°, the width
//! within 15 %, the centre line within 0.05, and onset at step 2, exactly; a band reflected at a
//! side gives one band per segment, and noise alone none.

mod common;
use common::*;
use femxdem::app::bands::{measure, THRESHOLD};
use rand::{Rng, SeedableRng};
use std::f64::consts::LN_2;
use std::path::Path;

#[derive(Clone, Copy, Debug)]
struct Truth {
    angle: f64,
    rising: bool,
    center: [f64; 2],
    width: f64,
}

impl Truth {
    fn tangent(&self) -> [f64; 2] {
        let a = self.angle.to_radians();
        [a.cos(), if self.rising { a.sin() } else { -a.sin() }]
    }
    fn normal(&self) -> [f64; 2] {
        let t = self.tangent();
        [-t[1], t[0]]
    }
}

fn structured() -> Vec<[f64; 2]> {
    let (nx, ny, hx, hy) = (16, 32, 1.0 / 16.0, 2.0 / 32.0);
    let g = 1.0 / 3f64.sqrt();
    let mut x = Vec::new();
    for j in 0..ny {
        for i in 0..nx {
            let (cx, cy) = ((i as f64 + 0.5) * hx, (j as f64 + 0.5) * hy);
            for sy in [-g, g] {
                for sx in [-g, g] {
                    x.push([cx + sx * hx / 2.0, cy + sy * hy / 2.0]);
                }
            }
        }
    }
    x
}

fn unstructured(seed: u64) -> Vec<[f64; 2]> {
    let mut r = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    (0..2048).map(|_| [r.gen_range(0.0..1.0), r.gen_range(0.0..2.0)]).collect()
}

/// gauss.csv with F = I at step 0, a uniform compression at step 1, and at step 2 simple-shear
/// increments `g(d) t⊗n` of amplitude 0.02 and Gaussian profile (FWHM `width`) across each band,
/// a uniform increment, and noise of `noise` × 0.02 on every component.
fn write_field(dir: &Path, x: &[[f64; 2]], bands: &[Truth], noise: f64, seed: u64) {
    let mut r = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let gamma = 0.02;
    let mut s = String::from("step,point,x,y,F11,F12,F21,F22,P11,P12,P21,P22,p,q,detq_min,theta_crit\n");
    let mut row = |k: usize, i: usize, f: [f64; 4]| {
        s += &format!("{k},{i},{},{},{},{},{},{},-1,0,0,-1,1,0,NaN,NaN\n", x[i][0], x[i][1], f[0], f[1], f[2], f[3]);
    };
    for i in 0..x.len() {
        row(0, i, [1.0, 0.0, 0.0, 1.0]);
    }
    let f1 = [1.001, 0.0, 0.0, 0.998];
    for i in 0..x.len() {
        row(1, i, f1);
    }
    for (i, xi) in x.iter().enumerate() {
        let mut f = [f1[0] + 0.0002, 0.0, 0.0, f1[3] - 0.0004];
        for b in bands {
            let (t, n) = (b.tangent(), b.normal());
            let d = (xi[0] - b.center[0]) * n[0] + (xi[1] - b.center[1]) * n[1];
            let g = gamma * (-4.0 * LN_2 * d * d / (b.width * b.width)).exp();
            f[0] += g * t[0] * n[0];
            f[1] += g * t[0] * n[1];
            f[2] += g * t[1] * n[0];
            f[3] += g * t[1] * n[1];
        }
        for c in f.iter_mut() {
            // Box–Muller: a standard normal.
            let (u1, u2): (f64, f64) = (r.gen_range(1e-300..1.0), r.gen_range(0.0..1.0));
            *c += noise * gamma * (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos();
        }
        row(2, i, f);
    }
    std::fs::write(dir.join("gauss.csv"), s).unwrap();
}

/// Runs the measurement on a field and checks every band against its truth.
fn check(name: &str, x: &[[f64; 2]], truth: &[Truth], noise: f64, seed: u64) {
    let dir = tmp_dir("bands", name);
    write_field(&dir, x, truth, noise, seed);
    let b = measure(&dir, THRESHOLD).unwrap();
    assert_eq!(b.onset_step, Some(2), "{name}: onset");
    assert_eq!(b.onset_load, None, "{name}: no reaction.csv, no load");
    let (s1, s2) = (&b.steps[0], &b.steps[1]);
    assert!(!s1.localized && s1.bands.is_empty() && (s1.share_top20 - 0.2).abs() < 1e-9, "{name}: step 1 is uniform");
    assert!(s2.localized, "{name}: step 2 share {}", s2.share_top20);
    assert_eq!(s2.bands.len(), truth.len(), "{name}: bands {:?}", s2.bands);
    for t in truth {
        let want = if t.rising { "rising" } else { "falling" };
        let f = s2
            .bands
            .iter()
            .filter(|f| format!("{:?}", f.orientation).to_lowercase() == want)
            .min_by(|a, b| (a.angle_deg - t.angle).abs().total_cmp(&(b.angle_deg - t.angle).abs()))
            .unwrap_or_else(|| panic!("{name}: no {want} band in {:?}", s2.bands));
        assert!((f.angle_deg - t.angle).abs() <= 1.0, "{name}: angle {} for {}", f.angle_deg, t.angle);
        assert!((f.width - t.width).abs() <= 0.15 * t.width, "{name}: width {} for {}", f.width, t.width);
        let n = t.normal();
        let off = ((f.center[0] - t.center[0]) * n[0] + (f.center[1] - t.center[1]) * n[1]).abs();
        assert!(off <= 0.05, "{name}: centre {:?} is {off} off the line", f.center);
        assert!(f.share > 0.1 && f.share < 1.0, "{name}: share {}", f.share);
    }
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn single_bands_from_30_to_75_degrees_in_both_orientations() {
    let (grid, cloud) = (structured(), unstructured(11));
    for (k, angle) in [30.0, 38.0, 45.0, 52.0, 60.0, 67.0, 75.0].into_iter().enumerate() {
        for rising in [true, false] {
            for (mesh, x) in [("grid", &grid), ("cloud", &cloud)] {
                let noise = if k % 2 == 0 { 0.05 } else { 0.10 };
                let t =
                    Truth { angle, rising, center: [0.5, 1.0 + 0.05 * k as f64 - 0.15], width: 0.12 + 0.01 * k as f64 };
                check(&format!("{mesh}-{angle}-{rising}"), x, &[t], noise, 100 + k as u64);
            }
        }
    }
}

#[test]
fn an_x_pair_gives_two_bands() {
    for (k, angle) in [50.0, 57.0, 63.0].into_iter().enumerate() {
        for (mesh, x) in [("grid", structured()), ("cloud", unstructured(21 + k as u64))] {
            let t = |rising| Truth { angle, rising, center: [0.5, 1.0], width: 0.14 };
            check(&format!("x-{mesh}-{angle}"), &x, &[t(true), t(false)], 0.05 + 0.025 * k as f64, 200 + k as u64);
        }
    }
}

/// A band reflected at the right side: a rising segment from the bottom to (1, 1) and a falling
/// one from there to the top, one band each.
#[test]
fn a_band_reflected_at_a_side_gives_one_band_per_segment() {
    for (k, angle) in [50.0, 58.0].into_iter().enumerate() {
        let t = |rising| Truth { angle, rising, center: [1.0, 1.0], width: 0.13 };
        check(&format!("reflected-{angle}"), &structured(), &[t(true), t(false)], 0.05, 300 + k as u64);
    }
}

#[test]
fn a_uniform_field_with_noise_is_not_localized_and_noise_alone_makes_no_band() {
    let dir = tmp_dir("bands", "uniform");
    // 10 % noise on a uniform increment (0.02 in simple shear along x).
    let flat = Truth { angle: 0.0, rising: true, center: [0.5, 1.0], width: 1e9 };
    write_field(&dir, &structured(), &[flat], 0.1, 7);
    let b = measure(&dir, THRESHOLD).unwrap();
    assert_eq!(b.onset_step, None);
    assert!(b.steps.iter().all(|s| !s.localized && s.bands.is_empty()), "{:?}", b.steps[1].share_top20);
    // Noise alone (25 times the uniform increment): its strain is concentrated by chance, in no band.
    for (mesh, x) in [("grid", structured()), ("cloud", unstructured(5))] {
        write_field(&dir, &x, &[], 0.5, 8);
        let b = measure(&dir, THRESHOLD).unwrap();
        assert!(b.steps[1].bands.is_empty(), "{mesh}: {:?}", b.steps[1].bands);
    }
}

#[test]
fn the_cli_writes_bands_json_with_the_loads_and_refuses_bad_input() {
    let dir = tmp_dir("bands", "cli");
    let t = Truth { angle: 55.0, rising: true, center: [0.5, 1.0], width: 0.15 };
    write_field(&dir, &structured(), &[t], 0.05, 3);
    std::fs::write(
        dir.join("reaction.csv"),
        "step,load,tag,reaction_x,reaction_y,newton_iters,wall_s\n0,0,top,0,0,0,0\n1,0.5,top,0,-1,3,0\n2,1,top,0,-2,3,0\n",
    )
    .unwrap();
    let o = bin().args(["bands", dir.to_str().unwrap(), "--json"]).output().unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let printed: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let written: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("bands.json")).unwrap()).unwrap();
    assert_eq!(printed, written);
    assert_eq!(written["onset_step"], 2);
    assert_eq!(written["onset_load"], 1.0);
    assert_eq!(written["steps"][0]["load"], 0.5);
    assert_eq!(written["steps"][1]["bands"][0]["orientation"], "rising");
    // A threshold outside (0.2, 1), a folder without gauss.csv, a gauss.csv with a bad number.
    let o = bin().args(["bands", dir.to_str().unwrap(), "--threshold", "0.1"]).output().unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("--threshold"), "{}", stderr(&o));
    let empty = tmp_dir("bands", "empty");
    let o = bin().args(["bands", empty.to_str().unwrap()]).output().unwrap();
    assert_eq!(o.status.code(), Some(2), "a missing gauss.csv is an input error: {}", stderr(&o));
    std::fs::write(empty.join("gauss.csv"), "step,point,x,y,F11,F12,F21,F22\n0,0,0,0,1,0,0,1\n1,0,0,0,x,0,0,1\n")
        .unwrap();
    let o = bin().args(["bands", empty.to_str().unwrap()]).output().unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("F11"), "{}", stderr(&o));
}
