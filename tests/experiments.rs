//! The REV experiments: every path on both boundaries, the exactness of the oedometric path,
//! the drained servo, and ensembles (thread-count independence, std against N).

mod common;
use common::tmp_dir;

use femxdem::app::run::{run_scene, RunOptions};
use femxdem::dem::Boundary;
use femxdem::io::csv::read_columns;
use femxdem::io::scene::Scene;
use std::path::{Path, PathBuf};
use std::process::Command;

fn example(name: &str) -> Scene {
    Scene::read(&Path::new(env!("CARGO_MANIFEST_DIR")).join("examples").join(name)).unwrap()
}

/// Each shipped path, shortened (120 discs, α to 0.1), on a periodic cell and in a wall box.
#[test]
fn every_path_runs_on_both_boundaries() {
    let dir = tmp_dir("exp", "paths");
    for ex in [
        "biaxial_isochoric_400.json",
        "biaxial_constant_area_400.json",
        "biaxial_drained_400.json",
        "oedometric_400.json",
        "shear_400.json",
    ] {
        for boundary in [Boundary::Periodic, Boundary::Walls { mu: 0.0 }] {
            let mut sc = example(ex);
            sc.sample.n = 120;
            sc.loading.alpha_end = 0.1;
            sc.loading.output_every = 0.01;
            sc.loading.inertial_number = 2e-3;
            sc.boundary = boundary;
            sc.validate("test").unwrap();
            let out = dir.join(format!("{ex}-{boundary:?}"));
            run_scene(&sc, &out, RunOptions::default(), &femxdem::progress::Silent)
                .unwrap_or_else(|e| panic!("{ex} {boundary:?}: {e}"));
            let rows =
                read_columns(&out.join("path.csv"), &["alpha", "F11", "F12", "F22", "sxx", "syy", "wxx"]).unwrap();
            let last = rows.last().unwrap();
            assert_eq!(last[0], 0.1, "{ex} {boundary:?}");
            match ex {
                "oedometric_400.json" => {
                    // ε_xx = 0 exactly, in every row.
                    assert!(rows.iter().all(|r| r[1] == 1.0), "{ex} {boundary:?}: F11 moved");
                    assert_eq!(last[3], 1.0 - 0.1 * 0.02);
                }
                "biaxial_constant_area_400.json" => {
                    assert!(rows.iter().all(|r| (r[1] * r[3] - 1.0).abs() < 1e-15), "{ex}: area changed");
                }
                "biaxial_drained_400.json" => {
                    // σxx held by the servo once the start-up transient is over.
                    let worst = rows.iter().filter(|r| r[0] >= 0.02).map(|r| (r[4] + 1.0).abs()).fold(0.0, f64::max);
                    eprintln!("drained {boundary:?}: worst |sxx + sigma0| = {worst:.4}");
                    assert!(worst < 0.05, "{ex} {boundary:?}: {worst}");
                    assert!(last[5] < -1.2, "{ex} {boundary:?}: syy {}", last[5]);
                }
                "shear_400.json" => assert_eq!(last[2], 0.4 * 0.1),
                _ => {}
            }
            if matches!(boundary, Boundary::Walls { .. }) {
                assert!(last[6].is_finite(), "wall stress reported");
            } else {
                assert!(last[6].is_nan(), "no wall stress in a periodic cell");
            }
        }
    }
}

fn small_scene(dir: &Path) -> PathBuf {
    let mut v: serde_json::Value =
        serde_json::from_str(include_str!("../examples/biaxial_isochoric_400.json")).unwrap();
    v["loading"]["alpha_end"] = 0.3.into();
    v["loading"]["output_every"] = 0.05.into();
    v["loading"]["inertial_number"] = 2e-3.into();
    let f = dir.join("scene.json");
    std::fs::write(&f, serde_json::to_string_pretty(&v).unwrap()).unwrap();
    f
}

fn ensemble(scene: &Path, out: &Path, threads: &str, sizes: &str, samples: &str, boundary: &str) {
    let o = Command::new(env!("CARGO_BIN_EXE_femxdem"))
        .env("RAYON_NUM_THREADS", threads)
        .args(["ensemble"])
        .arg(scene)
        .args(["--sizes", sizes, "--samples", samples, "--boundary", boundary, "--out"])
        .arg(out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

#[test]
fn ensemble_is_bitwise_identical_on_1_and_2_threads() {
    let dir = tmp_dir("exp", "threads");
    let scene = small_scene(&dir);
    for b in ["periodic", "walls"] {
        ensemble(&scene, &dir.join(format!("t1{b}")), "1", "64,100", "2", b);
        ensemble(&scene, &dir.join(format!("t2{b}")), "2", "64,100", "2", b);
        let a = std::fs::read(dir.join(format!("t1{b}/ensemble.csv"))).unwrap();
        let c = std::fs::read(dir.join(format!("t2{b}/ensemble.csv"))).unwrap();
        assert_eq!(a, c, "{b}: ensemble.csv differs between 1 and 2 threads");
        let head = String::from_utf8_lossy(&a).lines().next().unwrap().to_string();
        assert_eq!(head, "n,boundary,alpha,qp_mean,qp_std,p_mean,p_std,samples");
        for n in [64, 100] {
            for k in 0..2 {
                assert!(dir.join(format!("t1{b}/N{n}/s{k}/path.csv")).is_file());
            }
        }
    }
}

/// Samples of 64 and 576 discs (6 each): the sample-to-sample std of q/p, averaged over the
/// outputs past the first, falls with N (roughly as 1/sqrt(N), i.e. about 3× here).
#[test]
fn std_of_q_over_p_decreases_with_n() {
    let dir = tmp_dir("exp", "std");
    let scene = small_scene(&dir);
    ensemble(&scene, &dir.join("e"), "2", "64,576", "6", "periodic");
    let rows = read_columns(&dir.join("e/ensemble.csv"), &["n", "alpha", "qp_std"]).unwrap();
    let mean_std = |n: f64| {
        let v: Vec<f64> = rows.iter().filter(|r| r[0] == n && r[1] > 0.0).map(|r| r[2]).collect();
        v.iter().sum::<f64>() / v.len() as f64
    };
    let (s64, s576) = (mean_std(64.0), mean_std(576.0));
    eprintln!("mean std of q/p: N=64 {s64:.4}, N=576 {s576:.4} (ratio {:.2})", s64 / s576);
    assert!(s576 < s64 / 1.5, "{s64} {s576}");
}
