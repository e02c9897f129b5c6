//! Arm-to-arm clearance: each arm is a chain of disks of known radius ending in
//! its tool's body, and every pair of spheres of the two arms must stay
//! (r1 + r2 + margin) apart.

use crate::kinematics::{BodyPoint, Sphere};
use crate::math::Vec3;

/// A pair of body spheres close enough to be linearised in the next step.
#[derive(Debug, Clone, Copy)]
pub(super) struct Pair {
    /// Index of the solved arm that owns `point_a`.
    pub a: usize,
    pub point_a: BodyPoint,
    /// Index of the solved arm that owns `point_b`, `None` for a fixed obstacle arm.
    pub b: Option<usize>,
    pub point_b: BodyPoint,
    /// Unit vector from b's centre to a's.
    pub normal: Vec3,
    /// Distance beyond (r1 + r2 + margin), mm; negative is a violation.
    pub gap: f64,
}

fn gap(a: &Sphere, b: &Sphere, margin: f64) -> (f64, Vec3) {
    let d = a.centre - b.centre;
    let distance = d.norm();
    let normal = if distance > 0.0 { d / distance } else { Vec3::z() };
    (distance - a.radius - b.radius - margin, normal)
}

/// A section's spheres (or the tool's), bounded by one sphere about the middle one.
struct Bound {
    /// The group's spheres, as a range of the chain's.
    range: std::ops::Range<usize>,
    centre: Vec3,
    radius: f64,
}

/// The spheres of a chain grouped by section, each group with its bounding sphere.
fn bounds(spheres: &[Sphere]) -> Vec<Bound> {
    let mut out = Vec::new();
    let mut start = 0;
    while start < spheres.len() {
        let key = spheres[start].group;
        let end = spheres[start..].iter().position(|d| d.group != key).map_or(spheres.len(), |k| start + k);
        let group = &spheres[start..end];
        let middle = group[group.len() / 2].centre.coords;
        let radius = group.iter().map(|d| (d.centre.coords - middle).norm() + d.radius).fold(0.0, f64::max);
        out.push(Bound { range: start..end, centre: middle, radius });
        start = end;
    }
    out
}

/// Every pair of spheres (as indices) that may lie within `reach` of the margin,
/// group pair by group pair, skipping groups whose bounding spheres are farther.
fn near_pairs(a: &[Sphere], b: &[Sphere], margin: f64, reach: f64) -> Vec<(usize, usize)> {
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

/// For each sphere of arm a, its nearest sphere of arm b, if within `activation`
/// of the margin; the `most` tightest of those.
pub(super) fn closest_pairs(
    (a, disks_a): (usize, &[Sphere]),
    (b, disks_b): (Option<usize>, &[Sphere]),
    margin: f64,
    activation: f64,
    most: usize,
) -> Vec<Pair> {
    let mut nearest: Vec<Option<Pair>> = vec![None; disks_a.len()];
    for (ia, ib) in near_pairs(disks_a, disks_b, margin, activation) {
        let (g, normal) = gap(&disks_a[ia], &disks_b[ib], margin);
        if g < activation && nearest[ia].is_none_or(|p| g < p.gap) {
            let (point_a, point_b) = (disks_a[ia].point, disks_b[ib].point);
            nearest[ia] = Some(Pair { a, point_a, b, point_b, normal, gap: g });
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
pub(super) fn tightest(disks_a: &[Sphere], disks_b: &[Sphere], margin: f64, beyond: f64) -> (f64, f64) {
    let least = near_pairs(disks_a, disks_b, margin, beyond)
        .into_iter()
        .map(|(ia, ib)| gap(&disks_a[ia], &disks_b[ib], margin).0)
        .fold(f64::INFINITY, f64::min)
        .min(beyond);
    (least, least + margin)
}
