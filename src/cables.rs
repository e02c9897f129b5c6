//! Cable lengths (seed eqs. 5-7, with the routing the paper leaves out) and their Jacobian.
//!
//! Across one segment a cable's chord is |t + R(s + p) - b| (seed eq. 5) with
//! t = s = (0, 0, d/2) and p = b = r (cos beta, sin beta, 0). In the bending plane
//! this is exactly d cos(a/2) - 2 r cos(beta - phi) sin(a/2) for a segment bend a,
//! so across a whole section of n segments (y = theta / (2n), L = n d):
//!
//!   Lambda = L cos y - r sinc(y) (u cos beta + v sin beta).
//!
//! A cable that ends at section k threads every section from the base to k, so its
//! length is the sum of its Lambda over all of them. (Seed eq. 7 keeps only section
//! k's own chords, which misses the coupling: the outer sections' cables change
//! length when the inner sections bend.)
//!
//! Valid while the chord stays positive, which profile validation guarantees up to
//! each section's bending limit.

use crate::math::{sinc, sinc_slope_over_z};
use crate::profile::{Arm, Cable, Section};
use crate::shape::{ArmShape, CABLES, DOF, SECTIONS};
use nalgebra::{SMatrix, SVector, Vector2};

pub type CableLengths = SVector<f64, CABLES>;
/// d(cable lengths)/d(shape): one row per cable, one column per (u1, v1, u2, v2, u3, v3).
pub type CableJacobian = SMatrix<f64, CABLES, DOF>;

/// The per-section factors of Lambda: (L cos y, sinc y) with y = theta / (2n).
fn crossing_terms(section: &Section, uv: Vector2<f64>) -> (f64, f64) {
    let y = uv.norm() / (2.0 * f64::from(section.segments));
    (section.length * y.cos(), sinc(y))
}

/// Lambda: the cable's length across one whole section (its n chords), mm.
pub fn section_crossing(section: &Section, uv: Vector2<f64>, cable: &Cable) -> f64 {
    let (backbone, sy) = crossing_terms(section, uv);
    backbone - cable.radius * sy * uv.dot(&cable.direction)
}

/// d(Lambda)/du, d(Lambda)/dv.
fn section_crossing_slope(section: &Section, uv: Vector2<f64>, cable: &Cable) -> Vector2<f64> {
    let n = f64::from(section.segments);
    let y = uv.norm() / (2.0 * n);
    let k = 1.0 / (4.0 * n * n);
    let sy = sinc(y);
    let lever = uv.dot(&cable.direction);
    // d(cos y)/du = -u sinc(y)/(4n^2); d(sinc y)/du = u (sinc'(y)/y)/(4n^2); likewise v.
    let radial = -section.length * sy * k - cable.radius * lever * sinc_slope_over_z(y) * k;
    uv * radial - cable.direction * (cable.radius * sy)
}

/// The nine cable lengths, mm, in the arm's cable order.
pub fn cable_lengths(arm: &Arm, shape: &ArmShape) -> CableLengths {
    // The trigonometry depends on the section only; each cable adds its lever arm.
    let terms: [(f64, f64, Vector2<f64>); SECTIONS] = std::array::from_fn(|i| {
        let uv = shape.uv(i);
        let (backbone, sy) = crossing_terms(&arm.sections[i], uv);
        (backbone, sy, uv)
    });
    CableLengths::from_fn(|c, _| {
        let cable = &arm.cables[c];
        terms[..=cable.section]
            .iter()
            .map(|(backbone, sy, uv)| backbone - cable.radius * sy * uv.dot(&cable.direction))
            .sum()
    })
}

/// The cable lengths of the straight arm, mm: each cable's sections' lengths.
pub fn straight_lengths(arm: &Arm) -> CableLengths {
    CableLengths::from_fn(|c, _| (0..=arm.cables[c].section).map(|i| arm.sections[i].length).sum())
}

/// The analytic cable Jacobian; block lower triangular, since a cable only feels
/// the sections it threads.
pub fn cable_jacobian(arm: &Arm, shape: &ArmShape) -> CableJacobian {
    let mut jacobian = CableJacobian::zeros();
    for (c, cable) in arm.cables.iter().enumerate() {
        for i in 0..=cable.section {
            let slope = section_crossing_slope(&arm.sections[i], shape.uv(i), cable);
            jacobian[(c, 2 * i)] = slope.x;
            jacobian[(c, 2 * i + 1)] = slope.y;
        }
    }
    jacobian
}

/// The shape whose cable lengths best match `lengths` (least squares over the
/// nine cables), found by damped Gauss-Newton from `guess`: the forward
/// kinematics of measured cables, for the pose the motors actually hold. Returns
/// the shape and the RMS cable residual, mm (large when the cables disagree with
/// any constant-curvature shape: slack, a slipped drum, a bad encoder).
pub fn shape_from_lengths(arm: &Arm, lengths: &CableLengths, guess: &ArmShape) -> (ArmShape, f64) {
    let mut shape = *guess;
    let mut residual = lengths - cable_lengths(arm, &shape);
    for _ in 0..30 {
        let jacobian = cable_jacobian(arm, &shape);
        // A little damping keeps the straight arm (where the sinc terms are flat) solvable.
        let normal = jacobian.transpose() * jacobian + nalgebra::SMatrix::<f64, DOF, DOF>::identity() * 1e-9;
        let Some(step) = normal.cholesky().map(|c| c.solve(&(jacobian.transpose() * residual))) else { break };
        let trial = ArmShape(shape.0 + step);
        let trial_residual = lengths - cable_lengths(arm, &trial);
        if trial_residual.norm() > residual.norm() {
            break;
        }
        shape = trial;
        residual = trial_residual;
        if step.norm() < 1e-13 {
            break;
        }
    }
    (shape, residual.norm() / (CABLES as f64).sqrt())
}
