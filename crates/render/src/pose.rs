//! Rigid transforms and rotation representations.
//!
//! A transform is named for the frames it maps: `cam_from_model` takes a point in model
//! coordinates to camera coordinates, so `cam_from_world * world_from_model ==
//! cam_from_model`. Translations are in millimetres; everything is f64.

use glam::{DMat3, DMat4, DQuat, DVec3};
use serde::{Deserialize, Serialize};

/// Errors of rotation conversions.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum PoseError {
    /// A 3x3 matrix that is not a rotation (not orthonormal, or a reflection).
    #[error("not a rotation matrix: {0}")]
    NotRotation(String),
    /// A representation that does not determine a rotation.
    #[error("degenerate rotation representation: {0}")]
    Degenerate(String),
}

/// A rigid transform `b_from_a`: `p_b = rotation * p_a + translation`.
///
/// The rotation is a unit quaternion (kept normalised); the translation is in mm.
/// Serialised as BOP does: `{"R": [9 values, row-major], "t": [x, y, z]}`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "RtJson", into = "RtJson")]
pub struct Isometry3 {
    /// Rotation part.
    pub rotation: DQuat,
    /// Translation part, mm.
    pub translation: DVec3,
}

#[derive(Serialize, Deserialize)]
struct RtJson {
    #[serde(rename = "R")]
    r: [f64; 9],
    t: [f64; 3],
}

impl TryFrom<RtJson> for Isometry3 {
    type Error = PoseError;
    fn try_from(v: RtJson) -> Result<Self, PoseError> {
        Ok(Self::new(rotation_from_row_major(&v.r)?, DVec3::from_array(v.t)))
    }
}

impl From<Isometry3> for RtJson {
    fn from(p: Isometry3) -> Self {
        RtJson { r: p.rotation_row_major(), t: p.translation.to_array() }
    }
}

impl Default for Isometry3 {
    fn default() -> Self {
        Self::IDENTITY
    }
}

impl Isometry3 {
    /// The identity transform.
    pub const IDENTITY: Self = Self { rotation: DQuat::IDENTITY, translation: DVec3::ZERO };

    /// From a rotation and a translation (mm). The quaternion is normalised.
    pub fn new(rotation: DQuat, translation: DVec3) -> Self {
        Self { rotation: rotation.normalize(), translation }
    }
    /// A pure translation.
    pub fn from_translation(t: DVec3) -> Self {
        Self::new(DQuat::IDENTITY, t)
    }
    /// A pure rotation.
    pub fn from_rotation(r: DQuat) -> Self {
        Self::new(r, DVec3::ZERO)
    }
    /// From a rotation matrix and translation; the matrix must be a rotation to 1e-6.
    pub fn from_rt(r: DMat3, t: DVec3) -> Result<Self, PoseError> {
        Ok(Self::new(quat_from_matrix(r)?, t))
    }
    /// From OpenCV's `rvec` (Rodrigues vector, radians) and `tvec` (mm).
    pub fn from_rvec_tvec(rvec: DVec3, tvec: DVec3) -> Self {
        Self::new(quat_from_rodrigues(rvec), tvec)
    }
    /// Whether rotation and translation are finite.
    pub fn is_finite(&self) -> bool {
        self.rotation.is_finite() && self.translation.is_finite()
    }
    /// The inverse transform (`a_from_b` for a `b_from_a`).
    pub fn inverse(&self) -> Self {
        let r = self.rotation.inverse();
        Self { rotation: r, translation: -(r * self.translation) }
    }
    /// Map a point from frame a to frame b.
    pub fn transform_point(&self, p: DVec3) -> DVec3 {
        self.rotation * p + self.translation
    }
    /// Rotate a direction from frame a to frame b.
    pub fn transform_vector(&self, v: DVec3) -> DVec3 {
        self.rotation * v
    }
    /// The rotation as a matrix.
    pub fn rotation_matrix(&self) -> DMat3 {
        DMat3::from_quat(self.rotation)
    }
    /// The rotation matrix row-major (BOP's `cam_R_m2c` order).
    pub fn rotation_row_major(&self) -> [f64; 9] {
        self.rotation_matrix().transpose().to_cols_array()
    }
    /// The 4x4 homogeneous matrix.
    pub fn to_mat4(&self) -> DMat4 {
        DMat4::from_rotation_translation(self.rotation, self.translation)
    }
    /// OpenCV's Rodrigues rotation vector (axis times angle, radians, angle in [0, pi]).
    pub fn rvec(&self) -> DVec3 {
        rodrigues_from_quat(self.rotation)
    }
}

impl std::ops::Mul for Isometry3 {
    type Output = Isometry3;
    /// Composition: `c_from_b * b_from_a == c_from_a`.
    fn mul(self, rhs: Isometry3) -> Isometry3 {
        Isometry3::new(self.rotation * rhs.rotation, self.rotation * rhs.translation + self.translation)
    }
}

/// Rotation from a row-major 3x3 matrix.
pub fn rotation_from_row_major(r: &[f64; 9]) -> Result<DQuat, PoseError> {
    quat_from_matrix(DMat3::from_cols_array(r).transpose())
}

/// The unit quaternion of a rotation matrix; errors unless `R^T R = I` to 1e-6 and det = +1.
pub fn quat_from_matrix(r: DMat3) -> Result<DQuat, PoseError> {
    if !r.is_finite() {
        return Err(PoseError::NotRotation("non-finite entries".into()));
    }
    let e = (r.transpose() * r - DMat3::IDENTITY).to_cols_array().iter().fold(0.0f64, |m, x| m.max(x.abs()));
    if e > 1e-6 {
        return Err(PoseError::NotRotation(format!("R^T R differs from I by {e:.2e}")));
    }
    let det = r.determinant();
    if det < 0.0 {
        return Err(PoseError::NotRotation(format!("determinant {det:.6} (a reflection)")));
    }
    Ok(DQuat::from_mat3(&r).normalize())
}

/// Rotation from a Rodrigues vector (axis times angle in radians).
pub fn quat_from_rodrigues(v: DVec3) -> DQuat {
    let angle = v.length();
    if angle < 1e-300 {
        return DQuat::IDENTITY;
    }
    DQuat::from_axis_angle(v / angle, angle)
}

/// The Rodrigues vector of a rotation (angle in [0, pi]).
pub fn rodrigues_from_quat(q: DQuat) -> DVec3 {
    let q = if q.w < 0.0 { -q } else { q };
    let v = DVec3::new(q.x, q.y, q.z);
    let s = v.length();
    let angle = 2.0 * s.atan2(q.w);
    if s < 1e-12 {
        // angle ~ 2 s, so v * angle / s ~ 2 v.
        return v * 2.0;
    }
    v * (angle / s)
}

/// The 6D continuous representation (Zhou et al. 2019): the first two columns of R,
/// `[r00, r10, r20, r01, r11, r21]`.
pub fn rotation_to_6d(q: DQuat) -> [f64; 6] {
    let m = DMat3::from_quat(q);
    [m.x_axis.x, m.x_axis.y, m.x_axis.z, m.y_axis.x, m.y_axis.y, m.y_axis.z]
}

/// Back from the 6D representation by Gram-Schmidt; any two non-parallel vectors work.
pub fn rotation_from_6d(v: &[f64; 6]) -> Result<DQuat, PoseError> {
    let a1 = DVec3::new(v[0], v[1], v[2]);
    let a2 = DVec3::new(v[3], v[4], v[5]);
    let n1 = a1.length();
    if !(n1 > 1e-12) {
        return Err(PoseError::Degenerate("first 6D column is zero".into()));
    }
    let b1 = a1 / n1;
    let u2 = a2 - b1 * b1.dot(a2);
    let n2 = u2.length();
    if !(n2 > 1e-12 * a2.length().max(1e-300)) || !(n2 > 0.0) {
        return Err(PoseError::Degenerate("6D columns are parallel".into()));
    }
    let b2 = u2 / n2;
    let b3 = b1.cross(b2);
    Ok(DQuat::from_mat3(&DMat3::from_cols(b1, b2, b3)).normalize())
}

/// Geodesic distance between two rotations, degrees, in [0, 180].
pub fn rotation_distance_deg(a: DQuat, b: DQuat) -> f64 {
    let d = a.inverse() * b;
    let v = DVec3::new(d.x, d.y, d.z).length();
    (2.0 * v.atan2(d.w.abs())).to_degrees()
}

/// The paper's rotation triple (pitch, roll, yaw), radians.
///
/// Convention (Tait-Bryan, the aerospace one): **roll** about x, **pitch** about y,
/// **yaw** about z, composed as `R = Rz(yaw) * Ry(pitch) * Rx(roll)`: extrinsic rotations
/// about the fixed x, then y, then z axes (equivalently intrinsic z, y', x''). Ranges:
/// roll and yaw in (-pi, pi], pitch in [-pi/2, pi/2]. At gimbal lock (|pitch| = pi/2,
/// detected when cos(pitch) < 1e-9) roll is set to 0 and yaw carries the whole rotation
/// about the locked axis. Field order follows the paper's label vector.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub struct EulerAngles {
    /// Rotation about y, radians, [-pi/2, pi/2].
    pub pitch: f64,
    /// Rotation about x, radians, (-pi, pi].
    pub roll: f64,
    /// Rotation about z, radians, (-pi, pi].
    pub yaw: f64,
}

impl EulerAngles {
    /// From angles in radians.
    pub fn new(pitch: f64, roll: f64, yaw: f64) -> Self {
        Self { pitch, roll, yaw }
    }
    /// From angles in degrees.
    pub fn from_degrees(pitch: f64, roll: f64, yaw: f64) -> Self {
        Self::new(pitch.to_radians(), roll.to_radians(), yaw.to_radians())
    }
    /// (pitch, roll, yaw) in degrees.
    pub fn to_degrees(&self) -> [f64; 3] {
        [self.pitch.to_degrees(), self.roll.to_degrees(), self.yaw.to_degrees()]
    }
    /// The rotation `Rz(yaw) * Ry(pitch) * Rx(roll)`.
    pub fn to_quat(&self) -> DQuat {
        DQuat::from_rotation_z(self.yaw) * DQuat::from_rotation_y(self.pitch) * DQuat::from_rotation_x(self.roll)
    }
    /// The angles of a rotation, in the documented ranges.
    pub fn from_quat(q: DQuat) -> Self {
        let m = DMat3::from_quat(q.normalize());
        // m.col(c).row(r): glam is column-major, so r_rc = m.col(c)[r].
        let r00 = m.x_axis.x;
        let r10 = m.x_axis.y;
        let r20 = m.x_axis.z;
        let r21 = m.y_axis.z;
        let r22 = m.z_axis.z;
        let r01 = m.y_axis.x;
        let r11 = m.y_axis.y;
        let cp = (r00 * r00 + r10 * r10).sqrt();
        let pitch = (-r20).atan2(cp);
        let (roll, yaw) = if cp > 1e-9 { (r21.atan2(r22), r10.atan2(r00)) } else { (0.0, (-r01).atan2(r11)) };
        Self { pitch, roll: wrap_pi(roll), yaw: wrap_pi(yaw) }
    }
}

/// Wrap an angle into (-pi, pi].
pub fn wrap_pi(a: f64) -> f64 {
    let mut x = a % std::f64::consts::TAU;
    if x <= -std::f64::consts::PI {
        x += std::f64::consts::TAU;
    } else if x > std::f64::consts::PI {
        x -= std::f64::consts::TAU;
    }
    x
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;
    use std::f64::consts::{FRAC_PI_2, PI};

    fn arb_quat() -> impl Strategy<Value = DQuat> {
        (-1.0f64..1.0, -1.0f64..1.0, -1.0f64..1.0, -1.0f64..1.0)
            .prop_filter("non-zero", |(a, b, c, d)| a * a + b * b + c * c + d * d > 1e-3)
            .prop_map(|(a, b, c, d)| DQuat::from_xyzw(a, b, c, d).normalize())
    }

    /// Rotations of angle within 1e-5 rad of pi.
    fn arb_near_pi() -> impl Strategy<Value = DQuat> {
        (-1.0f64..1.0, -1.0f64..1.0, -1.0f64..1.0, -1e-5f64..1e-5)
            .prop_filter("axis", |(a, b, c, _)| a * a + b * b + c * c > 1e-3)
            .prop_map(|(a, b, c, e)| DQuat::from_axis_angle(DVec3::new(a, b, c).normalize(), PI - e.abs()))
    }

    /// Euler angles with pitch within 1e-4 rad of +-90 degrees (near gimbal lock).
    fn arb_near_lock() -> impl Strategy<Value = EulerAngles> {
        (-PI..PI, -PI..PI, -1e-4f64..1e-4, proptest::bool::ANY).prop_map(|(r, y, e, s)| {
            let p = if s { FRAC_PI_2 - e.abs() } else { -FRAC_PI_2 + e.abs() };
            EulerAngles::new(p, r, y)
        })
    }

    fn arb_iso() -> impl Strategy<Value = Isometry3> {
        (arb_quat(), -1e3f64..1e3, -1e3f64..1e3, -1e3f64..1e3)
            .prop_map(|(q, x, y, z)| Isometry3::new(q, DVec3::new(x, y, z)))
    }

    proptest! {
        #[test]
        fn matrix_round_trip(q in prop_oneof![arb_quat(), arb_near_pi()]) {
            let back = quat_from_matrix(DMat3::from_quat(q)).unwrap();
            prop_assert!(rotation_distance_deg(q, back) < 1e-6);
        }

        #[test]
        fn rodrigues_round_trip(q in prop_oneof![arb_quat(), arb_near_pi()]) {
            let v = rodrigues_from_quat(q);
            prop_assert!(v.length() <= PI + 1e-12);
            prop_assert!(rotation_distance_deg(q, quat_from_rodrigues(v)) < 1e-6);
        }

        #[test]
        fn six_d_round_trip(q in prop_oneof![arb_quat(), arb_near_pi()]) {
            let back = rotation_from_6d(&rotation_to_6d(q)).unwrap();
            prop_assert!(rotation_distance_deg(q, back) < 1e-6);
        }

        #[test]
        fn six_d_accepts_unnormalised(q in arb_quat(), s in 0.1f64..10.0, shear in -0.9f64..0.9) {
            let v = rotation_to_6d(q);
            let a1 = DVec3::new(v[0], v[1], v[2]) * s;
            let a2 = DVec3::new(v[3], v[4], v[5]) + DVec3::new(v[0], v[1], v[2]) * shear;
            let back = rotation_from_6d(&[a1.x, a1.y, a1.z, a2.x, a2.y, a2.z]).unwrap();
            prop_assert!(rotation_distance_deg(q, back) < 1e-6);
        }

        #[test]
        fn euler_round_trip_from_rotation(q in prop_oneof![arb_quat(), arb_near_pi()]) {
            let e = EulerAngles::from_quat(q);
            prop_assert!(e.pitch.abs() <= FRAC_PI_2 + 1e-12);
            prop_assert!(e.roll > -PI - 1e-12 && e.roll <= PI + 1e-12);
            prop_assert!(rotation_distance_deg(q, e.to_quat()) < 1e-6);
        }

        #[test]
        fn euler_angles_recovered_away_from_lock(p in -1.5f64..1.5, r in -3.1f64..3.1, y in -3.1f64..3.1) {
            let e = EulerAngles::from_quat(EulerAngles::new(p, r, y).to_quat());
            prop_assert!((e.pitch - p).abs() < 1e-9 && (e.roll - r).abs() < 1e-9 && (e.yaw - y).abs() < 1e-9);
        }

        #[test]
        fn euler_near_gimbal_lock(e in arb_near_lock()) {
            let q = e.to_quat();
            let back = EulerAngles::from_quat(q);
            // The angles are not unique there, but the rotation must be.
            prop_assert!(rotation_distance_deg(q, back.to_quat()) < 1e-5);
        }

        #[test]
        fn compose_and_invert(a in arb_iso(), b in arb_iso(), p in (-100.0f64..100.0, -100.0f64..100.0, -100.0f64..100.0)) {
            let p = DVec3::new(p.0, p.1, p.2);
            let ab = a * b;
            prop_assert!((ab.transform_point(p) - a.transform_point(b.transform_point(p))).length() < 1e-9);
            let id = a * a.inverse();
            prop_assert!(id.translation.length() < 1e-9);
            prop_assert!(rotation_distance_deg(id.rotation, DQuat::IDENTITY) < 1e-6);
            prop_assert!((a.inverse().transform_point(a.transform_point(p)) - p).length() < 1e-9);
            prop_assert!((a.to_mat4().transform_point3(p) - a.transform_point(p)).length() < 1e-9);
        }

        #[test]
        fn json_round_trip(a in arb_iso()) {
            let s = serde_json::to_string(&a).unwrap();
            let b: Isometry3 = serde_json::from_str(&s).unwrap();
            prop_assert!(rotation_distance_deg(a.rotation, b.rotation) < 1e-6);
            prop_assert!((a.translation - b.translation).length() < 1e-9);
        }
    }

    #[test]
    fn euler_convention_by_hand() {
        // Yaw 90 deg: x axis goes to y.
        let q = EulerAngles::from_degrees(0.0, 0.0, 90.0).to_quat();
        assert!((q * DVec3::X - DVec3::Y).length() < 1e-12);
        // Pitch 90 deg about y: z goes to x.
        let q = EulerAngles::from_degrees(90.0, 0.0, 0.0).to_quat();
        assert!((q * DVec3::Z - DVec3::X).length() < 1e-12);
        // Roll 90 deg about x: y goes to z.
        let q = EulerAngles::from_degrees(0.0, 90.0, 0.0).to_quat();
        assert!((q * DVec3::Y - DVec3::Z).length() < 1e-12);
        // Order: roll first, then pitch, then yaw (extrinsic).
        let e = EulerAngles::from_degrees(30.0, 20.0, 10.0);
        let manual = DQuat::from_rotation_z(10f64.to_radians())
            * DQuat::from_rotation_y(30f64.to_radians())
            * DQuat::from_rotation_x(20f64.to_radians());
        assert!(rotation_distance_deg(e.to_quat(), manual) < 1e-12);
        // Gimbal lock: roll goes to 0, yaw carries yaw - roll (pitch +90).
        let locked = EulerAngles::from_quat(EulerAngles::from_degrees(90.0, 25.0, 40.0).to_quat());
        assert_eq!(locked.roll, 0.0);
        assert!((locked.pitch.to_degrees() - 90.0).abs() < 1e-6);
        assert!((locked.yaw.to_degrees() - 15.0).abs() < 1e-6, "{:?}", locked.to_degrees());
    }

    #[test]
    fn rodrigues_matches_opencv_example() {
        // cv2.Rodrigues(np.array([0.1, -0.2, 0.3])) row 0 = [0.9357548033, -0.3029327134, -0.1805400767]
        let q = quat_from_rodrigues(DVec3::new(0.1, -0.2, 0.3));
        let r = Isometry3::from_rotation(q).rotation_row_major();
        assert!((r[0] - 0.935_754_803_3).abs() < 1e-9, "{r:?}");
        assert!((r[1] - -0.302_932_713_4).abs() < 1e-9, "{r:?}");
        assert!((r[2] - -0.180_540_076_7).abs() < 1e-9, "{r:?}");
    }

    #[test]
    fn rejects_non_rotations() {
        assert!(quat_from_matrix(DMat3::from_diagonal(DVec3::new(1.0, 1.0, -1.0))).is_err());
        assert!(quat_from_matrix(DMat3::from_diagonal(DVec3::new(1.0, 2.0, 1.0))).is_err());
        assert!(rotation_from_6d(&[1.0, 0.0, 0.0, 2.0, 0.0, 0.0]).is_err());
        assert!((rotation_distance_deg(DQuat::IDENTITY, DQuat::from_rotation_x(PI)) - 180.0).abs() < 1e-9);
    }
}
