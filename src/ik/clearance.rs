//! Arm-to-arm clearance: each arm is a chain of disks of known radius, and every
//! pair of disks of the two arms must stay (r1 + r2 + margin) apart.

use crate::kinematics::{Disk, DiskIndex};
use crate::math::Vec3;

/// A pair of disks close enough to be linearised in the next step.
#[derive(Debug, Clone, Copy)]
pub(super) struct Pair {
    /// Index of the solved arm that owns `disk_a`.
    pub a: usize,
    pub disk_a: DiskIndex,
    /// Index of the solved arm that owns `disk_b`, `None` for a fixed obstacle arm.
    pub b: Option<usize>,
    pub disk_b: DiskIndex,
    /// Unit vector from disk b's centre to disk a's.
    pub normal: Vec3,
    /// Distance beyond (r1 + r2 + margin), mm; negative is a violation.
    pub gap: f64,
}

fn gap(a: &Disk, b: &Disk, margin: f64) -> (f64, Vec3) {
    let d = a.centre() - b.centre();
    let distance = d.norm();
    let normal = if distance > 0.0 { d / distance } else { Vec3::z() };
    (distance - a.radius - b.radius - margin, normal)
}

/// For each disk of arm a, its nearest disk of arm b, if within `activation` of
/// the margin; the `most` tightest of those.
pub(super) fn closest_pairs(
    (a, disks_a): (usize, &[Disk]),
    (b, disks_b): (Option<usize>, &[Disk]),
    margin: f64,
    activation: f64,
    most: usize,
) -> Vec<Pair> {
    let mut pairs: Vec<Pair> = disks_a
        .iter()
        .filter_map(|da| {
            disks_b
                .iter()
                .map(|db| (gap(da, db, margin), db.index))
                .min_by(|x, y| x.0.0.total_cmp(&y.0.0))
                .filter(|((g, _), _)| *g < activation)
                .map(|((g, normal), disk_b)| Pair { a, disk_a: da.index, b, disk_b, normal, gap: g })
        })
        .collect();
    pairs.sort_by(|x, y| x.gap.total_cmp(&y.gap));
    pairs.truncate(most);
    pairs
}

/// The tightest pair of two chains: (gap beyond the margin, surface distance d - r1 - r2).
pub(super) fn tightest(disks_a: &[Disk], disks_b: &[Disk], margin: f64) -> (f64, f64) {
    let mut least = f64::INFINITY;
    for da in disks_a {
        for db in disks_b {
            least = least.min(gap(da, db, margin).0);
        }
    }
    (least, least + margin)
}
