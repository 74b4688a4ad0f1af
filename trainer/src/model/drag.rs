//! Fluid drag on slender bodies: the swimmer's external force law (docs/tasks.md, "Swimmer").
//!
//! Each slender link (a cylinder of length `L` and diameter `d`) is cut into `K` equal segments,
//! and each segment feels the quadratic drag of its midpoint's velocity relative to the water
//! (resistive-force theory at high Reynolds number), split into the link's axial and normal
//! directions with their own coefficients:
//!
//! ```text
//! u   = ṗ − w                                    (midpoint velocity relative to the current w)
//! F   = −½ ρ [ C_t A_t ‖u_t‖ₛ u_t e + C_n A_n ‖u_n‖ₛ u_n n ]
//! A_n = d L / K      (projected area, cross flow)     C_n = 1.2  (circular cylinder, Re 10⁴–10⁵)
//! A_t = π d L / K    (wetted area, axial flow)         C_t = 0.0054 (laminar skin friction, Re_L ≈ 6·10⁴)
//! ‖x‖ₛ = √(x² + v_s²)                               (smoothed |x|, v_s = 1 mm/s)
//! ```
//!
//! The normal drag is about 70 times the axial drag at the same speed: that anisotropy is what
//! turns an undulation into forward thrust. `‖·‖ₛ` keeps the force infinitely differentiable
//! (|x|·x has a jump in its second derivative at zero, which the optimizer's exact Hessian would
//! see); it changes the force by less than `v_s²/(2u²)` relative at speed `u`. The force is a
//! function of position and velocity only and is written over [`Scalar`], so its derivatives
//! (and the swimmer's inverse-dynamics derivatives) are exact with dual numbers.

use super::scalar::Scalar;

/// Density of water (kg/m³) at about 20 °C.
pub const WATER_DENSITY: f64 = msgs::robots::SWIMMER.density;

/// The drag law of one slender link (every segment of it).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SlenderDrag {
    /// Fluid density ρ (kg/m³).
    pub density: f64,
    /// Link length `L` (m).
    pub length: f64,
    /// Link diameter `d` (m).
    pub diameter: f64,
    /// Normal (cross-flow) drag coefficient `C_n` on the projected area.
    pub normal_coefficient: f64,
    /// Axial (skin-friction) coefficient `C_t` on the wetted area.
    pub axial_coefficient: f64,
    /// Segments per link `K`.
    pub segments: usize,
    /// Smoothing speed `v_s` of `‖x‖ₛ = √(x² + v_s²)` (m/s).
    pub smoothing_speed: f64,
}

impl SlenderDrag {
    /// Water, the coefficients of the module documentation, four segments (the shipped
    /// swimmer's, `msgs::robots::SWIMMER`, which sim_node's rapier swimmer reads too).
    pub fn water(length: f64, diameter: f64) -> Self {
        let n = msgs::robots::SWIMMER;
        SlenderDrag {
            density: n.density,
            length,
            diameter,
            normal_coefficient: n.normal_coefficient,
            axial_coefficient: n.axial_coefficient,
            segments: n.segments,
            smoothing_speed: n.smoothing_speed,
        }
    }

    /// `½ ρ C_n A_n` of one segment (kg/m): the normal force is this times `‖u_n‖ₛ u_n`.
    pub fn normal_factor(&self) -> f64 {
        0.5 * self.density * self.normal_coefficient * self.diameter * self.segment_length()
    }

    /// `½ ρ C_t A_t` of one segment (kg/m).
    pub fn axial_factor(&self) -> f64 {
        0.5 * self.density
            * self.axial_coefficient
            * std::f64::consts::PI
            * self.diameter
            * self.segment_length()
    }

    pub fn segment_length(&self) -> f64 {
        self.length / self.segments as f64
    }

    /// Offsets of the segment midpoints along the link axis, from the link's centre (m).
    pub fn midpoints(&self) -> impl Iterator<Item = f64> + '_ {
        let k = self.segments as f64;
        (0..self.segments).map(move |j| ((j as f64 + 0.5) / k - 0.5) * self.length)
    }

    /// The force (world frame, N) on one segment whose link axis is `e = (cos α, sin α)` and
    /// whose midpoint moves at `pdot`, in water flowing at `current`.
    #[inline]
    pub fn segment_force<S: Scalar>(&self, e: [S; 2], pdot: [S; 2], current: [f64; 2]) -> [S; 2] {
        let u = [pdot[0] - current[0], pdot[1] - current[1]];
        let n = [-e[1], e[0]];
        let ut = u[0] * e[0] + u[1] * e[1];
        let un = u[0] * n[0] + u[1] * n[1];
        let vs2 = self.smoothing_speed * self.smoothing_speed;
        let ft = -(ut * (ut * ut + vs2).sqrt()) * self.axial_factor();
        let fnorm = -(un * (un * un + vs2).sqrt()) * self.normal_factor();
        [ft * e[0] + fnorm * n[0], ft * e[1] + fnorm * n[1]]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The force on one segment against the formula evaluated by hand (numbers written out).
    #[test]
    fn segment_force_matches_a_hand_calculation() {
        // L = 0.3 m, d = 0.05 m, K = 4: segment 0.075 m long.
        let drag = SlenderDrag::water(0.3, 0.05);
        // ½·1000·1.2·0.05·0.075 = 2.25 kg/m; ½·1000·0.0054·π·0.05·0.075 = 0.0318086 kg/m.
        assert!((drag.normal_factor() - 2.25).abs() < 1e-12);
        assert!((drag.axial_factor() - 0.031808625617596).abs() < 1e-12);
        // Link along +x, segment moving at (0.2, −0.1) m/s in water at rest: u_t = 0.2,
        // u_n = −0.1. F_t = −0.0318086·0.2·√(0.04 + 1e-6) = −0.00127235 N,
        // F_n = −2.25·(−0.1)·√(0.01 + 1e-6) = +0.0225011 N.
        let f = drag.segment_force::<f64>([1.0, 0.0], [0.2, -0.1], [0.0, 0.0]);
        assert!((f[0] - (-0.0318086256176 * 0.2 * (0.040001_f64).sqrt())).abs() < 1e-12);
        assert!((f[0] + 0.001272353).abs() < 1e-8, "{}", f[0]);
        assert!((f[1] - 0.022501125).abs() < 1e-8, "{}", f[1]);
        // A link at 90° (axis +y) held still in a current of (−0.1, 0): relative velocity
        // (0.1, 0) is normal to the axis (n = (−1, 0), u_n = −0.1): force −2.25·(−0.1)·0.1·n
        // = 0.0225·(−1, 0), i.e. the current pushes it along −x, with the flow.
        let f = drag.segment_force::<f64>([0.0, 1.0], [0.0, 0.0], [-0.1, 0.0]);
        assert!((f[0] + 2.25 * 0.1 * (0.01_f64 + 1e-6).sqrt()).abs() < 1e-12);
        assert!(f[1].abs() < 1e-15);
        // The anisotropy the swimmer lives on: the same speed costs ≈ 70× more across the link.
        let across = drag.segment_force::<f64>([1.0, 0.0], [0.0, 0.3], [0.0, 0.0])[1].abs();
        let along = drag.segment_force::<f64>([1.0, 0.0], [0.3, 0.0], [0.0, 0.0])[0].abs();
        assert!((across / along - 2.25 / 0.0318086256176).abs() < 1e-6);
        assert!(across / along > 60.0);
    }

    #[test]
    fn midpoints_are_centred_segment_centres() {
        let drag = SlenderDrag::water(0.3, 0.05);
        let m: Vec<f64> = drag.midpoints().collect();
        let want = [-0.1125, -0.0375, 0.0375, 0.1125];
        for (a, b) in m.iter().zip(want) {
            assert!((a - b).abs() < 1e-15);
        }
    }
}
