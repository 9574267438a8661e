//! `femxdem condense`: the condensed tangent of states written by another code (lab states,
//! `io::lab_state`), read onto the scene's packing with the scene's law. One CSV line per
//! state, in the order given: the state's α and F, how the import agrees with the file, and
//! the tangent B (relative to the packing's reference cell, as a path row's), min det Q and θ*.

use crate::error::{Error, Result};
use crate::io::csv::{fmt, Table};
use crate::io::lab_state;
use crate::io::scene::Scene;
use crate::material::min_det_q;
use crate::progress::Progress;
use crate::rev::tangent::TangentKind;
use std::path::{Path, PathBuf};

/// The columns of the table `femxdem condense` writes.
pub const COLUMNS: &str = "state,code,alpha,F11,F12,F21,F22,contacts,matched,extra,missing_force,fn_diff,stress_diff,\
unbalanced_file,unbalanced,floppy,B1111,B1112,B1121,B1122,B1211,B1212,B1221,B1222,\
B2111,B2112,B2121,B2122,B2211,B2212,B2221,B2222,detq_min,theta_crit";

/// Condenses each state of `states` onto `scene`'s packing and law, with the scene's condensed
/// tangent settings (`tangent.sliding`, `tangent.geometric`), into the table `out`. Returns the
/// number of states.
pub fn run_condense(
    scene: &Scene,
    scene_name: &str,
    states: &[PathBuf],
    out: &Path,
    progress: &dyn Progress,
) -> Result<usize> {
    let t = &scene.tangent;
    if t.kind != TangentKind::Condensed {
        let kind = format!("{:?}", t.kind);
        return Err(Error::input(
            scene_name,
            "tangent.kind",
            kind,
            "condense takes a scene whose tangent kind is \"condensed\"",
        ));
    }
    if states.is_empty() {
        return Err(Error::input("(command line)", "STATE", "none", "give at least one lab state file"));
    }
    let (base, _) = crate::app::run::initial_state(scene, progress)?;
    let mut table = Table::create(out, COLUMNS)?;
    let mut scratch = crate::dem::CondensedScratch::default();
    for (k, path) in states.iter().enumerate() {
        let name = path.display().to_string();
        progress.note(&format!("condense: {} of {}: {name}", k + 1, states.len()));
        let st = lab_state::read(path)?;
        let (sim, rep) = st.onto(&base, &name)?;
        let c = sim.condensed_tangent(t.condensed(), &mut scratch).map_err(|e| e.context(&name))?;
        let (dq, th) = min_det_q(&c.b);
        let file = path.file_name().map(|f| f.to_string_lossy().into_owned()).unwrap_or_default();
        let mut line = format!("{},{},{}", file.replace(',', ";"), st.code.replace(',', ";"), fmt(st.alpha));
        for v in st.f {
            line.push_str(&format!(",{}", fmt(v)));
        }
        line.push_str(&format!(",{},{},{}", rep.contacts, rep.matched, rep.extra));
        for v in [rep.missing_force, rep.fn_diff, rep.stress_diff, st.unbalanced, rep.unbalanced] {
            line.push_str(&format!(",{}", fmt(v)));
        }
        line.push_str(&format!(",{}", c.report.floppy));
        for v in c.b.iter().chain([dq, th].iter()) {
            line.push_str(&format!(",{}", fmt(*v)));
        }
        table.line(&line)?;
    }
    table.finish()?;
    Ok(states.len())
}
