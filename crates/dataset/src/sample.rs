//! Stage sampling and labels. Sample `i` of a dataset is a pure function of (seed, i): the
//! same pair always gives the same stage settings, placement, light jitter and noise seed,
//! so any subset can be regenerated alone and shards never depend on each other.

use glam::{DQuat, DVec3};
use photopose_render::pose::{EulerAngles, Isometry3};
use rand::RngExt;
use serde::{Deserialize, Serialize};

use crate::rig::Rig;

/// The random settings of one sample.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StageSample {
    /// Camera position on the linear stage, mm.
    pub travel_mm: f64,
    /// Rotation stage angle about +z, degrees.
    pub stage_angle_deg: f64,
    /// Offset of the part's origin on the stage (before the stage rotation), mm.
    pub offset_mm: [f64; 2],
    /// The part's own yaw on the stage, degrees.
    pub part_yaw_deg: f64,
    /// Ring-light intensity factor.
    pub light_gain: f32,
    /// Rotation of the ring lamps about the lens axis, degrees.
    pub ring_phase_deg: f64,
    /// Seed of the sensor noise.
    pub noise_seed: u32,
    /// Uniform draw choosing the resting pose by probability.
    pub rest_u: f64,
}

/// Draw sample `index` of a dataset with `seed` from the rig's ranges.
pub fn draw(rig: &Rig, seed: u64, index: u64) -> StageSample {
    let mut r = crate::seeded::stream(seed, index, b"photopse", 0);
    let mut uniform = |[a, b]: [f64; 2]| a + (b - a) * r.random::<f64>();
    let travel_mm = uniform(rig.linear_stage.travel_mm);
    let stage_angle_deg = uniform(rig.rotation_stage.angle_deg);
    // Uniform in the disc: radius ~ sqrt(u).
    let rad = rig.placement.offset_radius_mm * uniform([0.0, 1.0]).sqrt();
    let phi = uniform([0.0, std::f64::consts::TAU]);
    let part_yaw_deg = uniform(rig.placement.yaw_deg);
    let j = rig.lights.intensity_jitter as f64;
    let light_gain = uniform([1.0 - j, 1.0 + j]) as f32;
    let ring_phase_deg = uniform([0.0, 360.0 / rig.lights.ring_lamps as f64]);
    let noise_seed = (uniform([0.0, 1.0]) * u32::MAX as f64) as u32;
    let rest_u = uniform([0.0, 1.0]);
    StageSample {
        rest_u,
        travel_mm,
        stage_angle_deg,
        offset_mm: [rad * phi.cos(), rad * phi.sin()],
        part_yaw_deg,
        light_gain,
        ring_phase_deg,
        noise_seed,
    }
}

/// The transforms of one sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SamplePoses {
    /// World (stage) from camera.
    pub cam_from_world: Isometry3,
    /// World from model.
    pub world_from_model: Isometry3,
    /// The label: camera from model.
    pub cam_from_model: Isometry3,
    /// Stage disc pose (rotated with the stage).
    pub world_from_stage: Isometry3,
    /// Index of the resting pose used.
    pub rest: usize,
}

/// Poses of a sample for a part whose resting pose is `rest` (world_from_model at zero
/// stage angle, offset and yaw).
pub fn poses(rig: &Rig, rest: &Isometry3, s: &StageSample) -> SamplePoses {
    let stage = Isometry3::from_rotation(DQuat::from_rotation_z(s.stage_angle_deg.to_radians()));
    let offset = Isometry3::from_translation(DVec3::new(s.offset_mm[0], s.offset_mm[1], 0.0));
    let yaw = Isometry3::from_rotation(DQuat::from_rotation_z(s.part_yaw_deg.to_radians()));
    let world_from_model = stage * offset * yaw * *rest;
    let cam_from_world = rig.cam_from_world(s.travel_mm);
    SamplePoses {
        cam_from_world,
        world_from_model,
        cam_from_model: cam_from_world * world_from_model,
        world_from_stage: stage,
        rest: 0,
    }
}

/// The paper's six values of a pose.
///
/// `x, y, z`: the model origin in the camera frame, mm (OpenCV: x right, y down, z forward).
/// `pitch, roll, yaw`: degrees, the part's rotation in the rig's world (stage) frame,
/// `R_world_from_model = Rz(yaw) Ry(pitch) Rx(roll)` (extrinsic x, then y, then z; see
/// [`EulerAngles`]). The camera's orientation is a constant of the rig, so
/// `R_cam_from_model = R_cam_from_world * R_world_from_model` is recovered exactly; angles
/// measured against the stage stay small in pitch and roll and put the stage rotation into
/// yaw, instead of wrapping around +-180 degrees as the camera-frame angles of a camera
/// looking down would.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SixDof {
    /// mm.
    pub x: f64,
    /// mm.
    pub y: f64,
    /// mm.
    pub z: f64,
    /// Degrees.
    pub pitch: f64,
    /// Degrees.
    pub roll: f64,
    /// Degrees, in [-180, 180).
    pub yaw: f64,
}

impl SixDof {
    /// Names in array order.
    pub const NAMES: [&'static str; 6] = ["x", "y", "z", "pitch", "roll", "yaw"];

    /// From cam_from_model and the rig's fixed camera rotation.
    pub fn from_pose(cam_from_model: &Isometry3, cam_from_world_rotation: DQuat) -> Self {
        let rel = cam_from_world_rotation.inverse() * cam_from_model.rotation;
        let [pitch, roll, yaw] = EulerAngles::from_quat(rel).to_degrees();
        let t = cam_from_model.translation;
        Self { x: t.x, y: t.y, z: t.z, pitch, roll, yaw }
    }

    /// Back to cam_from_model.
    pub fn to_pose(&self, cam_from_world_rotation: DQuat) -> Isometry3 {
        let rel = EulerAngles::from_degrees(self.pitch, self.roll, self.yaw).to_quat();
        Isometry3::new(cam_from_world_rotation * rel, DVec3::new(self.x, self.y, self.z))
    }

    /// As an array in [`Self::NAMES`] order.
    pub fn to_array(&self) -> [f64; 6] {
        [self.x, self.y, self.z, self.pitch, self.roll, self.yaw]
    }

    /// From an array in [`Self::NAMES`] order.
    pub fn from_array(a: [f64; 6]) -> Self {
        Self { x: a[0], y: a[1], z: a[2], pitch: a[3], roll: a[4], yaw: a[5] }
    }
}

/// Min-max normalisation of the six values to [0, 1] (the paper's "normalised
/// coordinates"), from the rig's sampling ranges.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Normalisation {
    /// Value mapped to 0, per DOF (mm, degrees).
    pub min: [f64; 6],
    /// Value mapped to 1, per DOF.
    pub max: [f64; 6],
}

impl Normalisation {
    /// The ranges the rig can produce for parts with these resting poses: the extremes of
    /// 8192 draws of a fixed seed (padded by 1% of the range; angle ranges of a full turn
    /// are exactly [-180, 180], and so is an angle that never varies; a constant translation
    /// maps its value +-1 mm to [0, 1]).
    pub fn from_rig(rig: &Rig, rests: &[Isometry3]) -> Self {
        let rot = rig.cam_from_world_rotation();
        let (mut lo, mut hi) = ([f64::INFINITY; 6], [f64::NEG_INFINITY; 6]);
        for rest in rests {
            for i in 0..8192 {
                let s = draw(rig, 0x6e6f_726d, i);
                let v = SixDof::from_pose(&poses(rig, rest, &s).cam_from_model, rot).to_array();
                for k in 0..6 {
                    lo[k] = lo[k].min(v[k]);
                    hi[k] = hi[k].max(v[k]);
                }
            }
        }
        for k in 0..6 {
            let span = hi[k] - lo[k];
            if span < 1e-6 && k >= 3 {
                // An angle the rig never varies: normalised over the full turn, so an error
                // in it still counts in proportion (a 3.6 degree error is 0.01).
                (lo[k], hi[k]) = (-180.0, 180.0);
            } else if span < 1e-6 {
                (lo[k], hi[k]) = (lo[k] - 1.0, hi[k] + 1.0);
            } else if k >= 3 && span > 350.0 {
                (lo[k], hi[k]) = (-180.0, 180.0);
            } else {
                (lo[k], hi[k]) = (lo[k] - 0.01 * span, hi[k] + 0.01 * span);
            }
        }
        Self { min: lo, max: hi }
    }

    /// Normalise.
    pub fn apply(&self, v: &SixDof) -> [f64; 6] {
        let a = v.to_array();
        std::array::from_fn(|k| (a[k] - self.min[k]) / (self.max[k] - self.min[k]))
    }

    /// Undo [`Self::apply`].
    pub fn invert(&self, n: &[f64; 6]) -> SixDof {
        SixDof::from_array(std::array::from_fn(|k| self.min[k] + n[k] * (self.max[k] - self.min[k])))
    }

    /// Range of each DOF (mm, degrees): a normalised error times this is a physical error.
    pub fn span(&self) -> [f64; 6] {
        std::array::from_fn(|k| self.max[k] - self.min[k])
    }

    /// Absolute error of `predicted` against `truth` per DOF, in mm and degrees (angles
    /// wrapped to at most 180 degrees) and normalised (that error over the DOF's span), so
    /// that a 2 degree miss across the +-180 degree seam of a full turn counts as 2
    /// degrees in both, not 358.
    pub fn abs_errors(&self, predicted: &SixDof, truth: &SixDof) -> AbsErrors {
        let (p, t, span) = (predicted.to_array(), truth.to_array(), self.span());
        let physical: [f64; 6] = std::array::from_fn(|k| {
            let e = p[k] - t[k];
            if k >= 3 { photopose_render::pose::wrap_pi(e.to_radians()).to_degrees().abs() } else { e.abs() }
        });
        AbsErrors { normalised: std::array::from_fn(|k| physical[k] / span[k]), physical }
    }
}

/// Per-DOF absolute errors of one prediction ([`Normalisation::abs_errors`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AbsErrors {
    /// Normalised: the physical error over the DOF's span.
    pub normalised: [f64; 6],
    /// In mm and degrees, angles wrapped.
    pub physical: [f64; 6],
}

/// The resting poses a rig allows for a mesh.
pub fn resting_poses(
    rig: &Rig,
    mesh: &photopose_render::mesh::Mesh,
) -> Result<Vec<crate::resting::RestingPose>, crate::DatasetError> {
    match rig.placement.resting {
        crate::resting::Resting::AsModelled => Ok(vec![crate::resting::as_modelled(mesh)]),
        crate::resting::Resting::Stable => crate::resting::stable_poses(mesh, rig.placement.min_resting_probability),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn samples_are_pure_functions_of_seed_and_index() {
        let rig = Rig::default_rig();
        assert_eq!(draw(&rig, 7, 123), draw(&rig, 7, 123));
        assert_ne!(draw(&rig, 7, 123), draw(&rig, 7, 124));
        assert_ne!(draw(&rig, 8, 123), draw(&rig, 7, 123));
        for i in 0..200 {
            let s = draw(&rig, 1, i);
            assert!((0.0..=200.0).contains(&s.travel_mm) && (-180.0..=180.0).contains(&s.stage_angle_deg));
            assert!(s.offset_mm[0].hypot(s.offset_mm[1]) <= 12.0 + 1e-9);
            assert!((0.9..=1.1).contains(&s.light_gain));
        }
    }

    #[test]
    fn six_values_round_trip_and_normalise() {
        let rig = Rig::default_rig();
        let rot = rig.cam_from_world_rotation();
        let rest = Isometry3::from_translation(DVec3::new(0.0, 0.0, 3.0));
        let n = Normalisation::from_rig(&rig, &[rest]);
        for i in 0..50 {
            let s = draw(&rig, 3, i);
            let p = poses(&rig, &rest, &s).cam_from_model;
            let six = SixDof::from_pose(&p, rot);
            // Placed flat: no pitch or roll; the yaw is the stage angle.
            assert!(six.pitch.abs() < 1e-9 && six.roll.abs() < 1e-9, "{six:?}");
            let d = photopose_render::pose::wrap_pi((six.yaw - s.stage_angle_deg - s.part_yaw_deg).to_radians());
            assert!(d.abs() < 1e-9);
            let back = six.to_pose(rot);
            assert!(back.translation.distance(p.translation) < 1e-9);
            assert!(photopose_render::pose::rotation_distance_deg(back.rotation, p.rotation) < 1e-6);
            let v = n.apply(&six);
            assert!(v.iter().all(|x| (0.0..=1.0).contains(x)), "{v:?}");
            let inv = n.invert(&v).to_array();
            assert!(inv.iter().zip(six.to_array()).all(|(a, b)| (a - b).abs() < 1e-9));
        }
        // The camera is 250 to 450 mm from the look-at point: z spans about 200 mm.
        assert!(n.span()[2] > 180.0 && n.span()[2] < 260.0, "{:?}", n);
        assert_eq!((n.min[5], n.max[5]), (-180.0, 180.0));
    }

    #[test]
    fn an_error_across_the_full_turns_seam_is_the_short_way_round() {
        let n = Normalisation::from_rig(&Rig::default_rig(), &[Isometry3::IDENTITY]);
        let truth = SixDof { x: 1.0, y: -2.0, z: 350.0, pitch: 0.0, roll: 0.0, yaw: 179.0 };
        let pred = SixDof { x: 1.5, z: 348.0, yaw: -179.0, ..truth };
        let e = n.abs_errors(&pred, &truth);
        // 2 degrees, not 358: normalised over the full turn that is 2 / 360.
        assert!((e.physical[5] - 2.0).abs() < 1e-9 && (e.normalised[5] - 2.0 / 360.0).abs() < 1e-12, "{e:?}");
        for (k, span) in n.span().iter().enumerate() {
            assert!((e.normalised[k] * span - e.physical[k]).abs() < 1e-9, "{k}: {e:?}");
        }
        assert!((e.physical[0] - 0.5).abs() < 1e-12 && (e.physical[2] - 2.0).abs() < 1e-9 && e.physical[1] == 0.0);
    }

    #[test]
    fn the_camera_looks_at_the_stage_from_above() {
        let rig = Rig::default_rig();
        let cam = rig.cam_from_world(0.0);
        let look = cam.transform_point(DVec3::from(rig.linear_stage.look_at_mm));
        assert!(look.x.abs() < 1e-6 && look.y.abs() < 1e-6 && (look.z - 250.0).abs() < 0.01, "{look:?}");
        // World +z (up) points up in the image (negative y).
        assert!(cam.transform_vector(DVec3::Z).y < -0.5);
        // Moving along the rail keeps the look-at point on the optical axis.
        let far = rig.cam_from_world(200.0).transform_point(DVec3::from(rig.linear_stage.look_at_mm));
        assert!(far.x.abs() < 0.01 && far.y.abs() < 0.01 && (far.z - 450.0).abs() < 0.01, "{far:?}");
    }
}
