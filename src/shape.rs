//! The shape of one arm: per section the bending vector (u, v) = theta (cos phi, sin phi).
//!
//! theta is the section's bending angle, phi the direction it bends in, in the
//! section's base xy plane. phi is undefined when the section is straight and
//! leaps by 180 degrees as it passes through straight; (u, v) moves smoothly, so it
//! is what the model and the solver work in. theta and phi are derived for display.

use nalgebra::{Vector2, Vector6};
use std::f64::consts::PI;

/// Sections per arm, listed base to tip.
pub const SECTIONS: usize = 3;
/// Cables per section.
pub const CABLES_PER_SECTION: usize = 3;
/// Cables per arm: three per section, the base section's first.
pub const CABLES: usize = SECTIONS * CABLES_PER_SECTION;
/// Shape coordinates per arm: (u, v) of each section.
pub const DOF: usize = 2 * SECTIONS;

/// Section names for messages and display, base to tip.
pub const SECTION_NAMES: [&str; SECTIONS] = ["base", "middle", "tip"];

/// An arm's shape: (u1, v1, u2, v2, u3, v3) in radians, base section first.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ArmShape(pub Vector6<f64>);

impl ArmShape {
    /// The straight arm.
    pub fn straight() -> Self {
        Self(Vector6::zeros())
    }

    /// From (theta, phi) per section, in radians.
    pub fn from_theta_phi(angles: [(f64, f64); SECTIONS]) -> Self {
        let mut q = Vector6::zeros();
        for (i, (theta, phi)) in angles.into_iter().enumerate() {
            q[2 * i] = theta * phi.cos();
            q[2 * i + 1] = theta * phi.sin();
        }
        Self(q)
    }

    /// The bending vector (u, v) of section `i` (0 = base).
    pub fn uv(&self, i: usize) -> Vector2<f64> {
        Vector2::new(self.0[2 * i], self.0[2 * i + 1])
    }

    /// Bending angle of section `i`, in [0, inf).
    pub fn theta(&self, i: usize) -> f64 {
        self.uv(i).norm()
    }

    /// Phase angle of section `i` in (-pi, pi]; 0 for a straight section.
    pub fn phi(&self, i: usize) -> f64 {
        let uv = self.uv(i);
        if uv.norm_squared() == 0.0 {
            return 0.0;
        }
        // atan2 gives -pi for v = -0.0 and near-pi rounding below; keep (-pi, pi].
        let phi = uv.y.atan2(uv.x);
        if phi <= -PI + 1e-12 { phi + 2.0 * PI } else { phi }
    }

    /// Phase angle of section `i` unwrapped against `previous`, so that a readout
    /// never jumps by a whole turn. A straight section keeps the previous value.
    pub fn phi_unwrapped(&self, i: usize, previous: f64) -> f64 {
        if self.theta(i) == 0.0 {
            return previous;
        }
        unwrap_angle(self.phi(i), previous)
    }

    /// (theta, phi) of every section, in radians.
    pub fn theta_phi(&self) -> [(f64, f64); SECTIONS] {
        std::array::from_fn(|i| (self.theta(i), self.phi(i)))
    }
}

/// The angle congruent to `angle` (mod 2 pi) that is nearest to `reference`.
pub fn unwrap_angle(angle: f64, reference: f64) -> f64 {
    let turns = ((reference - angle) / (2.0 * PI)).round();
    angle + turns * 2.0 * PI
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    #[test]
    fn theta_phi_round_trip() {
        let angles = [(0.3, 2.5), (1.2, -0.4), (0.01, 3.0)];
        let shape = ArmShape::from_theta_phi(angles);
        for (i, (theta, phi)) in angles.into_iter().enumerate() {
            assert_relative_eq!(shape.theta(i), theta, epsilon = 1e-15);
            assert_relative_eq!(shape.phi(i), phi, epsilon = 1e-14);
        }
    }

    #[test]
    fn straight_section_has_zero_phi_and_keeps_the_previous_readout() {
        let shape = ArmShape::straight();
        assert_eq!(shape.phi(1), 0.0);
        assert_eq!(shape.phi_unwrapped(1, 7.0), 7.0);
    }

    #[test]
    fn unwrapping_never_jumps_a_whole_turn() {
        // Crossing the -pi/pi seam: from 179 degrees to -179 reads as 181.
        let a = (-179.0f64).to_radians();
        let unwrapped = unwrap_angle(a, 179f64.to_radians());
        assert_relative_eq!(unwrapped.to_degrees(), 181.0, epsilon = 1e-9);
        // Many turns away.
        assert_relative_eq!(unwrap_angle(0.1, 20.0 * PI + 0.05), 20.0 * PI + 0.1, epsilon = 1e-9);
    }
}
