//! Unchanged results: strain-controlled paths from committed packings give the committed
//! `path.csv` byte for byte (tests/data/pin). The expected files were written by the code as it
//! stood before the core reshape; the only intended change is the α = 0 row of a loaded
//! packing, whose unbalanced-force ratios used to read the empty scratch of a force pass that had
//! not run (0.0) and now come from the state's own net forces.
//!
//! Each scene runs at every instruction-set level of the hot kernels this CPU has
//! (`FEMXDEM_ISA`, see `src/dem/isa.rs`): all give the same bytes.

use std::path::Path;
use std::process::Command;

const ROW0_CHANGED: &[&str] = &["unbalanced", "unbalanced_torque"];

fn check(scene: &str, expected: &str) {
    for isa in ["baseline", "v3", "v4"] {
        check_at(scene, expected, isa);
    }
}

fn check_at(scene: &str, expected: &str, isa: &str) {
    let data = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/pin");
    let out = std::env::temp_dir().join(format!("femxdem-pin-{}-{isa}-{scene}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    let o = Command::new(env!("CARGO_BIN_EXE_femxdem"))
        .env("FEMXDEM_ISA", isa)
        .arg("rev")
        .arg(data.join(scene))
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{scene} ({isa}): {}", String::from_utf8_lossy(&o.stderr));
    let got = std::fs::read_to_string(out.join("path.csv")).unwrap();
    let want = std::fs::read_to_string(data.join(expected)).unwrap();
    let (g, w): (Vec<&str>, Vec<&str>) = (got.lines().collect(), want.lines().collect());
    assert_eq!(g.len(), w.len(), "{scene} ({isa}): row count");
    assert_eq!(g[0], w[0], "{scene} ({isa}): header");
    let head: Vec<&str> = w[0].split(',').collect();
    for (k, (gl, wl)) in g.iter().zip(&w).enumerate().skip(1) {
        if k > 1 {
            assert_eq!(gl, wl, "{scene} ({isa}): row {} differs", k - 1);
            continue;
        }
        for ((name, a), b) in head.iter().zip(gl.split(',')).zip(wl.split(',')) {
            if !ROW0_CHANGED.contains(name) {
                assert_eq!(a, b, "{scene} ({isa}): row 0, column {name}");
            }
        }
    }
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn periodic_biaxial_path_with_perturbation_tangents_is_byte_identical() {
    check("periodic_scene.json", "periodic_expected.csv");
}

#[test]
fn wall_box_shear_path_with_contact_stiffness_tangents_is_byte_identical() {
    check("walls_scene.json", "walls_expected.csv");
}
