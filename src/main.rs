//! `femxdem` CLI: parse, run, report. All physics lives in the library.

use clap::{Parser, Subcommand};
use femxdem::app::ensemble::{run_ensemble, EnsembleSpec};
use femxdem::app::progress::Bar;
use femxdem::app::report;
use femxdem::app::run::{prepare_packing, run_scene, RunOptions};
use femxdem::dem::Boundary;
use femxdem::io::scene::{LawSpec, Numerics, PrepSpec, SampleSpec, Scene};
use femxdem::Result;
use std::path::PathBuf;

/// The default scene of `femxdem demo`, embedded so the demo needs no files.
const DEMO_SCENE: &str = include_str!("../examples/biaxial_isochoric_400.json");

#[derive(Parser)]
#[command(name = "femxdem", version = femxdem::io::manifest::BUILD, about = "FEM×DEM (FE²) solver for granular solids: 2D DEM REV (Nitka et al.)")]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
enum BoundaryArg {
    Periodic,
    Walls,
}

impl BoundaryArg {
    fn boundary(self) -> femxdem::dem::Boundary {
        match self {
            BoundaryArg::Periodic => femxdem::dem::Boundary::Periodic,
            BoundaryArg::Walls => femxdem::dem::Boundary::Walls { mu: 0.0 },
        }
    }
}

#[derive(Subcommand)]
enum Cmd {
    /// Prepare a dense periodic packing: random gas, isotropic compaction to σ0 with friction
    /// μ_prep until equilibrium, then friction μ. Writes cell, radii, positions, velocities,
    /// contacts with their tangential springs, parameters, φ and z.
    Prepare(PrepareArgs),
    /// Run a scene: prepare (or load the scene's packing), apply the loading path, and write
    /// DIR/path.csv (one row per output) and DIR/final.json (a reloadable packing).
    Rev(RevArgs),
    /// Which tangent predicts what the REV does: the scene's path, and at every K-th output row
    /// the state relaxed, driven by ±h of axial strain along and against the path (relaxed
    /// again), and each tangent kind's B:ΔF compared with the measured ΔP. Writes DIR/path.csv,
    /// DIR/probe.csv (ΔF, ΔP and each kind's relative error per row, h and direction) and
    /// DIR/tangents.csv (B, min det Q and θ* per row and kind). Restarts rather than resumes.
    Probe(ProbeArgs),
    /// The condensed tangent of states written by another code (lab states, such as the YADE
    /// scripts export at tangent rows), read onto the scene's packing with the scene's law and
    /// condensed tangent settings: one line per state in OUT (α, F, how the import agrees with
    /// the file, B, min det Q, θ*).
    Condense(CondenseArgs),
    /// The main job on embedded defaults: a 400-disc periodic sample, the paper's isochoric
    /// biaxial path F = I + α·diag(0.2, −0.2) to α = 1 at I = 1e-3, into DIR/path.csv.
    Demo(DemoArgs),
    /// Independent samples of a scene over sizes (and inertial numbers), run in parallel:
    /// DIR/N<n>/s<k>/path.csv for each (DIR/I<I>/N<n>/s<k>/ with --inertial), DIR/ensemble.csv
    /// (mean ± std of q/p and p at each output α, identical whatever the thread count) and
    /// DIR/ensemble_summary.csv (peak and final q/p per size). Threads: RAYON_NUM_THREADS.
    Ensemble(EnsembleArgs),
    /// Solve an FE² (or plain FE) problem: a mesh, loads, load steps, and one material point per
    /// Gauss point (neo-Hookean, linear elastic, or a DEM REV). Writes DIR/reaction.csv,
    /// DIR/gauss.csv, DIR/step_<k>.vtu and a checkpoint after every converged step.
    Fe2(Fe2Args),
    /// Shear bands of an FE² run: for each step of DIR/gauss.csv, the incremental deviatoric
    /// strain from the step before, the share of it carried by the 20 % of the area where it is
    /// largest, whether the step is localized, and its straight bands (angle, orientation, a
    /// point of the centre line, FWHM width, share). Writes DIR/bands.json.
    Bands(BandsArgs),
    /// Cost per particle-step, one thread, of the preparation, a strain-controlled and a
    /// stress-controlled path, with the stage breakdown and the memory of one REV; with
    /// --material, the cost of a batch of REV material points on RAYON_NUM_THREADS threads.
    Bench(BenchArgs),
}

/// The arguments of `femxdem prepare`.
#[derive(clap::Args)]
struct PrepareArgs {
    /// Number of discs.
    #[arg(long, default_value_t = 400)]
    n: u32,
    /// Seed of the random gas.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Stiffness number κ = kn/σ0.
    #[arg(long, default_value_t = 1000.0)]
    kappa: f64,
    /// Friction during compaction (0 gives dense samples).
    #[arg(long = "mu-prep", default_value_t = 0.0)]
    mu_prep: f64,
    /// Friction set after preparation.
    #[arg(long, default_value_t = 0.5)]
    mu: f64,
    /// Damping ratio ζ of the normal dashpot.
    #[arg(long, default_value_t = 0.7)]
    damping: f64,
    /// Time-step factor c in dt = c·sqrt(m_min/kn).
    #[arg(long = "dt-factor", default_value_t = 0.08)]
    dt_factor: f64,
    /// Boundary: a periodic cell, or four rigid frictionless walls.
    #[arg(long, value_enum, default_value_t = BoundaryArg::Periodic)]
    boundary: BoundaryArg,
    /// Output packing file (JSON).
    #[arg(long)]
    out: PathBuf,
}

/// The arguments of `femxdem rev`.
#[derive(clap::Args)]
struct RevArgs {
    /// Scene file (JSON).
    scene: PathBuf,
    /// Output folder.
    #[arg(long)]
    out: PathBuf,
    /// Continue an interrupted run from DIR/checkpoint.json (bit for bit); without a
    /// checkpoint the run starts afresh.
    #[arg(long)]
    resume: bool,
    /// Wall-clock seconds between checkpoints (0: after every output row).
    #[arg(long = "checkpoint-seconds", default_value_t = 30.0)]
    checkpoint_seconds: f64,
    /// Stop with a checkpoint once path.csv holds this many rows (exit code 1), to run
    /// in chunks; continue with --resume.
    #[arg(long = "max-rows")]
    max_rows: Option<usize>,
}

/// The arguments of `femxdem probe`.
#[derive(clap::Args)]
struct ProbeArgs {
    /// Scene file (JSON); its tangent section is not used.
    scene: PathBuf,
    /// Output folder.
    #[arg(long)]
    out: PathBuf,
    /// Probe every K output rows (the initial row included).
    #[arg(long = "every-rows", default_value_t = 1)]
    every_rows: u64,
    /// Axial strains of the drives, comma-separated.
    #[arg(long, value_delimiter = ',', default_value = "1e-5,1e-4,1e-3")]
    h: Vec<f64>,
    /// Tangent kinds compared, comma-separated (default: all of paper, paired, converged,
    /// affine_keep, affine_drop, condensed_{keep,drop,coulomb}[_geo]).
    #[arg(long, value_delimiter = ',')]
    kinds: Option<Vec<String>>,
    /// Unbalanced ratio the probe's relaxations reach.
    #[arg(long, default_value_t = 1e-6)]
    unbalanced: f64,
    /// Inertial number of the probe's drives.
    #[arg(long, default_value_t = 1e-4)]
    inertial: f64,
}

/// The arguments of `femxdem condense`.
#[derive(clap::Args)]
struct CondenseArgs {
    /// Scene file (JSON) whose packing the states were written from; its tangent kind is
    /// "condensed".
    scene: PathBuf,
    /// Lab state files (format femxdem-lab-state-1).
    #[arg(required = true)]
    states: Vec<PathBuf>,
    /// Output table (CSV).
    #[arg(long)]
    out: PathBuf,
}

/// The arguments of `femxdem demo`.
#[derive(clap::Args)]
struct DemoArgs {
    /// Output folder.
    #[arg(long, default_value = "out/demo")]
    out: PathBuf,
}

/// The arguments of `femxdem ensemble`.
#[derive(clap::Args)]
struct EnsembleArgs {
    /// Scene file (JSON); its seed is the base of the samples' seeds.
    scene: PathBuf,
    /// Sample sizes.
    #[arg(long, value_delimiter = ',', default_value = "400,1024,3025")]
    sizes: Vec<u32>,
    /// Samples per size.
    #[arg(long, default_value_t = 10)]
    samples: u32,
    /// Boundary of every sample (default: the scene's).
    #[arg(long, value_enum)]
    boundary: Option<BoundaryArg>,
    /// Inertial numbers of an inertial-number study (adds an `inertial` column).
    #[arg(long, value_delimiter = ',')]
    inertial: Option<Vec<f64>>,
    /// Reuse the samples that already finished in DIR.
    #[arg(long)]
    resume: bool,
    /// Output folder.
    #[arg(long)]
    out: PathBuf,
}

/// The arguments of `femxdem fe2`.
#[derive(clap::Args)]
struct Fe2Args {
    /// Problem file (JSON).
    problem: PathBuf,
    /// Output folder.
    #[arg(long)]
    out: PathBuf,
    /// Continue an interrupted run from DIR/checkpoint.bin (bit for bit).
    #[arg(long)]
    resume: bool,
    /// Threads for the Gauss points (default: RAYON_NUM_THREADS, else all cores).
    #[arg(long)]
    threads: Option<usize>,
    /// Stop with a checkpoint (exit code 1) once this many load steps are done, to run in
    /// chunks; continue with --resume.
    #[arg(long = "max-steps")]
    max_steps: Option<usize>,
    /// Also write a checkpoint inside a load step, after the first Newton iteration that ends
    /// this many seconds after the last checkpoint (0: after every iteration) [default: 600].
    #[arg(long = "checkpoint-seconds")]
    checkpoint_seconds: Option<f64>,
}

/// The arguments of `femxdem bands`.
#[derive(clap::Args)]
struct BandsArgs {
    /// The run's folder (its gauss.csv; reaction.csv, when present, gives each step's load).
    dir: PathBuf,
    /// Also print bands.json.
    #[arg(long)]
    json: bool,
    /// share_top20 above which a step is localized, in (0.2, 1).
    #[arg(long, default_value_t = femxdem::app::bands::THRESHOLD)]
    threshold: f64,
}

/// The arguments of `femxdem bench`.
#[derive(clap::Args)]
struct BenchArgs {
    /// Print JSON instead of a table.
    #[arg(long)]
    json: bool,
    /// Sample sizes.
    #[arg(long, value_delimiter = ',', default_value = "400,1024,3025")]
    sizes: Vec<u32>,
    /// Steps timed per size.
    #[arg(long, default_value_t = 4000)]
    steps: u64,
    /// Time a batch of this many REV material points instead (of the first size).
    #[arg(long)]
    material: Option<usize>,
    /// Time the paths from these packing files instead of fresh samples (comma-separated).
    #[arg(long, value_delimiter = ',', conflicts_with = "material")]
    packing: Vec<PathBuf>,
}

/// Runs the subcommand.
fn run(cli: Cli) -> Result<()> {
    match cli.cmd {
        Cmd::Prepare(a) => prepare(a),
        Cmd::Rev(a) => rev(a),
        Cmd::Probe(a) => probe(a),
        Cmd::Condense(a) => condense(a),
        Cmd::Demo(a) => demo(a),
        Cmd::Ensemble(a) => ensemble(a),
        Cmd::Fe2(a) => fe2(a),
        Cmd::Bands(a) => bands(a),
        Cmd::Bench(a) => bench(a),
    }
}

/// `femxdem prepare`: the default scene with the command line's sample, law, preparation,
/// numerics and boundary, prepared into `--out`.
fn prepare(a: PrepareArgs) -> Result<()> {
    let PrepareArgs { n, seed, kappa, mu_prep, mu, damping, dt_factor, boundary, out } = a;
    let scene = Scene {
        sample: SampleSpec { n, seed, ..SampleSpec::default() },
        contact: LawSpec { kappa, mu, damping_ratio: damping, ..LawSpec::default() },
        preparation: PrepSpec { mu_prep, ..PrepSpec::default() },
        numerics: Numerics { dt_factor, ..Numerics::default() },
        boundary: boundary.boundary(),
        ..Scene::default()
    };
    scene.validate("(command line)")?;
    femxdem::io::atomic::check_output_file(&out, "--out")?;
    let b = Bar::new();
    let rep = prepare_packing(&scene, &out, &format!("prepared: n={n} seed={seed}"), &b)?;
    b.finish();
    report::prepared(n, &rep, &out);
    Ok(())
}

/// `femxdem rev`: the scene's run, which a signal stops with the command that resumes it.
fn rev(a: RevArgs) -> Result<()> {
    let RevArgs { scene, out, resume, checkpoint_seconds, max_rows } = a;
    let sc = Scene::read(&scene)?;
    femxdem::app::signals::watch(format!("femxdem rev {} --out {} --resume", scene.display(), out.display()), "row");
    let b = Bar::new();
    let s = run_scene(&sc, &out, RunOptions { resume, checkpoint_seconds, max_rows }, &b)?;
    b.finish();
    report::run(&s, &out);
    Ok(())
}

/// `femxdem probe`: the scene's path with the tangent kinds probed along it.
fn probe(a: ProbeArgs) -> Result<()> {
    let ProbeArgs { scene, out, every_rows, h, kinds, unbalanced, inertial } = a;
    let sc = Scene::read(&scene)?;
    let opts = femxdem::app::probe::ProbeOptions { every_rows, h, kinds, unbalanced, inertial };
    let b = Bar::new();
    let s = femxdem::app::probe::run_probe(&sc, &out, &opts, &b)?;
    b.finish();
    println!(
        "probe: {} rows, {} probed in {:.1} s; {}/probe.csv, {}/tangents.csv",
        s.rows,
        s.probed,
        s.wall_seconds,
        out.display(),
        out.display()
    );
    Ok(())
}

/// `femxdem condense`: the condensed tangents of lab states, one row per state.
fn condense(a: CondenseArgs) -> Result<()> {
    let CondenseArgs { scene, states, out } = a;
    let sc = Scene::read(&scene)?;
    let b = Bar::new();
    let n = femxdem::app::condense::run_condense(&sc, &scene.display().to_string(), &states, &out, &b)?;
    b.finish();
    println!("condense: {n} states -> {}", out.display());
    Ok(())
}

/// `femxdem bands`: the bands of a run's folder, into DIR/bands.json.
fn bands(a: BandsArgs) -> Result<()> {
    let BandsArgs { dir, json, threshold } = a;
    let text = femxdem::app::bands::run_bands(&dir, threshold)?;
    if json {
        print!("{text}");
    } else {
        println!("bands: {}", dir.join("bands.json").display());
    }
    Ok(())
}

/// `femxdem demo`: the embedded scene's run, timed.
fn demo(a: DemoArgs) -> Result<()> {
    let DemoArgs { out } = a;
    let t0 = std::time::Instant::now();
    let sc = Scene::parse(DEMO_SCENE, "(embedded demo scene)")?;
    let b = Bar::new();
    let s = run_scene(&sc, &out, RunOptions::default(), &b)?;
    b.finish();
    report::run(&s, &out);
    println!("demo wall time: {:.1} s", t0.elapsed().as_secs_f64());
    Ok(())
}

/// `femxdem ensemble`: the scene with the command line's boundary, every size and inertial
/// number checked as its scene before any sample runs, then the samples.
fn ensemble(a: EnsembleArgs) -> Result<()> {
    let EnsembleArgs { scene, sizes, samples, boundary, inertial, resume, out } = a;
    let mut sc = Scene::read(&scene)?;
    if let Some(b) = boundary {
        // `--boundary walls` keeps the scene's wall friction.
        sc.boundary = match (b, sc.boundary) {
            (BoundaryArg::Walls, Boundary::Walls { mu }) => Boundary::Walls { mu },
            (b, _) => b.boundary(),
        };
    }
    for &n in &sizes {
        sc.sample.n = n;
        sc.validate("(command line --sizes)")?;
    }
    if !(1..=femxdem::app::ensemble::MAX_SAMPLES).contains(&samples) {
        return Err(femxdem::Error::input(
            "(command line)",
            "--samples",
            samples,
            &format!(
                "must be in [1, {}] (each sample is a run with a folder of its own)",
                femxdem::app::ensemble::MAX_SAMPLES
            ),
        ));
    }
    if let Some(v) = &inertial {
        for &i in v {
            sc.loading.inertial_number = i;
            sc.validate("(command line --inertial)")?;
        }
    }
    let spec = EnsembleSpec { sizes, samples, boundary: sc.boundary, inertial, resume };
    let b = Bar::new();
    let t0 = std::time::Instant::now();
    let res = run_ensemble(&sc, &spec, &out, &b)?;
    b.finish();
    report::ensemble(res.len(), t0.elapsed().as_secs_f64(), &out);
    Ok(())
}

/// `femxdem fe2`: the problem's run on the threads asked for, which a signal stops with the
/// command that resumes it.
fn fe2(a: Fe2Args) -> Result<()> {
    let Fe2Args { problem, out, resume, threads, max_steps, checkpoint_seconds } = a;
    let p = femxdem::io::problem::Problem::read(&problem)?;
    femxdem::app::signals::watch(
        format!("femxdem fe2 {} --out {} --resume", problem.display(), out.display()),
        "load step",
    );
    let b = Bar::new();
    let opts = femxdem::app::fe2::Fe2Options { resume, max_steps, checkpoint_seconds };
    let s = femxdem::app::on_threads(threads, ("(command line)", "--threads"), || {
        femxdem::app::fe2::run_problem(&p, &out, opts, &b)
    })?;
    b.finish();
    report::fe2(&s, &out);
    Ok(())
}

/// `femxdem bench`: the per-size paths, or a batch of REV material points of the first size.
fn bench(a: BenchArgs) -> Result<()> {
    let BenchArgs { json, sizes, steps, material, packing } = a;
    match material {
        Some(points) => femxdem::app::bench::run_material(sizes.first().copied().unwrap_or(400), points, json),
        None => femxdem::app::bench::run(&sizes, &packing, steps, json),
    }
}

fn main() {
    let cli = match Cli::try_parse() {
        Ok(c) => c,
        Err(e) => {
            let code = if e.use_stderr() { 2 } else { 0 };
            let _ = e.print();
            std::process::exit(code);
        }
    };
    femxdem::app::environment::apply();
    // A panic is a bug: report it as a runtime failure, never as a crash.
    std::panic::set_hook(Box::new(|info| {
        eprintln!("femxdem: internal error (please report): {info}");
    }));
    let res = std::panic::catch_unwind(|| run(cli));
    match res {
        Ok(Ok(())) => {}
        Ok(Err(e)) => {
            eprintln!("femxdem: {e}");
            std::process::exit(e.exit_code());
        }
        Err(_) => std::process::exit(1),
    }
}
