//! The dynamics: dual-number derivatives against finite differences, the mass matrix against
//! the inverse dynamics, and the 2-link arm against its textbook equations of motion.

use num_dual::Dual64;
use trainer::model::{load_urdf_str, Chain, Model};
use trainer::robots::{ARM_TASK_LINK, ARM_URDF};

fn arm() -> Chain {
    load_urdf_str(ARM_URDF, ARM_TASK_LINK).unwrap()
}

/// A 2-link arm in the vertical x–z plane (joint axes −y, so positive angles lift the links).
const L1: f64 = 0.6;
const LC1: f64 = 0.25;
const LC2: f64 = 0.2;
const M1: f64 = 1.3;
const M2: f64 = 0.9;
const I1: f64 = 0.05;
const I2: f64 = 0.03;
const B1: f64 = 0.07;
const B2: f64 = 0.02;

fn two_link() -> Chain {
    let xml = format!(
        r#"<robot name="two">
  <link name="base"/>
  <joint name="j1" type="continuous"><parent link="base"/><child link="l1"/>
    <axis xyz="0 -1 0"/><dynamics damping="{B1}"/></joint>
  <link name="l1"><inertial><origin xyz="{LC1} 0 0"/><mass value="{M1}"/>
    <inertia ixx="0.01" ixy="0" ixz="0" iyy="{I1}" iyz="0" izz="0.02"/></inertial></link>
  <joint name="j2" type="continuous"><parent link="l1"/><child link="l2"/>
    <origin xyz="{L1} 0 0"/><axis xyz="0 -1 0"/><dynamics damping="{B2}"/></joint>
  <link name="l2"><inertial><origin xyz="{LC2} 0 0"/><mass value="{M2}"/>
    <inertia ixx="0.01" ixy="0" ixz="0" iyy="{I2}" iyz="0" izz="0.02"/></inertial></link>
  <joint name="tipj" type="fixed"><parent link="l2"/><child link="tip"/><origin xyz="0.5 0 0"/></joint>
  <link name="tip"/>
</robot>"#
    );
    load_urdf_str(&xml, "tip").unwrap()
}

/// Spong, Hutchinson & Vidyasagar, *Robot Modeling and Control*, eq. (7.87)–(7.90).
/// Angles from the horizontal, gravity −z. (Joint damping is separate: `Model::joint_damping`.)
fn two_link_closed_form(q: [f64; 2], v: [f64; 2], a: [f64; 2]) -> [f64; 2] {
    let g = 9.81;
    let c2 = q[1].cos();
    let s2 = q[1].sin();
    let m11 = M1 * LC1 * LC1 + M2 * (L1 * L1 + LC2 * LC2 + 2.0 * L1 * LC2 * c2) + I1 + I2;
    let m12 = M2 * (LC2 * LC2 + L1 * LC2 * c2) + I2;
    let m22 = M2 * LC2 * LC2 + I2;
    let hh = -M2 * L1 * LC2 * s2;
    let g1 = (M1 * LC1 + M2 * L1) * g * q[0].cos() + M2 * LC2 * g * (q[0] + q[1]).cos();
    let g2 = M2 * LC2 * g * (q[0] + q[1]).cos();
    [
        m11 * a[0] + m12 * a[1] + hh * (2.0 * v[0] * v[1] + v[1] * v[1]) + g1,
        m12 * a[0] + m22 * a[1] - hh * v[0] * v[0] + g2,
    ]
}

#[test]
fn two_link_matches_textbook_equations_of_motion() {
    let m = two_link();
    assert_eq!((m.joint_damping(0), m.joint_damping(1)), (B1, B2));
    let cases = [
        ([0.0, 0.0], [0.0, 0.0], [0.0, 0.0]),
        ([0.3, -0.7], [1.2, -0.4], [2.0, 3.0]),
        ([-1.1, 2.0], [-2.5, 1.7], [-0.5, 1.5]),
        ([2.9, 0.4], [0.1, 3.3], [4.0, -2.0]),
    ];
    for (q, v, a) in cases {
        let mut tau = [0.0; 2];
        m.inverse_dynamics(&q, &v, &a, &mut tau);
        let want = two_link_closed_form(q, v, a);
        for i in 0..2 {
            assert!(
                (tau[i] - want[i]).abs() < 1e-12 * (1.0 + want[i].abs()),
                "q {q:?}: {tau:?} vs {want:?}"
            );
        }
        // Forward kinematics of the tip (0.5 m along link 2).
        let p: [f64; 3] = m.task_point(&q);
        let x = L1 * q[0].cos() + 0.5 * (q[0] + q[1]).cos();
        let z = L1 * q[0].sin() + 0.5 * (q[0] + q[1]).sin();
        assert!(
            (p[0] - x).abs() < 1e-12 && p[1].abs() < 1e-12 && (p[2] - z).abs() < 1e-12,
            "{p:?}"
        );
    }
}

fn states() -> Vec<([f64; 4], [f64; 4], [f64; 4])> {
    vec![
        (
            [0.3, 0.2, 0.1, 0.5],
            [0.3, -0.2, 0.4, 0.1],
            [1.0, 2.0, -1.0, 0.5],
        ),
        (
            [1.2, -0.3, 0.9, 1.7],
            [-1.5, 0.7, 2.0, -0.6],
            [-3.0, 0.4, 2.5, 1.0],
        ),
        (
            [-0.8, 1.4, -1.2, 0.05],
            [2.2, 1.1, -0.9, 3.0],
            [0.0, 0.0, 0.0, 0.0],
        ),
    ]
}

#[test]
fn dual_number_derivatives_match_finite_differences() {
    let m = arm();
    let eps = 1e-6;
    for (q, v, a) in states() {
        // For each input block (q, v, a) and direction j, compare ∂τ/∂x_j with central differences.
        for block in 0..3 {
            for j in 0..4 {
                let mut qd = q.map(Dual64::from_re);
                let mut vd = v.map(Dual64::from_re);
                let mut ad = a.map(Dual64::from_re);
                [&mut qd, &mut vd, &mut ad][block][j].eps = 1.0;
                let mut td = [Dual64::from_re(0.0); 4];
                m.inverse_dynamics(&qd, &vd, &ad, &mut td);
                let eval = |d: f64| {
                    let (mut q2, mut v2, mut a2) = (q, v, a);
                    [&mut q2, &mut v2, &mut a2][block][j] += d;
                    let mut t = [0.0; 4];
                    m.inverse_dynamics(&q2, &v2, &a2, &mut t);
                    t
                };
                let (tp, tm) = (eval(eps), eval(-eps));
                for i in 0..4 {
                    let fd = (tp[i] - tm[i]) / (2.0 * eps);
                    assert!(
                        (td[i].eps - fd).abs() < 1e-6 * (1.0 + fd.abs()),
                        "block {block} j {j} i {i}: {} vs {fd}",
                        td[i].eps
                    );
                }
                if block == 0 {
                    let pd = m.task_point(&qd);
                    let mut qp = q;
                    qp[j] += eps;
                    let mut qm = q;
                    qm[j] -= eps;
                    let (pp, pm): ([f64; 3], [f64; 3]) = (m.task_point(&qp), m.task_point(&qm));
                    for k in 0..3 {
                        let fd = (pp[k] - pm[k]) / (2.0 * eps);
                        assert!((pd[k].eps - fd).abs() < 1e-8, "task point ∂{k}/∂q{j}");
                    }
                }
            }
        }
    }
}

#[test]
fn mass_matrix_is_symmetric_positive_definite_and_consistent_with_inverse_dynamics() {
    let m = arm();
    for (q, v, a) in states() {
        let mm = m.mass_matrix(&q);
        let mut raw = nalgebra::DMatrix::zeros(4, 4);
        let zero = [0.0; 4];
        let mut bias = [0.0; 4];
        m.inverse_dynamics(&q, &zero, &zero, &mut bias);
        for j in 0..4 {
            let mut e = [0.0; 4];
            e[j] = 1.0;
            let mut col = [0.0; 4];
            m.inverse_dynamics(&q, &zero, &e, &mut col);
            for i in 0..4 {
                raw[(i, j)] = col[i] - bias[i];
            }
        }
        // Symmetric before symmetrization (so the recursion itself is right), and PD.
        assert!(
            (&raw - raw.transpose()).amax() < 1e-12,
            "asymmetric M: {raw}"
        );
        let eig = mm.clone().symmetric_eigen().eigenvalues;
        assert!(eig.min() > 0.0, "M not PD: {eig}");
        // ID is affine in a with slope M: ID(q, v, a) = M a + ID(q, v, 0).
        let mut t = [0.0; 4];
        m.inverse_dynamics(&q, &v, &a, &mut t);
        let mut t0 = [0.0; 4];
        m.inverse_dynamics(&q, &v, &zero, &mut t0);
        for i in 0..4 {
            let ma: f64 = (0..4).map(|j| mm[(i, j)] * a[j]).sum();
            assert!((t[i] - t0[i] - ma).abs() < 1e-10, "ID not affine in a");
        }
        // Forward dynamics (with damping) inverts inverse dynamics plus damping.
        let tau: Vec<f64> = (0..4).map(|i| t[i] + m.joint_damping(i) * v[i]).collect();
        let acc = m.forward_dynamics(&q, &v, &tau).unwrap();
        for i in 0..4 {
            assert!(
                (acc[i] - a[i]).abs() < 1e-9 * (1.0 + a[i].abs()),
                "FD(ID(a)) = {acc:?} ≠ {a:?}"
            );
        }
    }
    // At q = 0 (arm straight down), the flexion inertia about the shoulder is the sum of the
    // segments' inertias about the shoulder: I_c + m d² per segment.
    let mm = m.mass_matrix(&[0.0; 4]);
    let upper = 0.01601 + 2.0 * 0.131 * 0.131;
    let fore = 0.007657 + 1.2 * (0.30 + 0.116_f64).powi(2);
    let hand = 0.00120 + 0.45 * (0.30 + 0.27 + 0.07_f64).powi(2);
    let gimbal = 2.0 * 1e-5; // both gimbal links turn with the flexion axis
    let want = upper + fore + hand + gimbal;
    assert!(
        (mm[(0, 0)] - want).abs() < 1e-12,
        "M00 {} vs {want}",
        mm[(0, 0)]
    );
}

#[test]
fn gravity_torque_of_the_horizontal_arm_is_weight_times_lever() {
    // Arm flexed forward to horizontal (flexion π/2): the shoulder holds every segment's weight.
    let m = arm();
    let q = [std::f64::consts::FRAC_PI_2, 0.0, 0.0, 0.0];
    let mut tau = [0.0; 4];
    m.inverse_dynamics(&q, &[0.0; 4], &[0.0; 4], &mut tau);
    let g = 9.81;
    let want = g * (2.0 * 0.131 + 1.2 * (0.30 + 0.116) + 0.45 * (0.30 + 0.27 + 0.07));
    assert!(
        (tau[0] - want).abs() < 1e-9,
        "shoulder torque {} vs {want}",
        tau[0]
    );
    // The elbow holds forearm and hand about the elbow.
    let want_elbow = g * (1.2 * 0.116 + 0.45 * (0.27 + 0.07));
    assert!(
        (tau[3] - want_elbow).abs() < 1e-9,
        "elbow torque {} vs {want_elbow}",
        tau[3]
    );
}

/// A cart-pole (prismatic cart along x, pole hinged about y): the prismatic path of the
/// recursion, against the Lagrangian equations of motion derived by hand.
#[test]
fn cart_pole_matches_lagrangian_equations_of_motion() {
    let (mc, mp, l, inertia) = (1.5, 0.4, 0.35, 0.02);
    let xml = format!(
        r#"<robot name="cartpole">
  <link name="rail"/>
  <joint name="slider" type="prismatic"><parent link="rail"/><child link="cart"/>
    <axis xyz="1 0 0"/><limit lower="-2" upper="2" effort="50" velocity="5"/></joint>
  <link name="cart"><inertial><mass value="{mc}"/>
    <inertia ixx="0.1" ixy="0" ixz="0" iyy="0.1" iyz="0" izz="0.1"/></inertial></link>
  <joint name="hinge" type="continuous"><parent link="cart"/><child link="pole"/>
    <axis xyz="0 1 0"/></joint>
  <link name="pole"><inertial><origin xyz="0 0 {}"/><mass value="{mp}"/>
    <inertia ixx="0.01" ixy="0" ixz="0" iyy="{inertia}" iyz="0" izz="0.01"/></inertial></link>
</robot>"#,
        -l
    );
    let m = load_urdf_str(&xml, "pole").unwrap();
    let g = 9.81;
    for (q, v, a) in [
        ([0.2_f64, 0.4], [0.5, -1.3], [0.7, 2.1]),
        ([-0.5, 2.6], [-1.0, 0.8], [-2.0, 0.3]),
    ] {
        let (th, thd) = (q[1], v[1]);
        let (xdd, thdd) = (a[0], a[1]);
        let f = (mc + mp) * xdd - mp * l * th.cos() * thdd + mp * l * th.sin() * thd * thd;
        let t = -mp * l * th.cos() * xdd + (mp * l * l + inertia) * thdd + mp * g * l * th.sin();
        let mut tau = [0.0; 2];
        m.inverse_dynamics(&q, &v, &a, &mut tau);
        assert!((tau[0] - f).abs() < 1e-12, "cart force {} vs {f}", tau[0]);
        assert!((tau[1] - t).abs() < 1e-12, "pole torque {} vs {t}", tau[1]);
    }
}

/// `Model::gravity_jacobian` on the two-link arm against the textbook gravity vector of
/// `two_link_closed_form` differentiated by hand, and the trait's default (a linear system's
/// `∂(Kq)/∂q = K`).
#[test]
fn gravity_jacobian_matches_the_textbook_two_link_and_a_linear_system() {
    let m = two_link();
    let g = 9.81;
    for q in [[0.0, 0.0], [0.3, -0.7], [-1.1, 2.0], [2.9, 0.4]] {
        let (mut tau, mut jac) = ([0.0; 2], [0.0; 4]);
        m.gravity_jacobian(&q, &mut tau, &mut jac);
        let want_g = two_link_closed_form(q, [0.0; 2], [0.0; 2]);
        // g1 = (m1 lc1 + m2 l1) g cos q1 + m2 lc2 g cos(q1 + q2), g2 = m2 lc2 g cos(q1 + q2).
        let (s1, s12) = (q[0].sin(), (q[0] + q[1]).sin());
        let b = M2 * LC2 * g;
        let want = [
            -(M1 * LC1 + M2 * L1) * g * s1 - b * s12,
            -b * s12,
            -b * s12,
            -b * s12,
        ];
        for i in 0..2 {
            assert!((tau[i] - want_g[i]).abs() < 1e-12 * (1.0 + want_g[i].abs()));
        }
        for k in 0..4 {
            assert!(
                (jac[k] - want[k]).abs() < 1e-12 * (1.0 + want[k].abs()),
                "q {q:?}: {jac:?} vs {want:?}"
            );
        }
    }
    let k = vec![vec![2.0, -0.5], vec![0.25, 3.0]];
    let lin = trainer::model::LinearModel::new(
        vec![vec![1.0, 0.0], vec![0.0, 1.0]],
        vec![vec![0.1, 0.0], vec![0.0, 0.1]],
        k.clone(),
        [vec![1.0, 0.0], vec![0.0, 1.0], vec![0.0, 0.0]],
    );
    let (mut tau, mut jac) = ([0.0; 2], [0.0; 4]);
    lin.gravity_jacobian(&[0.4, -0.2], &mut tau, &mut jac);
    assert_eq!(tau, [2.0 * 0.4 + 0.5 * 0.2, 0.25 * 0.4 - 3.0 * 0.2]);
    assert_eq!(jac, [k[0][0], k[0][1], k[1][0], k[1][1]]);
}
