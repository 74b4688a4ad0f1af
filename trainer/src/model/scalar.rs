//! The scalar type the dynamics are generic over.
//!
//! Everything in [`crate::model`] is written once for any `S: Scalar`. With `f64` it is the plain
//! model; with `num_dual` numbers (`Dual64`, `DualSVec64<N>`, `HyperDual64`) the same code yields
//! exact first (and second) derivatives, which is how the trajectory optimizer gets its Jacobians.

use num_dual::DualNum;

/// A real number, or a dual number built on `f64`.
pub trait Scalar: DualNum<Primitive = f64> + Copy + Send + Sync {
    /// A constant (all derivative parts zero).
    #[inline(always)]
    fn c(x: f64) -> Self {
        Self::from(x)
    }
    /// The real part.
    fn real(&self) -> f64;
}

impl<T> Scalar for T
where
    T: DualNum<Primitive = f64> + Copy + Send + Sync,
{
    #[inline(always)]
    fn real(&self) -> f64 {
        self.re()
    }
}

/// A 3-vector over `S`.
pub type V3<S> = [S; 3];
/// A row-major 3×3 matrix over `S`.
pub type M3<S> = [[S; 3]; 3];

#[inline(always)]
pub fn v_add<S: Scalar>(a: V3<S>, b: V3<S>) -> V3<S> {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}
#[inline(always)]
pub fn v_sub<S: Scalar>(a: V3<S>, b: V3<S>) -> V3<S> {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
#[inline(always)]
pub fn v_scale<S: Scalar>(a: V3<S>, s: S) -> V3<S> {
    [a[0] * s, a[1] * s, a[2] * s]
}
#[inline(always)]
pub fn v_cross<S: Scalar>(a: V3<S>, b: V3<S>) -> V3<S> {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}
#[inline(always)]
pub fn v_dot<S: Scalar>(a: V3<S>, b: V3<S>) -> S {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
#[inline(always)]
pub fn v_zero<S: Scalar>() -> V3<S> {
    [S::zero(), S::zero(), S::zero()]
}
/// Lifts a constant vector.
#[inline(always)]
pub fn v_c<S: Scalar>(a: [f64; 3]) -> V3<S> {
    [S::c(a[0]), S::c(a[1]), S::c(a[2])]
}
/// `m · a`.
#[inline(always)]
pub fn m_mul_v<S: Scalar>(m: &M3<S>, a: V3<S>) -> V3<S> {
    [v_dot(m[0], a), v_dot(m[1], a), v_dot(m[2], a)]
}
/// `mᵀ · a`.
#[inline(always)]
pub fn m_tmul_v<S: Scalar>(m: &M3<S>, a: V3<S>) -> V3<S> {
    [
        m[0][0] * a[0] + m[1][0] * a[1] + m[2][0] * a[2],
        m[0][1] * a[0] + m[1][1] * a[1] + m[2][1] * a[2],
        m[0][2] * a[0] + m[1][2] * a[1] + m[2][2] * a[2],
    ]
}
/// `a · b`.
#[inline(always)]
pub fn m_mul_m<S: Scalar>(a: &M3<S>, b: &M3<S>) -> M3<S> {
    let mut out = [[S::zero(); 3]; 3];
    for (i, row) in out.iter_mut().enumerate() {
        for (j, x) in row.iter_mut().enumerate() {
            *x = a[i][0] * b[0][j] + a[i][1] * b[1][j] + a[i][2] * b[2][j];
        }
    }
    out
}
/// `c · m` for a constant matrix `c`: real × dual products are cheaper than dual × dual.
#[inline(always)]
pub fn cm_mul_m<S: Scalar>(c: &[[f64; 3]; 3], m: &M3<S>) -> M3<S> {
    std::array::from_fn(|i| {
        std::array::from_fn(|j| m[0][j] * c[i][0] + m[1][j] * c[i][1] + m[2][j] * c[i][2])
    })
}
/// `c · a` for a constant matrix `c`.
#[inline(always)]
pub fn cm_mul_v<S: Scalar>(c: &[[f64; 3]; 3], a: V3<S>) -> V3<S> {
    std::array::from_fn(|i| a[0] * c[i][0] + a[1] * c[i][1] + a[2] * c[i][2])
}
/// `cᵀ · a` for a constant matrix `c`.
#[inline(always)]
pub fn cm_tmul_v<S: Scalar>(c: &[[f64; 3]; 3], a: V3<S>) -> V3<S> {
    std::array::from_fn(|i| a[0] * c[0][i] + a[1] * c[1][i] + a[2] * c[2][i])
}
/// `a × c` for a constant vector `c`.
#[inline(always)]
pub fn v_cross_c<S: Scalar>(a: V3<S>, c: [f64; 3]) -> V3<S> {
    [
        a[1] * c[2] - a[2] * c[1],
        a[2] * c[0] - a[0] * c[2],
        a[0] * c[1] - a[1] * c[0],
    ]
}
/// `c × a` for a constant vector `c`.
#[inline(always)]
pub fn c_cross_v<S: Scalar>(c: [f64; 3], a: V3<S>) -> V3<S> {
    [
        a[2] * c[1] - a[1] * c[2],
        a[0] * c[2] - a[2] * c[0],
        a[1] * c[0] - a[0] * c[1],
    ]
}
/// `c · a` for a constant vector `c`.
#[inline(always)]
pub fn c_dot_v<S: Scalar>(c: [f64; 3], a: V3<S>) -> S {
    a[0] * c[0] + a[1] * c[1] + a[2] * c[2]
}
/// `a · s` for a constant vector `c` scaled by `s`: `c s`.
#[inline(always)]
pub fn c_scale<S: Scalar>(c: [f64; 3], s: S) -> V3<S> {
    [s * c[0], s * c[1], s * c[2]]
}

/// Lifts a constant matrix.
#[inline(always)]
pub fn m_c<S: Scalar>(m: &[[f64; 3]; 3]) -> M3<S> {
    [v_c(m[0]), v_c(m[1]), v_c(m[2])]
}

/// Rotation by `angle` about the unit `axis` (Rodrigues).
#[inline]
pub fn axis_angle<S: Scalar>(axis: [f64; 3], angle: S) -> M3<S> {
    let (s, c) = angle.sin_cos();
    let t = S::one() - c;
    let [x, y, z] = axis;
    [
        [t * (x * x) + c, t * (x * y) - s * z, t * (x * z) + s * y],
        [t * (x * y) + s * z, t * (y * y) + c, t * (y * z) - s * x],
        [t * (x * z) - s * y, t * (y * z) + s * x, t * (z * z) + c],
    ]
}

/// The URDF `rpy` convention: fixed-axis roll about x, then pitch about y, then yaw about z,
/// that is `R = Rz(yaw) · Ry(pitch) · Rx(roll)`.
pub fn rpy_matrix(rpy: [f64; 3]) -> [[f64; 3]; 3] {
    let (sr, cr) = rpy[0].sin_cos();
    let (sp, cp) = rpy[1].sin_cos();
    let (sy, cy) = rpy[2].sin_cos();
    [
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ]
}

pub const IDENTITY3: [[f64; 3]; 3] = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn axis_angle_matches_rpy_for_principal_axes() {
        let a = 0.37;
        let rx: M3<f64> = axis_angle([1.0, 0.0, 0.0], a);
        let ry: M3<f64> = axis_angle([0.0, 1.0, 0.0], a);
        let rz: M3<f64> = axis_angle([0.0, 0.0, 1.0], a);
        for (r, rpy) in [
            (rx, [a, 0.0, 0.0]),
            (ry, [0.0, a, 0.0]),
            (rz, [0.0, 0.0, a]),
        ] {
            let m = rpy_matrix(rpy);
            for i in 0..3 {
                for j in 0..3 {
                    assert!((r[i][j] - m[i][j]).abs() < 1e-15);
                }
            }
        }
    }

    #[test]
    fn rpy_is_z_y_x_composition() {
        let rpy = [0.3, -0.7, 1.1];
        let rx: M3<f64> = axis_angle([1.0, 0.0, 0.0], rpy[0]);
        let ry: M3<f64> = axis_angle([0.0, 1.0, 0.0], rpy[1]);
        let rz: M3<f64> = axis_angle([0.0, 0.0, 1.0], rpy[2]);
        let want = m_mul_m(&rz, &m_mul_m(&ry, &rx));
        let got = rpy_matrix(rpy);
        for i in 0..3 {
            for j in 0..3 {
                assert!((want[i][j] - got[i][j]).abs() < 1e-15);
            }
        }
    }
}
