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

/// A section's disks, bounded: every disk of a section lies within half its
/// length (along the backbone, so also in space) of its middle disk.
struct Bound {
    /// The section's disks, as a range of the chain's.
    range: std::ops::Range<usize>,
    centre: Vec3,
    radius: f64,
}

/// The disks of a chain grouped by section, each group with its bounding sphere.
fn bounds(disks: &[Disk]) -> Vec<Bound> {
    let mut out = Vec::new();
    let mut start = 0;
    while start < disks.len() {
        let section = disks[start].index.section;
        let end = disks[start..].iter().position(|d| d.index.section != section).map_or(disks.len(), |k| start + k);
        let group = &disks[start..end];
        let middle = group[group.len() / 2].centre().coords;
        let radius = group.iter().map(|d| (d.centre().coords - middle).norm() + d.radius).fold(0.0, f64::max);
        out.push(Bound { range: start..end, centre: middle, radius });
        start = end;
    }
    out
}

/// Every pair of disks (as indices) that may lie within `reach` of the margin,
/// section pair by section pair, skipping sections whose bounding spheres are farther.
fn near_pairs(a: &[Disk], b: &[Disk], margin: f64, reach: f64) -> Vec<(usize, usize)> {
    let (ba, bb) = (bounds(a), bounds(b));
    let mut out = Vec::new();
    for sa in &ba {
        for sb in &bb {
            if (sa.centre - sb.centre).norm() - sa.radius - sb.radius - margin > reach {
                continue;
            }
            for ia in sa.range.clone() {
                out.extend(sb.range.clone().map(|ib| (ia, ib)));
            }
        }
    }
    out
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
    let mut nearest: Vec<Option<Pair>> = vec![None; disks_a.len()];
    for (ia, ib) in near_pairs(disks_a, disks_b, margin, activation) {
        let (g, normal) = gap(&disks_a[ia], &disks_b[ib], margin);
        if g < activation && nearest[ia].is_none_or(|p| g < p.gap) {
            let (disk_a, disk_b) = (disks_a[ia].index, disks_b[ib].index);
            nearest[ia] = Some(Pair { a, disk_a, b, disk_b, normal, gap: g });
        }
    }
    let mut pairs: Vec<Pair> = nearest.into_iter().flatten().collect();
    pairs.sort_by(|x, y| x.gap.total_cmp(&y.gap));
    pairs.truncate(most);
    pairs
}

/// The tightest pair of two chains: (gap beyond the margin, surface distance
/// d - r1 - r2). Pairs farther than `beyond` past the margin are not looked at,
/// so a result above `beyond` only says "clear by at least that".
pub(super) fn tightest(disks_a: &[Disk], disks_b: &[Disk], margin: f64, beyond: f64) -> (f64, f64) {
    let least = near_pairs(disks_a, disks_b, margin, beyond)
        .into_iter()
        .map(|(ia, ib)| gap(&disks_a[ia], &disks_b[ib], margin).0)
        .fold(f64::INFINITY, f64::min)
        .min(beyond);
    (least, least + margin)
}
