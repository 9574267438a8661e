//! The checks of an FE² problem's `"rev"` material section (field names under `material.rev.`).

use super::{check, PackingRef, RevSpec};
use crate::error::{Error, Result};
use crate::fe2::plan::{Assign, Region};
use crate::io::scene::{check_equilibrium, validate_tangent};
use crate::rev::material::Protocol;

/// Checks every value of an `"rev"` material section (field names under `material.rev.`).
pub fn validate_rev(r: &RevSpec, file: &str) -> Result<()> {
    let scene = r.scene();
    scene.validate(file).map_err(|e| match e {
        Error::Input { file, field, value, reason } => {
            Error::Input { file, field: format!("material.rev.{field}"), value, reason }
        }
        e => e,
    })?;
    check(
        file,
        "material.rev.inertial_number",
        r.inertial_number,
        r.inertial_number > 0.0 && r.inertial_number <= 0.1,
        "must be in (0, 0.1]",
    )?;
    check_equilibrium(&r.equilibrium, "material.rev.equilibrium", file)?;
    check_tangents(r, file)?;
    if let Protocol::FixedSteps { steps } = r.protocol {
        if !(1..=100_000_000).contains(&steps) {
            return Err(Error::input(file, "material.rev.protocol.fixed_steps.steps", steps, "must be in [1, 1e8]"));
        }
    }
    if let Protocol::StrainSteps { per_unit_strain, min } = r.protocol {
        check(
            file,
            "material.rev.protocol.strain_steps.per_unit_strain",
            per_unit_strain,
            per_unit_strain > 0.0 && per_unit_strain <= 1e8,
            "must be in (0, 1e8]",
        )?;
        if !(1..=100_000_000).contains(&min) {
            return Err(Error::input(file, "material.rev.protocol.strain_steps.min", min, "must be in [1, 1e8]"));
        }
    }
    if let Some(a) = r.adaptive {
        check(file, "material.rev.adaptive.audit", a.audit, a.audit > 0.0 && a.audit <= 1.0, "must be in (0, 1]")?;
        check(
            file,
            "material.rev.adaptive.tolerance",
            a.tolerance,
            a.tolerance > 0.0 && a.tolerance.is_finite(),
            "must be positive and finite",
        )?;
        if a.continued && r.protocol != Protocol::Equilibrium {
            return Err(Error::input(
                file,
                "material.rev.adaptive.continued",
                a.continued,
                "only with the equilibrium protocol: a fixed-steps or strain-steps answer is the run from the committed state in its steps, which a continued run is not",
            ));
        }
    }
    check_assign(r, file)?;
    check_packing_files(r, file)?;
    check_given_packings(r, file)?;
    for (k, z) in r.weak_zones.iter().enumerate() {
        check_weak_zone(z, &format!("material.rev.weak_zones[{k}]"), file)?;
    }
    Ok(())
}

/// The tangent and the det Q tangent: their numbers, and none of the fields that schedule
/// tangents along a path (a Gauss point has no path).
fn check_tangents(r: &RevSpec, file: &str) -> Result<()> {
    let tangents = std::iter::once(("material.rev.tangent", &r.tangent))
        .chain(r.detq_tangent.iter().map(|t| ("material.rev.detq_tangent", t)));
    for (at, t) in tangents {
        validate_tangent(t, at, file)?;
        if t.every != 0 || t.bisect != 0 || !t.variants.is_empty() {
            return Err(Error::input(
                file,
                at,
                "",
                "`every`, `bisect` and `variants` schedule tangents along a path; a Gauss point has none",
            ));
        }
    }
    Ok(())
}

/// `assign` and the packings it takes: a pool's size in [1, 100000], no more than its
/// `pool_packings` when they are given, and no `packing`; `per_point` with no packing files.
fn check_assign(r: &RevSpec, file: &str) -> Result<()> {
    match &r.assign {
        Assign::Pool { size, .. } => {
            if !(1..=100_000).contains(size) {
                return Err(Error::input(file, "material.rev.assign.pool.size", size, "must be in [1, 100000]"));
            }
            if !r.pool_packings.is_empty() && r.pool_packings.len() < *size {
                return Err(Error::input(
                    file,
                    "material.rev.pool_packings",
                    r.pool_packings.len(),
                    &format!("names fewer packings than the pool's size {size}"),
                ));
            }
            if r.packing.is_some() {
                return Err(Error::input(
                    file,
                    "material.rev.packing",
                    "",
                    "a pool takes its packings from pool_packings or prepares them",
                ));
            }
        }
        Assign::PerPoint if r.packing.is_some() || !r.pool_packings.is_empty() => {
            return Err(Error::input(
                file,
                "material.rev.assign",
                "per_point",
                "prepares one packing per point; it takes no packing files",
            ));
        }
        _ => {}
    }
    Ok(())
}

/// Every packing file the section names (`packing`, `pool_packings`, the weak zones'
/// packings, numbered in that order) exists.
fn check_packing_files(r: &RevSpec, file: &str) -> Result<()> {
    let files = r.packing.iter().filter_map(|p| match p {
        PackingRef::File(f) => Some(f),
        PackingRef::Inline(_) => None,
    });
    for (k, f) in
        files.chain(&r.pool_packings).chain(r.weak_zones.iter().filter_map(|z| z.packing.as_ref())).enumerate()
    {
        if !f.is_file() {
            return Err(Error::input(
                file,
                &format!("material.rev (packing {k})"),
                f.display(),
                "no such packing file",
            ));
        }
    }
    Ok(())
}

/// Every packing the section gives (`packing`, `pool_packings`, the weak zones' packings) is read
/// and checked as `femxdem rev` checks a scene's packing (a valid disc assembly: no deep
/// overlaps, discs smaller than the cell), and must fit the section: its boundary, and
/// `sample.n` discs (which the readers set from the first given packing when the section does
/// not state it). Refused before any work, naming the field that gives the packing.
fn check_given_packings(r: &RevSpec, file: &str) -> Result<()> {
    let mut given: Vec<(String, PackingRef)> = Vec::new();
    if let Some(p) = &r.packing {
        given.push(("material.rev.packing".into(), p.clone()));
    }
    for (k, f) in r.pool_packings.iter().enumerate() {
        given.push((format!("material.rev.pool_packings[{k}]"), PackingRef::File(f.clone())));
    }
    for (k, z) in r.weak_zones.iter().enumerate() {
        if let Some(f) = &z.packing {
            given.push((format!("material.rev.weak_zones[{k}].packing"), PackingRef::File(f.clone())));
        }
    }
    for (field, p) in given {
        let (read, name) = match &p {
            PackingRef::File(f) => (crate::io::packing::read(f), f.display().to_string()),
            PackingRef::Inline(v) => (crate::io::packing::from_value(v, "(inline packing)"), "inline".into()),
        };
        let sim = read.map_err(|e| crate::io::scene::within(e, file, &field, &name))?.0;
        if sim.boundary.name() != r.boundary.name() {
            return Err(Error::input(
                file,
                &field,
                &name,
                &format!(
                    "is a packing with boundary \"{}\" but the REV section asks for \"{}\" (material.rev.boundary)",
                    sim.boundary.name(),
                    r.boundary.name()
                ),
            ));
        }
        if sim.n() != r.sample.n as usize {
            return Err(Error::input(
                file,
                &field,
                &name,
                &format!(
                    "is a packing of {} discs but material.rev.sample.n is {}: every packing of the batch, given or \
                     prepared, must have as many discs",
                    sim.n(),
                    r.sample.n
                ),
            ));
        }
    }
    Ok(())
}

/// A weak zone at `at`: its friction in [0, 100], a seed or a packing (not both), something
/// it changes, and a region of positive size.
fn check_weak_zone(z: &super::WeakZoneSpec, at: &str, file: &str) -> Result<()> {
    if let Some(mu) = z.mu {
        check(file, &format!("{at}.mu"), mu, (0.0..=100.0).contains(&mu), "must be in [0, 100]")?;
    }
    if z.seed.is_some() && z.packing.is_some() {
        return Err(Error::input(file, at, "", "give seed or packing, not both"));
    }
    if z.mu.is_none() && z.seed.is_none() && z.packing.is_none() {
        return Err(Error::input(file, at, "", "changes nothing: give mu, seed or packing"));
    }
    match z.region {
        Region::Disc { center, radius } => {
            check(file, &format!("{at}.region.disc.radius"), radius, radius > 0.0, "must be > 0")?;
            for c in center {
                check(file, &format!("{at}.region.disc.center"), c, true, "must be finite")?;
            }
        }
        Region::Rect { min, max } => {
            for c in 0..2 {
                check(
                    file,
                    &format!("{at}.region.rect.max[{c}]"),
                    max[c],
                    min[c].is_finite() && max[c] > min[c],
                    "must be finite and above min",
                )?;
            }
        }
    }
    Ok(())
}
