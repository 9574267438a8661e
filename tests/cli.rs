//! The CLI contract: bad input exits 2 naming the field, path.csv columns and its last row,
//! reloadable final state, determinism, preparation targets.

mod common;
use common::{bin, tmp_dir};

use std::path::{Path, PathBuf};

/// Each file in examples/bad and the field its error must name.
const BAD: &[(&str, &str)] = &[
    ("condensed_tangent_field_ignored.json", "tangent.eps"),
    ("constant_area_not_diagonal.json", "loading.g0"),
    ("damping_too_high.json", "contact.damping_ratio"),
    ("dense_gas.json", "sample.initial_solid_fraction"),
    ("empty.json", "malformed JSON"),
    ("fast_loading.json", "loading.inertial_number"),
    ("fast_preparation.json", "preparation.inertial"),
    ("flood_output_every.json", "loading.output_every"),
    ("hang_tiny_dt_factor.json", "numerics.dt_factor"),
    ("hang_tiny_loading_inertial.json", "loading.inertial_number"),
    ("hang_tiny_preparation_inertial.json", "preparation.inertial"),
    ("huge_sigma0.json", "preparation.sigma0"),
    ("inverting_path.json", "loading.g0"),
    ("kt_over_kn_too_high.json", "contact.kt_over_kn"),
    ("main_step_beyond_increment.json", "tangent.df"),
    ("missing_packing.json", "packing"),
    ("misspelt_control.json", "loading.control[0][0]"),
    ("negative_density.json", "sample.density"),
    ("negative_friction.json", "contact.mu"),
    ("negative_kappa.json", "contact.kappa"),
    ("negative_mu_prep.json", "preparation.mu_prep"),
    ("negative_seed.json", "sample.seed"),
    ("negative_wall_friction.json", "boundary.walls.mu"),
    ("no_strain_rate.json", "loading.g0"),
    ("not_an_object.json", "must be a JSON object"),
    ("number_out_of_range.json", "contact.kappa"),
    ("output_beyond_end.json", "loading.output_every"),
    ("packing_all_at_one_point.json", "state.particles.s"),
    ("packing_huge_radius.json", "state.particles.radius[3]"),
    ("packing_wall_contact_beyond_discs.json", "state.nlist.walls[0]"),
    ("paired_main_unbalanced_negative.json", "tangent.main_unbalanced"),
    ("paired_steps_zero.json", "tangent.paired_steps"),
    ("radius_ratio_below_one.json", "sample.radius_ratio"),
    ("rows_beyond_steps.json", "loading.output_every"),
    ("servo_cap_below_one.json", "loading.servo_cap"),
    ("servo_gain_above_one.json", "preparation.servo_gain"),
    ("string_for_number.json", "sample.n"),
    ("tangent_every_beyond_path.json", "tangent.every"),
    ("tangent_field_ignored_by_kind.json", "tangent.df"),
    ("tensile_stress_target.json", "loading.stress[0][0]"),
    ("tiny_density.json", "sample.density"),
    ("tiny_mean_diameter.json", "sample.mean_diameter"),
    ("too_few_discs.json", "sample.n"),
    ("too_many_bisections.json", "tangent.bisect"),
    ("trailing_garbage.json", "trailing characters"),
    ("truncated.json", "malformed JSON"),
    ("undamped_preparation.json", "contact.damping_ratio"),
    ("unknown_boundary.json", "boundary"),
    ("unknown_field.json", "sampel"),
    ("unknown_nested_field.json", "loading.equilibrium.tolerance"),
    ("unknown_path_kind.json", "loading.path"),
    ("unknown_tangent_kind.json", "tangent.kind"),
    ("unknown_tangent_reference.json", "tangent.reference"),
    ("unreachable_stress_target.json", "loading.stress[0][0]"),
    ("unstable_dt_factor.json", "numerics.dt_factor"),
    ("utf8_bom.json", "byte-order mark"),
    ("variant_bad_name.json", "tangent.variants[0].name"),
    ("variant_duplicate_name.json", "tangent.variants[1].name"),
    ("variant_zero_eps.json", "tangent.variants[0].eps"),
    ("variants_without_tangents.json", "tangent.variants"),
    ("zero_alpha_end.json", "loading.alpha_end"),
    ("zero_check_every.json", "preparation.equilibrium.check_every"),
    ("zero_max_steps.json", "loading.equilibrium.max_steps"),
    ("zero_mean_diameter.json", "sample.mean_diameter"),
    ("zero_sigma0.json", "preparation.sigma0"),
    ("zero_skin.json", "numerics.skin"),
    ("zero_switch_fraction.json", "preparation.switch_fraction"),
    ("zero_tangent_eps.json", "tangent.eps"),
];

#[test]
fn every_bad_scene_exits_2_naming_the_field() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/bad");
    let mut files: Vec<String> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|f| f.ends_with(".json") && !f.starts_with("fe2_"))
        .collect();
    files.sort();
    let listed: Vec<String> = BAD.iter().map(|(f, _)| f.to_string()).collect();
    assert_eq!(files, listed, "every file in examples/bad must be in the table, and only those");
    let out = tmp_dir("cli", "bad");
    for (file, field) in BAD {
        let o = bin().arg("rev").arg(dir.join(file)).arg("--out").arg(&out).output().unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{file}: {err}");
        assert!(err.contains(field), "{file}: message does not name `{field}`: {err}");
        assert!(err.contains(file), "{file}: message does not name the file: {err}");
        assert!(!err.contains("panicked"), "{file}: {err}");
        // `ensemble` takes the same scenes: refused too (its --sizes replace sample.n).
        let o = bin()
            .arg("ensemble")
            .arg(dir.join(file))
            .args(["--sizes", "100", "--samples", "1", "--out"])
            .arg(&out)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "ensemble {file}: {err}");
        assert!(!err.contains("panicked"), "ensemble {file}: {err}");
    }
}

#[test]
fn bad_command_line_values_exit_2() {
    let out = tmp_dir("cli", "badargs");
    for args in [
        vec!["prepare", "--n", "0", "--out"],
        vec!["prepare", "--n", "100", "--kappa", "-5", "--out"],
        vec!["prepare", "--n", "100", "--dt-factor", "3", "--out"],
        vec!["prepare", "--n", "many", "--out"],
    ] {
        let o = bin().args(&args).arg(out.join("p.json")).output().unwrap();
        assert_eq!(o.status.code(), Some(2), "{args:?}: {}", String::from_utf8_lossy(&o.stderr));
    }
    // An output that cannot be written is refused before any work (exit 2), for every command.
    let scene = concat!(env!("CARGO_MANIFEST_DIR"), "/examples/biaxial_isochoric_400.json");
    let neo = concat!(env!("CARGO_MANIFEST_DIR"), "/examples/fe_neohookean.json");
    for args in [
        vec!["prepare", "--n", "3025", "--out", "/proc/femxdem/p.json"],
        vec!["rev", scene, "--out", "/proc/femxdem"],
        vec!["ensemble", scene, "--sizes", "100", "--samples", "1", "--out", "/proc/femxdem"],
        vec!["fe2", neo, "--out", "/proc/femxdem"],
        vec!["demo", "--out", "/proc/femxdem"],
        vec!["rev", scene, "--max-rows", "1", "--out"],
        vec!["rev", scene, "--checkpoint-seconds", "inf", "--out"],
    ] {
        let t0 = std::time::Instant::now();
        let mut c = bin();
        c.args(&args);
        if args.last() == Some(&"--out") {
            c.arg(out.join("o"));
        }
        let o = c.output().unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
        assert!(t0.elapsed().as_secs_f64() < 5.0, "{args:?} did work before refusing");
        assert!(err.contains("--out") || err.contains("--max-rows") || err.contains("--checkpoint-seconds"), "{err}");
    }
    // The bench on packing files: a missing file or a file that is not a packing is an input error.
    let bad = out.join("not_a_packing.json");
    std::fs::create_dir_all(&out).unwrap();
    std::fs::write(&bad, "{\"cell\": 1}").unwrap();
    for pk in [out.join("missing.json"), bad] {
        let o = bin().args(["bench", "--steps", "10", "--packing"]).arg(&pk).output().unwrap();
        assert_eq!(o.status.code(), Some(2), "{pk:?}: {}", String::from_utf8_lossy(&o.stderr));
        assert!(String::from_utf8_lossy(&o.stderr).contains("packing"), "{}", String::from_utf8_lossy(&o.stderr));
    }
}

#[test]
fn help_documents_every_option_with_defaults() {
    for sub in ["prepare", "rev", "demo", "bench"] {
        let o = bin().args([sub, "--help"]).output().unwrap();
        assert!(o.status.success());
        let text = String::from_utf8_lossy(&o.stdout);
        assert!(text.contains("Usage"), "{sub}");
        if sub != "rev" {
            assert!(text.contains("[default:"), "{sub} --help shows no defaults: {text}");
        }
    }
}

fn small_scene(dir: &Path, seed: u64, packing: Option<&Path>) -> PathBuf {
    let mut v: serde_json::Value =
        serde_json::from_str(include_str!("../examples/biaxial_isochoric_400.json")).unwrap();
    v["sample"]["n"] = 100.into();
    v["sample"]["seed"] = seed.into();
    v["loading"]["alpha_end"] = 0.05.into();
    v["loading"]["output_every"] = 0.01.into();
    v["loading"]["inertial_number"] = 5e-3.into();
    if let Some(p) = packing {
        v["packing"] = p.to_string_lossy().into_owned().into();
    }
    let f = dir.join(format!("scene{seed}{}.json", if packing.is_some() { "p" } else { "" }));
    std::fs::write(&f, serde_json::to_string_pretty(&v).unwrap()).unwrap();
    f
}

fn read_csv(p: &Path) -> (Vec<String>, Vec<Vec<f64>>) {
    let text = std::fs::read_to_string(p).unwrap();
    let mut lines = text.lines();
    let head: Vec<String> = lines.next().unwrap().split(',').map(String::from).collect();
    let rows = lines
        .map(|l| l.split(',').map(|x| if x.is_empty() { f64::NAN } else { x.parse::<f64>().unwrap() }).collect())
        .collect();
    (head, rows)
}

#[test]
fn rev_writes_the_contract_columns_ends_at_alpha_end_and_reloads() {
    let dir = tmp_dir("cli", "rev");
    let scene = small_scene(&dir, 4, None);
    let out = dir.join("a");
    let o = bin().arg("rev").arg(&scene).arg("--out").arg(&out).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let (head, rows) = read_csv(&out.join("path.csv"));
    let need = "step,time,alpha,F11,F12,F21,F22,sxx,sxy,syx,syy,P11,P12,P21,P22,p,q,q_over_p,z,phi,unbalanced,kinetic";
    for c in need.split(',') {
        assert!(head.iter().any(|h| h == c), "missing column {c}");
    }
    let col = |name: &str| head.iter().position(|h| h == name).unwrap();
    let last = rows.last().unwrap();
    assert_eq!(last[col("alpha")], 0.05);
    assert_eq!(last[col("F11")], 1.0 + 0.05 * 0.2);
    assert_eq!(last[col("F22")], 1.0 - 0.05 * 0.2);
    assert_eq!(rows.len(), 6, "outputs at alpha = 0, 0.01, ..., 0.05");
    // P = J σ F⁻ᵀ on the last row.
    let (f11, f22) = (last[col("F11")], last[col("F22")]);
    assert!((last[col("P11")] - last[col("sxx")] * f22).abs() < 1e-12 * last[col("sxx")].abs());
    assert!((last[col("P22")] - last[col("syy")] * f11).abs() < 1e-12 * last[col("syy")].abs());
    let pp = -(last[col("sxx")] + last[col("syy")]) / 2.0;
    assert!((last[col("p")] - pp).abs() < 1e-12);
    // The final state loads again as a packing and continues from it.
    let again = small_scene(&dir, 4, Some(&out.join("final.json")));
    let o = bin().arg("rev").arg(&again).arg("--out").arg(dir.join("b")).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let (_, rows_b) = read_csv(&dir.join("b/path.csv"));
    let first_b = &rows_b[0];
    // Same stress at the start of the continuation as at the end of the first run.
    for c in ["sxx", "syy", "sxy"] {
        let (x, y) = (first_b[col(c)], last[col(c)]);
        assert!((x - y).abs() <= 1e-12 * y.abs().max(1e-12), "{c}: {x} vs {y}");
    }
    assert_eq!(first_b[col("F11")], 1.0, "the loaded packing is the new reference");
}

#[test]
fn same_seed_same_numbers_other_seed_other_numbers() {
    let dir = tmp_dir("cli", "det");
    let run = |seed: u64, name: &str| {
        let scene = small_scene(&dir, seed, None);
        let o = bin().arg("rev").arg(&scene).arg("--out").arg(dir.join(name)).output().unwrap();
        assert!(o.status.success());
        std::fs::read(dir.join(name).join("path.csv")).unwrap()
    };
    let a = run(8, "a");
    let b = run(8, "b");
    let c = run(9, "c");
    assert_eq!(a, b, "same seed must give identical output");
    assert_ne!(a, c);
}

/// Dense preparation targets: φ ≥ 0.82 and rattler-free z ≥ 3.8 with μ_prep = 0, κ = 1000.
#[test]
fn prepare_reaches_dense_targets() {
    let dir = tmp_dir("cli", "prep");
    let f = dir.join("p400.json");
    let o = bin().args(["prepare", "--n", "400", "--seed", "2", "--out"]).arg(&f).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&std::fs::read(&f).unwrap()).unwrap();
    let (phi, z) = (v["summary"]["phi"].as_f64().unwrap(), v["summary"]["z"].as_f64().unwrap());
    let p = v["summary"]["p"].as_f64().unwrap();
    eprintln!("prepared 400: phi {phi:.4} z {z:.3} p {p:.5}");
    assert!(phi >= 0.82 && z >= 3.8, "phi {phi} z {z}");
    assert!((p - 1.0).abs() < 1e-3, "p {p}");
    assert_eq!(v["lab"]["x"].as_array().unwrap().len(), 400);
    assert!(!v["lab"]["contacts"].as_array().unwrap().is_empty());
}

/// A run stopped part-way (with its checkpoint) and resumed gives the same path.csv, byte for
/// byte, as an uninterrupted run.
#[test]
fn stopped_and_resumed_run_equals_uninterrupted_run() {
    let dir = tmp_dir("cli", "resume");
    let scene = small_scene(&dir, 6, None);
    let full = dir.join("full");
    let o = bin().arg("rev").arg(&scene).arg("--out").arg(&full).output().unwrap();
    assert!(o.status.success());
    let part = dir.join("part");
    let o = bin().arg("rev").arg(&scene).arg("--out").arg(&part).args(["--max-rows", "3"]).output().unwrap();
    assert_eq!(o.status.code(), Some(1), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(part.join("checkpoint.json").is_file());
    let o =
        bin().arg("rev").arg(&scene).arg("--out").arg(&part).args(["--resume", "--max-rows", "5"]).output().unwrap();
    assert_eq!(o.status.code(), Some(1), "second chunk: {}", String::from_utf8_lossy(&o.stderr));
    // The manifest says an older build computed the first chunks: the resume adds this build
    // and says so (tests/robust_fe2.rs has the same for fe2).
    let m = part.join("run.json");
    let mut run: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&m).unwrap()).unwrap();
    assert_eq!(run["builds"], serde_json::json!([femxdem::io::manifest::BUILD]));
    run["builds"] = serde_json::json!(["0.0.1 (0123456789ab)"]);
    std::fs::write(&m, run.to_string()).unwrap();
    let o = bin().arg("rev").arg(&scene).arg("--out").arg(&part).arg("--resume").output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(String::from_utf8_lossy(&o.stdout).contains("resumed from the checkpoint"));
    let said = format!("more than one build of femxdem (0.0.1 (0123456789ab), then {})", femxdem::io::manifest::BUILD);
    assert!(String::from_utf8_lossy(&o.stderr).contains(&said), "{}", String::from_utf8_lossy(&o.stderr));
    let run: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&m).unwrap()).unwrap();
    assert_eq!(run["builds"], serde_json::json!(["0.0.1 (0123456789ab)", femxdem::io::manifest::BUILD]));
    assert_eq!(std::fs::read(full.join("path.csv")).unwrap(), std::fs::read(part.join("path.csv")).unwrap());
    assert!(!part.join("checkpoint.json").exists(), "a finished run removes its checkpoint");
    // A checkpoint of another scene is refused.
    let o = bin().arg("rev").arg(&scene).arg("--out").arg(&part).args(["--max-rows", "2"]).output().unwrap();
    assert_eq!(o.status.code(), Some(1));
    let other = small_scene(&dir, 7, None);
    let o = bin().arg("rev").arg(&other).arg("--out").arg(&part).arg("--resume").output().unwrap();
    assert_eq!(o.status.code(), Some(2), "{}", String::from_utf8_lossy(&o.stderr));
}

/// A dt factor that is stable but measured inaccurate (above 0.1) warns on stderr before the
/// run and in `warnings.txt`; the default writes no `warnings.txt`.
#[test]
fn an_inaccurate_dt_factor_warns_and_is_recorded() {
    let dir = tmp_dir("cli", "dtwarn");
    let sc = small_scene(&dir, 1, None);
    let out = dir.join("default");
    let o = bin().arg("rev").arg(&sc).arg("--out").arg(&out).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(!out.join("warnings.txt").exists());
    let mut v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&sc).unwrap()).unwrap();
    v["numerics"]["dt_factor"] = 0.12.into();
    let sc = dir.join("coarse.json");
    std::fs::write(&sc, serde_json::to_string_pretty(&v).unwrap()).unwrap();
    let out = dir.join("coarse");
    let o = bin().arg("rev").arg(&sc).arg("--out").arg(&out).output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    assert!(err.contains("numerics.dt_factor = 0.12") && err.contains("inaccurate"), "{err}");
    let w = std::fs::read_to_string(out.join("warnings.txt")).unwrap();
    assert!(w.contains("numerics.dt_factor = 0.12"), "{w}");
}

/// A perturbation tangent relaxed to more than 5ε warns that its det Q may be noise; 1e-5 at
/// the paper's ε = 2e-6 does not, nor does a scene without tangent rows or with paired runs.
#[test]
fn a_noisy_perturbation_tangent_warns() {
    use femxdem::io::scene::Scene;
    let warns = |tangent: &str| {
        let s = Scene::parse(&format!(r#"{{"sample": {{"n": 100}}, "tangent": {tangent}}}"#), "(test)").unwrap();
        s.accuracy_warnings().iter().any(|w| w.contains("tangent.unbalanced"))
    };
    assert!(warns(r#"{"every": 2, "kind": "perturbation", "unbalanced": 1e-4}"#));
    assert!(!warns(r#"{"every": 2, "kind": "perturbation", "unbalanced": 1e-5}"#));
    assert!(!warns(r#"{"every": 0, "kind": "perturbation", "unbalanced": 1e-4}"#));
    assert!(!warns(r#"{"every": 2, "kind": "perturbation", "unbalanced": 1e-4, "eps": 1e-4}"#));
    // A contact-stiffness tangent does not relax, nor do paired runs: `unbalanced` is refused
    // there (a field its kind ignores), and they do not warn.
    let refused = |t: &str| Scene::parse(&format!(r#"{{"sample": {{"n": 100}}, "tangent": {t}}}"#), "(test)").is_err();
    assert!(refused(r#"{"every": 2, "unbalanced": 1e-3, "kind": "contact_stiffness"}"#));
    assert!(refused(r#"{"every": 2, "kind": "perturbation", "unbalanced": 1e-4, "reference": "paired"}"#));
    assert!(!warns(r#"{"every": 2, "kind": "contact_stiffness"}"#));
    assert!(!warns(r#"{"every": 2, "kind": "perturbation", "reference": "paired"}"#));
}
