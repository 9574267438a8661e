//! Which REV each Gauss point holds: all copies of one packing (YADE FEMxDEM's biaxialSmooth
//! protocol), a pool of K packings assigned by a seeded draw, or one packing per point, each
//! from its own seed; and weak zones (a region of Gauss points with another friction or
//! another packing), so that a band can nucleate at a chosen place.

use crate::error::{Error, Result};
use serde::{Deserialize, Serialize};

/// How Gauss points are given their packings.
#[derive(Clone, Debug, Default, Serialize, Deserialize, PartialEq)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum Assign {
    /// Every point holds a copy of one packing.
    #[default]
    Same,
    /// A pool of `size` packings, assigned to the points by a draw seeded with `seed`.
    Pool { size: usize, seed: u64 },
    /// One packing per point, each prepared from its own seed.
    PerPoint,
}

/// A region of the reference configuration.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum Region {
    /// `|X − center| ≤ radius`.
    Disc { center: [f64; 2], radius: f64 },
    /// `min ≤ X ≤ max` componentwise.
    Rect { min: [f64; 2], max: [f64; 2] },
}

impl Region {
    pub fn contains(&self, x: [f64; 2]) -> bool {
        match self {
            Region::Disc { center, radius } => {
                let (dx, dy) = (x[0] - center[0], x[1] - center[1]);
                dx * dx + dy * dy <= radius * radius
            }
            Region::Rect { min, max } => (0..2).all(|c| x[c] >= min[c] && x[c] <= max[c]),
        }
    }
}

/// What is different about the Gauss points in a weak zone.
#[derive(Clone, Debug, PartialEq)]
pub struct Zone {
    pub region: Region,
    /// Interparticle friction of their REVs.
    pub mu: Option<f64>,
    /// Their packing: the index of an extra source (see [`Plan::sources`]).
    pub source: Option<usize>,
}

/// Where a packing comes from.
#[derive(Clone, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Source {
    /// Prepared from the REV recipe with this seed.
    Seed(u64),
    /// Given (a file, or a state supplied by the caller), by its index in the caller's list.
    Given(usize),
}

/// The plan of a batch: the packings to obtain, and for each Gauss point the packing it copies
/// and the friction it runs with (`None`: the recipe's).
#[derive(Clone, Debug, PartialEq)]
pub struct Plan {
    pub sources: Vec<Source>,
    pub point_source: Vec<usize>,
    pub point_mu: Vec<Option<f64>>,
    /// Per zone, the points it holds (a zone that holds none changes nothing: a warning).
    pub zone_points: Vec<usize>,
}

/// SplitMix64: the seeded, platform-stable hash behind the draws.
pub fn splitmix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The seed of a per-point packing: a function of the base seed and the point's *global*
/// index only, so that a subset of the points (an MPI rank's) gets the serial run's packings.
pub fn point_seed(base: u64, point: usize) -> u64 {
    splitmix(base ^ splitmix(point as u64 ^ 0xD1B5_4A32_D192_ED03))
}

/// The pool packing that point `point` draws.
pub fn pool_pick(seed: u64, point: usize, size: usize) -> usize {
    (splitmix(seed ^ splitmix(point as u64)) % size as u64) as usize
}

/// The plan for Gauss points `points` (their global indices) at reference positions `x`.
/// `base` is the source of "same" (a given packing, or the recipe's seed); pools prepare
/// `size` packings from seeds derived from `seed0` (the recipe's seed), or use the given ones
/// (`given_pool` of them); zones are checked in order, the first containing a point wins.
pub fn plan(
    assign: &Assign,
    base: Source,
    seed0: u64,
    given_pool: Option<usize>,
    zones: &[(Region, Option<f64>, Option<Source>)],
    points: &[usize],
    x: &[[f64; 2]],
) -> Result<Plan> {
    if points.len() != x.len() {
        return Err(Error::Runtime(format!("{} points but {} positions", points.len(), x.len())));
    }
    let mut sources: Vec<Source> = Vec::new();
    let index = |s: Source, sources: &mut Vec<Source>| match sources.iter().position(|t| *t == s) {
        Some(k) => k,
        None => {
            sources.push(s);
            sources.len() - 1
        }
    };
    let mut point_source = Vec::with_capacity(points.len());
    for &g in points {
        let s = match assign {
            Assign::Same => base.clone(),
            Assign::Pool { size, seed } => {
                if *size == 0 {
                    return Err(Error::input("(material)", "rev.assign.pool.size", 0, "must be >= 1"));
                }
                let k = pool_pick(*seed, g, *size);
                match given_pool {
                    Some(_) => Source::Given(k),
                    None => Source::Seed(point_seed(seed0, k)),
                }
            }
            Assign::PerPoint => Source::Seed(point_seed(seed0, g)),
        };
        point_source.push(index(s, &mut sources));
    }
    let mut point_mu = vec![None; points.len()];
    let mut zone_points = vec![0; zones.len()];
    for (k, xk) in x.iter().enumerate() {
        if let Some(z) = zones.iter().position(|(r, _, _)| r.contains(*xk)) {
            let (_, mu, src) = &zones[z];
            zone_points[z] += 1;
            point_mu[k] = *mu;
            if let Some(s) = src {
                point_source[k] = index(s.clone(), &mut sources);
            }
        }
    }
    Ok(Plan { sources, point_source, point_mu, zone_points })
}

#[cfg(test)]
mod tests {
    use super::*;
    #[test]
    fn a_subset_gets_the_serial_runs_assignment() {
        let x: Vec<[f64; 2]> = (0..20).map(|i| [i as f64, 0.0]).collect();
        let all: Vec<usize> = (0..20).collect();
        for assign in [Assign::PerPoint, Assign::Pool { size: 3, seed: 9 }] {
            let full = plan(&assign, Source::Seed(1), 1, None, &[], &all, &x).unwrap();
            let sub = plan(&assign, Source::Seed(1), 1, None, &[], &all[10..], &x[10..]).unwrap();
            for k in 0..10 {
                assert_eq!(sub.sources[sub.point_source[k]], full.sources[full.point_source[10 + k]]);
            }
        }
        let pool = plan(&Assign::Pool { size: 3, seed: 9 }, Source::Seed(1), 1, None, &[], &all, &x).unwrap();
        assert!(pool.sources.len() <= 3 && pool.sources.len() >= 2);
    }
    #[test]
    fn zones_override_friction_and_packing() {
        let x = [[0.0, 0.0], [1.0, 1.0], [0.1, 0.0]];
        let zones = [(Region::Disc { center: [0.0, 0.0], radius: 0.2 }, Some(0.3), Some(Source::Seed(77)))];
        let p = plan(&Assign::Same, Source::Given(0), 1, None, &zones, &[0, 1, 2], &x).unwrap();
        assert_eq!(p.point_mu, vec![Some(0.3), None, Some(0.3)]);
        assert_eq!(p.sources, vec![Source::Given(0), Source::Seed(77)]);
        assert_eq!(p.point_source, vec![1, 0, 1]);
        assert_eq!(p.zone_points, vec![2]);
    }
}
