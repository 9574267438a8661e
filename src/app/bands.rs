//! `femxdem bands DIR`: the shear bands of an FE² run's `gauss.csv` (`fe2::bands`), step by
//! step, into `DIR/bands.json`.

use crate::error::{Error, Result};
use crate::fe2::bands::{deviatoric_increment, measure_step, Band};
use crate::math::Mat2;
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::Path;

/// The default `share_top20` above which a step is localized, 0.3: the fifth of the area that
/// strains most does so 1.7 times as much as the rest. A uniform field gives 0.2, with 10 %
/// noise about 0.23, and FE² runs that stay homogeneous measure 0.20–0.23; on the localization
/// example (8 × 16 Q8) the share jumps from 0.22 to 0.35 at the step where its band appears.
/// A localized step need not hold a straight band: a barrelling specimen's strain concentrates
/// too (0.31–0.37 on `examples/fe2_biaxial.json`) without one.
pub const THRESHOLD: f64 = 0.3;

/// One step of `bands.json`.
#[derive(Serialize)]
pub struct StepBands {
    pub step: usize,
    pub load: Option<f64>,
    pub localized: bool,
    pub share_top20: f64,
    pub bands: Vec<Band>,
}

/// `bands.json`: the first localized step and its load, and every step.
#[derive(Serialize)]
pub struct Bands {
    pub onset_step: Option<usize>,
    pub onset_load: Option<f64>,
    pub steps: Vec<StepBands>,
}

/// The Gauss points of one step: coordinates and F, by point index.
type StepField = BTreeMap<usize, ([f64; 2], Mat2)>;

/// The steps of `gauss.csv` (columns by name: step, point, x, y, F11, F12, F21, F22).
fn read_gauss(path: &Path) -> Result<BTreeMap<usize, StepField>> {
    let name = path.display().to_string();
    let text =
        std::fs::read_to_string(path).map_err(|e| Error::input(&name, "(file)", "(unreadable)", &e.to_string()))?;
    let mut lines = text.lines();
    let head: Vec<&str> = lines.next().unwrap_or_default().split(',').map(str::trim).collect();
    let col = |c: &str| head.iter().position(|h| *h == c).ok_or_else(|| Error::input(&name, c, "", "no such column"));
    let idx = ["step", "point", "x", "y", "F11", "F12", "F21", "F22"].map(col);
    let idx: Vec<usize> = idx.into_iter().collect::<Result<_>>()?;
    let mut steps: BTreeMap<usize, StepField> = BTreeMap::new();
    for (k, line) in lines.enumerate().filter(|(_, l)| !l.trim().is_empty()) {
        let f: Vec<&str> = line.split(',').collect();
        let mut v = [0.0; 8];
        for (j, &i) in idx.iter().enumerate() {
            let s = f.get(i).map(|s| s.trim()).unwrap_or("");
            v[j] = s
                .parse::<f64>()
                .map_err(|_| Error::input(&name, head[i], s, &format!("row {}: not a number", k + 2)))?;
        }
        let (step, point) = (v[0], v[1]);
        if !(step >= 0.0 && step.fract() == 0.0 && point >= 0.0 && point.fract() == 0.0) {
            return Err(Error::input(&name, "step, point", format!("{step}, {point}"), "must be integers >= 0"));
        }
        if !v[2..].iter().all(|x| x.is_finite()) {
            return Err(Error::input(&name, "x, y, F", format!("row {}", k + 2), "must be finite"));
        }
        let fm = Mat2::new(v[4], v[5], v[6], v[7]);
        if steps.entry(step as usize).or_default().insert(point as usize, ([v[2], v[3]], fm)).is_some() {
            return Err(Error::input(&name, "point", point, &format!("listed twice at step {step}")));
        }
    }
    if steps.len() < 2 {
        return Err(Error::input(&name, "step", steps.len(), "needs at least two steps"));
    }
    Ok(steps)
}

/// The load λ of each step, from `reaction.csv` (or, for a run in progress, `reaction.csv.part`)
/// beside `gauss.csv` when there is one.
fn read_loads(dir: &Path) -> BTreeMap<usize, f64> {
    let text = std::fs::read_to_string(dir.join("reaction.csv"))
        .or_else(|_| std::fs::read_to_string(dir.join("reaction.csv.part")));
    let Ok(text) = text else { return BTreeMap::new() };
    let mut lines = text.lines();
    let head: Vec<&str> = lines.next().unwrap_or_default().split(',').collect();
    let (Some(is), Some(il)) = (head.iter().position(|h| *h == "step"), head.iter().position(|h| *h == "load")) else {
        return BTreeMap::new();
    };
    lines
        .filter_map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            Some((f.get(is)?.parse::<usize>().ok()?, f.get(il)?.parse::<f64>().ok()?))
        })
        .collect()
}

/// The bands of every step of `dir/gauss.csv` after the first, each measured from the step
/// before it; a step is localized when `share_top20 > threshold`, and only localized steps are
/// searched for bands. Equal weights (a gauss.csv holds no areas). A run in progress has only
/// `gauss.csv.part`: it is read instead, without a last step that is not yet complete.
pub fn measure(dir: &Path, threshold: f64) -> Result<Bands> {
    if !(threshold.is_finite() && threshold > 0.2 && threshold < 1.0) {
        return Err(Error::input_num("(command line)", "--threshold", threshold, "must be in (0.2, 1)"));
    }
    let (whole, part) = (dir.join("gauss.csv"), dir.join("gauss.csv.part"));
    let in_progress = !whole.is_file() && part.is_file();
    let path = if in_progress { part } else { whole };
    let mut steps = read_gauss(&path)?;
    if in_progress {
        let mut keys = steps.keys().rev();
        if let (Some(&last), Some(&before)) = (keys.next(), keys.next()) {
            if steps[&last].len() < steps[&before].len() {
                steps.remove(&last);
            }
        }
    }
    let loads = read_loads(dir);
    let mut out = Vec::new();
    let keys: Vec<usize> = steps.keys().copied().collect();
    for pair in keys.windows(2) {
        let (a, b) = (&steps[&pair[0]], &steps[&pair[1]]);
        if a.len() != b.len() || a.keys().ne(b.keys()) {
            return Err(Error::input(
                &path.display().to_string(),
                "point",
                format!("steps {} and {}", pair[0], pair[1]),
                "must list the same points",
            ));
        }
        let x: Vec<[f64; 2]> = b.values().map(|v| v.0).collect();
        let gamma: Vec<f64> = a.values().zip(b.values()).map(|(p, q)| deviatoric_increment(&p.1, &q.1)).collect();
        if let Some(i) = gamma.iter().position(|g| !g.is_finite()) {
            return Err(Error::input(
                &path.display().to_string(),
                "F",
                format!("step {}", pair[0]),
                &format!("singular at point {i}"),
            ));
        }
        let (share_top20, localized, bands) = measure_step(&x, &vec![1.0; x.len()], &gamma, threshold);
        out.push(StepBands { step: pair[1], load: loads.get(&pair[1]).copied(), localized, share_top20, bands });
    }
    let onset = out.iter().find(|s| s.localized);
    Ok(Bands { onset_step: onset.map(|s| s.step), onset_load: onset.and_then(|s| s.load), steps: out })
}

/// Measures `dir` and writes `dir/bands.json` (atomically); returns the JSON text.
pub fn run_bands(dir: &Path, threshold: f64) -> Result<String> {
    let b = measure(dir, threshold)?;
    let text = serde_json::to_string_pretty(&b).map_err(|e| Error::Runtime(format!("serialising bands: {e}")))? + "\n";
    crate::io::atomic::write(&dir.join("bands.json"), text.as_bytes())?;
    Ok(text)
}
