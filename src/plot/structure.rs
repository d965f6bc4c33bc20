//! Two measures of an archive's latent geometry, for the thesis's readings of its latent
//! plots (`docs/results.md`, claims C3, C16, C17 and C35), each a number where the thesis
//! looked at a picture.
//!
//! - [`density_correspondence`] (C3, "the density of controllers in the latent space
//!   inversely translates to the density in ground truth space"): each member's local
//!   spacing, the mean distance to its [`DENSITY_NEIGHBOURS`] nearest other members, in the
//!   latent plane and in the ground-truth plane, and Spearman's rank correlation ρ of the
//!   two over the members. ρ near 1: a member in a crowded part of one space is in a crowded
//!   part of the other (density kept); near −1: crowded in one where sparse in the other
//!   (density inverted); near 0: unrelated. Mean distance to k neighbours rather than the
//!   nearest one: the novelty threshold makes every latent nearest-neighbour distance at
//!   least l, which flattens the nearest one's ranks.
//! - [`empty_centre`] (C16, C17, C35, "a donut"): the largest disc around the latent codes'
//!   centroid that holds no code, its radius over the codes' extent (the farthest code from
//!   the centroid). A filled disc gives a ratio of about one spacing over its radius; a ring
//!   of inner radius r and outer R gives r / R.

use std::fmt;
use std::path::Path;

use anyhow::Result;

use super::analyse::{neighbour_spacings, shuffle_test};
use super::run_dir::Archive;
use crate::UsageError;

/// Neighbours whose mean distance is a member's local spacing in [`density_correspondence`].
pub const DENSITY_NEIGHBOURS: usize = 5;

/// The result of [`density_correspondence`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DensityCorrespondence {
    /// Spearman's ρ between the members' latent and ground-truth spacings.
    pub rho: f64,
    /// Members measured.
    pub members: usize,
    /// Neighbours averaged per member.
    pub neighbours: usize,
}

impl fmt::Display for DensityCorrespondence {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let reading = if self.rho <= -0.3 {
            "inverted: crowded in one space where sparse in the other"
        } else if self.rho >= 0.3 {
            "kept: crowded in both spaces alike"
        } else {
            "unrelated"
        };
        write!(
            f,
            "density correspondence: Spearman rho {:.3} between each member's mean distance to its {} nearest neighbours in the latent and in the ground-truth plane ({} members): density {reading}",
            self.rho, self.neighbours, self.members
        )
    }
}

/// Ranks from 1, ties sharing the mean of their ranks.
fn ranks(values: &[f64]) -> Vec<f64> {
    let mut order: Vec<usize> = (0..values.len()).collect();
    order.sort_by(|&a, &b| values[a].total_cmp(&values[b]));
    let mut out = vec![0.0; values.len()];
    let mut start = 0;
    while start < order.len() {
        let mut end = start + 1;
        while end < order.len() && values[order[end]] == values[order[start]] {
            end += 1;
        }
        let mean = (start + end + 1) as f64 / 2.0;
        for &i in &order[start..end] {
            out[i] = mean;
        }
        start = end;
    }
    out
}

/// Spearman's rank correlation: Pearson's correlation of the ranks (ties averaged). NaN
/// when either side is constant.
pub fn spearman(a: &[f64], b: &[f64]) -> f64 {
    let (ra, rb) = (ranks(a), ranks(b));
    let n = ra.len() as f64;
    let (ma, mb) = (ra.iter().sum::<f64>() / n, rb.iter().sum::<f64>() / n);
    let (mut cov, mut va, mut vb) = (0.0, 0.0, 0.0);
    for (x, y) in ra.iter().zip(&rb) {
        cov += (x - ma) * (y - mb);
        va += (x - ma) * (x - ma);
        vb += (y - mb) * (y - mb);
    }
    cov / (va * vb).sqrt()
}

/// [`DensityCorrespondence`] of members whose latent codes are `latent` and ground truths
/// `truth` (in the same order), over `k` neighbours; needs more than `k` members.
pub fn density_correspondence(
    latent: &[[f64; 2]],
    truth: &[[f64; 2]],
    k: usize,
) -> Result<DensityCorrespondence> {
    assert_eq!(latent.len(), truth.len(), "one ground truth per code");
    if k == 0 || latent.len() <= k {
        return Err(UsageError(format!(
            "density correspondence needs more members than neighbours ({k}); the archive has {}",
            latent.len()
        ))
        .into());
    }
    Ok(DensityCorrespondence {
        rho: spearman(
            &neighbour_spacings(latent, k),
            &neighbour_spacings(truth, k),
        ),
        members: latent.len(),
        neighbours: k,
    })
}

/// The largest code-free disc around the codes' centroid (see [`empty_centre`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EmptyCentre {
    pub centroid: [f64; 2],
    /// Distance from the centroid to the nearest code: no code lies closer.
    pub radius: f64,
    /// Distance from the centroid to the farthest code.
    pub extent: f64,
}

impl EmptyCentre {
    /// `radius / extent`: 0 for a code at the centroid, towards 1 for a thin ring.
    pub fn ratio(&self) -> f64 {
        self.radius / self.extent
    }

    /// Whether `p` lies inside the empty disc.
    pub fn contains(&self, p: [f64; 2]) -> bool {
        distance(p, self.centroid) < self.radius
    }
}

fn distance(a: [f64; 2], b: [f64; 2]) -> f64 {
    (a[0] - b[0]).hypot(a[1] - b[1])
}

/// The [`EmptyCentre`] of `codes`; `None` with fewer than 2 distinct codes.
pub fn empty_centre(codes: &[[f64; 2]]) -> Option<EmptyCentre> {
    let n = codes.len() as f64;
    let centroid = [
        codes.iter().map(|c| c[0]).sum::<f64>() / n,
        codes.iter().map(|c| c[1]).sum::<f64>() / n,
    ];
    let d = codes.iter().map(|&c| distance(c, centroid));
    let radius = d.clone().fold(f64::INFINITY, f64::min);
    let extent = d.fold(0.0, f64::max);
    (extent > 0.0).then_some(EmptyCentre {
        centroid,
        radius,
        extent,
    })
}

/// What `aurora analyse donut` reports: the archive's empty centre and where the shuffle
/// test's time-shuffled copies land.
#[derive(Clone, Debug, PartialEq)]
pub struct Donut {
    pub centre: EmptyCentre,
    /// Shuffled copies encoded, and how many of them land inside the empty disc.
    pub shuffled: usize,
    pub shuffled_inside: usize,
    /// The archive's median nearest-neighbour spacing in the latent plane: a radius of one
    /// spacing or so is no hole.
    pub spacing: f64,
}

impl fmt::Display for Donut {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let c = &self.centre;
        write!(
            f,
            "empty centre: no code within {:.4} of the codes' centroid ({:.4}, {:.4}), {:.3} of their extent {:.4} and {:.1} x the archive's median nearest-neighbour spacing {:.4}; {} of {} time-shuffled copies land inside it",
            c.radius,
            c.centroid[0],
            c.centroid[1],
            c.ratio(),
            c.extent,
            c.radius / self.spacing,
            self.spacing,
            self.shuffled_inside,
            self.shuffled
        )
    }
}

/// `aurora analyse density DIR`: [`density_correspondence`] of `archive.csv`.
pub fn density_of_run(dir: &Path) -> Result<DensityCorrespondence> {
    let archive = Archive::read(&dir.join("archive.csv"), true)?;
    density_correspondence(
        &archive.descriptor,
        &archive.ground_truth,
        DENSITY_NEIGHBOURS,
    )
}

/// `aurora analyse donut DIR`: the [`empty_centre`] of `archive.csv`'s codes, and the
/// shuffle test's ([`shuffle_test`], which also draws its figure) copies against it.
pub fn donut_of_run(dir: &Path, samples: usize, seed: u64) -> Result<Donut> {
    let test = shuffle_test(dir, samples, seed, None)?;
    let archive = Archive::read(&dir.join("archive.csv"), true)?;
    let centre = empty_centre(&archive.descriptor).ok_or_else(|| {
        UsageError(format!(
            "{}: the archive's codes are all one point; there is no centre to measure",
            dir.display()
        ))
    })?;
    Ok(Donut {
        centre,
        shuffled: test.pairs.len(),
        shuffled_inside: test
            .pairs
            .iter()
            .filter(|p| centre.contains(p.shuffled_descriptor))
            .count(),
        spacing: test.neighbour_distance,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::TAU;

    #[test]
    fn ranks_average_ties() {
        assert_eq!(ranks(&[3.0, 1.0, 3.0, 2.0]), vec![3.5, 1.0, 3.5, 2.0]);
        // Worked by hand: ranks (1,2,3,4) against (4,3,1,2): d² = 9+1+4+4 = 18, so
        // ρ = 1 − 6·18/(4·15) = −0.8.
        assert!((spearman(&[1.0, 2.0, 3.0, 4.0], &[4.0, 3.0, 1.0, 2.0]) + 0.8).abs() < 1e-12);
    }

    /// 400 points on a spiral whose radius r² grows with an evenly spaced r from 1 to 11,
    /// 0.7 rad apart: crowded near the centre, sparse far out.
    fn spiral_truth() -> Vec<[f64; 2]> {
        (0..400)
            .map(|i| {
                let r = 1.0 + i as f64 / 40.0;
                let a = i as f64 * 0.7;
                [r * r * a.cos(), r * r * a.sin()]
            })
            .collect()
    }

    #[test]
    fn a_similarity_keeps_density_and_an_inverting_map_inverts_it() {
        let truth = spiral_truth();
        // A rotation and scaling keeps every distance's rank: ρ = 1 exactly.
        let similar: Vec<[f64; 2]> = truth.iter().map(|p| [2.0 * p[1], -2.0 * p[0]]).collect();
        let kept = density_correspondence(&similar, &truth, 5).unwrap();
        assert!((kept.rho - 1.0).abs() < 1e-12, "{kept}");
        // The ground truth crowds near the centre (radius r² with r growing evenly); a
        // latent map that sends radius r² to 1/r² crowds the far points instead.
        let inverted: Vec<[f64; 2]> = truth
            .iter()
            .map(|p| {
                let s = p[0].hypot(p[1]);
                [p[0] / (s * s), p[1] / (s * s)]
            })
            .collect();
        let flipped = density_correspondence(&inverted, &truth, 5).unwrap();
        assert!(flipped.rho < -0.9, "{flipped}");
        assert!(flipped.to_string().contains("inverted"));
    }

    #[test]
    fn too_few_members_is_refused() {
        let p = [[0.0, 0.0]; 3];
        assert!(density_correspondence(&p, &p, 5).is_err());
    }

    #[test]
    fn a_ring_has_an_empty_centre_and_a_filled_disc_has_none() {
        // A ring: 360 codes at radius 0.5 to 1 around (3, -2); the centroid is the ring's
        // centre by symmetry, so the empty radius is 0.5 of the extent 1.
        let ring: Vec<[f64; 2]> = (0..360)
            .map(|i| {
                let (a, r) = (TAU * i as f64 / 60.0, 0.5 + (i / 60) as f64 * 0.1);
                [3.0 + r * a.cos(), -2.0 + r * a.sin()]
            })
            .collect();
        let c = empty_centre(&ring).unwrap();
        assert!((c.centroid[0] - 3.0).abs() < 1e-9 && (c.centroid[1] + 2.0).abs() < 1e-9);
        assert!((c.radius - 0.5).abs() < 1e-9 && (c.extent - 1.0).abs() < 1e-9);
        assert!((c.ratio() - 0.5).abs() < 1e-9);
        assert!(c.contains([3.2, -2.1]) && !c.contains([3.6, -2.0]));
        // A filled square grid, its centre point included: no hole.
        let grid: Vec<[f64; 2]> = (0..121)
            .map(|i| [(i % 11) as f64 - 5.0, (i / 11) as f64 - 5.0])
            .collect();
        let g = empty_centre(&grid).unwrap();
        assert_eq!(g.radius, 0.0);
        assert_eq!(g.ratio(), 0.0);
        assert!(empty_centre(&[[1.0, 1.0]; 4]).is_none());
    }
}
