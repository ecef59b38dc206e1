//! Where a part can rest on the stage: as modelled, or on each face of its convex hull on
//! which it is statically stable, with the probability of landing there.
//!
//! A hull face is stable when the centre of mass, projected along the face normal, falls
//! inside the face. Probabilities follow the quasi-static model: the chance of first touching
//! the plane with a face is the solid angle it subtends at the centre of mass over 4 pi;
//! unstable faces roll onwards, so the stable ones are renormalised.

use glam::{DQuat, DVec3};
use photopose_render::mesh::Mesh;
use photopose_render::pose::Isometry3;
use serde::{Deserialize, Serialize};

use crate::DatasetError;

/// How parts are placed on the stage.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Resting {
    /// Upright as modelled (+z up), lifted onto the stage.
    #[default]
    AsModelled,
    /// One of the stable poses on a plane, drawn by probability.
    Stable,
}

/// One resting pose.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RestingPose {
    /// World (stage at angle 0) from model, resting on z = 0 with the model origin above the
    /// stage centre.
    pub world_from_model: Isometry3,
    /// Probability of this pose.
    pub probability: f64,
}

/// The as-modelled pose: lifted so the lowest point touches z = 0.
pub fn as_modelled(mesh: &Mesh) -> RestingPose {
    let (lo, _) = mesh.bbox();
    RestingPose { world_from_model: Isometry3::from_translation(DVec3::new(0.0, 0.0, -lo.z)), probability: 1.0 }
}

/// Solid angle of triangle (a, b, c) seen from the origin (Van Oosterom and Strackee).
fn solid_angle(a: DVec3, b: DVec3, c: DVec3) -> f64 {
    let (la, lb, lc) = (a.length(), b.length(), c.length());
    let num = a.dot(b.cross(c));
    let den = la * lb * lc + a.dot(b) * lc + a.dot(c) * lb + b.dot(c) * la;
    2.0 * num.atan2(den).abs()
}

/// Stable poses with probability at least `min_probability`, most likely first (their
/// probabilities renormalised to sum to 1).
pub fn stable_poses(mesh: &Mesh, min_probability: f64) -> Result<Vec<RestingPose>, DatasetError> {
    let bad = |m: String| DatasetError::Config { path: "mesh".into(), message: m };
    let props = mesh.properties();
    let com = DVec3::from(props.center_of_mass.ok_or_else(|| bad("stable poses need a closed mesh".into()))?);
    let mut pts: Vec<Vec<f64>> = mesh.positions.iter().map(|p| vec![p.x as f64, p.y as f64, p.z as f64]).collect();
    pts.sort_by(|a, b| a.partial_cmp(b).expect("finite"));
    pts.dedup();
    let hull = chull::ConvexHull::try_new(&pts, 1e-9 * props.diameter, None)
        .map_err(|e| bad(format!("convex hull: {e:?}")))?;
    let (verts, idx) = hull.vertices_indices();
    let v: Vec<DVec3> = verts.iter().map(|p| DVec3::new(p[0], p[1], p[2])).collect();
    // Outward triangles (the hull contains the centre of mass).
    let mut faces: Vec<(DVec3, f64, [DVec3; 3])> = Vec::new();
    for t in idx.chunks_exact(3) {
        let (a, b, c) = (v[t[0]], v[t[1]], v[t[2]]);
        let mut n = (b - a).cross(c - a);
        if n.length() < 1e-12 * props.diameter * props.diameter {
            continue;
        }
        let tri = if n.dot(a - com) < 0.0 {
            n = -n;
            [a, c, b]
        } else {
            [a, b, c]
        };
        let n = n.normalize();
        faces.push((n, n.dot(a), tri));
    }
    // Coplanar triangles form one face.
    let mut groups: Vec<(DVec3, f64, Vec<[DVec3; 3]>)> = Vec::new();
    for (n, d, tri) in faces {
        match groups.iter_mut().find(|g| g.0.dot(n) > 0.99985 && (g.1 - d).abs() < 1e-4 * props.diameter) {
            Some(g) => g.2.push(tri),
            None => groups.push((n, d, vec![tri])),
        }
    }
    let mut poses = Vec::new();
    let mut total = 0.0;
    for (n, d, tris) in &groups {
        let omega: f64 = tris.iter().map(|t| solid_angle(t[0] - com, t[1] - com, t[2] - com)).sum();
        // The centre of mass projected onto the face plane, inside one of its triangles?
        let p = com + (d - n.dot(com)) * *n;
        let inside = tris.iter().any(|t| {
            let e = [(t[1] - t[0]).cross(p - t[0]), (t[2] - t[1]).cross(p - t[1]), (t[0] - t[2]).cross(p - t[2])];
            e.iter().all(|e| e.dot(*n) >= -1e-9 * props.diameter * props.diameter)
        });
        if inside {
            total += omega;
            poses.push((*n, omega));
        }
    }
    if poses.is_empty() {
        return Err(bad("no stable resting face found".into()));
    }
    let mut out: Vec<RestingPose> = poses
        .into_iter()
        .map(|(n, omega)| {
            let rot = DQuat::from_rotation_arc(n, DVec3::NEG_Z);
            let low = mesh.positions.iter().map(|p| (rot * p.as_dvec3()).z).fold(f64::INFINITY, f64::min);
            RestingPose {
                world_from_model: Isometry3::new(rot, DVec3::new(0.0, 0.0, -low)),
                probability: omega / total,
            }
        })
        .filter(|r| r.probability >= min_probability)
        .collect();
    out.sort_by(|a, b| b.probability.total_cmp(&a.probability));
    let kept: f64 = out.iter().map(|r| r.probability).sum();
    for r in &mut out {
        r.probability /= kept;
    }
    Ok(out)
}

/// Pick the pose a uniform draw `u` in [0, 1) lands on.
pub fn pick(poses: &[RestingPose], u: f64) -> usize {
    let mut acc = 0.0;
    for (i, p) in poses.iter().enumerate() {
        acc += p.probability;
        if u < acc {
            return i;
        }
    }
    poses.len() - 1
}

#[cfg(test)]
mod tests {
    use super::*;

    fn boxed(sx: f32, sy: f32, sz: f32) -> Mesh {
        Mesh::cuboid(glam::Vec3::ZERO, glam::Vec3::new(sx, sy, sz))
    }

    #[test]
    fn a_box_rests_on_its_six_faces_the_largest_most_often() {
        let m = boxed(10.0, 20.0, 30.0);
        let poses = stable_poses(&m, 0.0).unwrap();
        assert_eq!(poses.len(), 6);
        assert!((poses.iter().map(|p| p.probability).sum::<f64>() - 1.0).abs() < 1e-9);
        // Most likely: lying on a 20 x 30 face, i.e. 10 mm tall.
        let top = poses[0];
        let zs: Vec<f64> = m.positions.iter().map(|p| top.world_from_model.transform_point(p.as_dvec3()).z).collect();
        let (lo, hi) = zs.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &z| (a.min(z), b.max(z)));
        assert!(lo.abs() < 1e-9 && (hi - 10.0).abs() < 1e-6, "{lo} {hi}");
        // Opposite faces are equally likely.
        assert!((poses[0].probability - poses[1].probability).abs() < 1e-9);
        assert!(poses[0].probability > poses[5].probability);
        assert_eq!(pick(&poses, 0.0), 0);
        assert_eq!(pick(&poses, 0.999_999), 5);
    }

    #[test]
    fn the_pyramid_rests_mostly_on_its_base() {
        let (_, pyramid) = crate::artefacts::all().remove(0);
        let poses = stable_poses(&pyramid, 0.01).unwrap();
        let base = poses.iter().find(|p| p.world_from_model.rotation.angle_between(DQuat::IDENTITY) < 1e-6).unwrap();
        assert!(base.probability > 0.2, "{poses:?}");
        // Its broad base is the likeliest face; standing on the small top is the rarest kind.
        assert_eq!(poses[0], *base);
        let upside_down = poses.iter().find(|p| (p.world_from_model.rotation * DVec3::Z).z < -0.99);
        assert!(upside_down.is_none_or(|u| u.probability < 0.1 * base.probability), "{poses:?}");
    }
}
