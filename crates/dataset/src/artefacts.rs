//! The bundled test artefacts, generated here: closed triangle meshes in millimetres, each
//! 20 to 100 mm across and without rotational or mirror symmetry, resting on z = 0 with the
//! build direction +z and the model origin at the centre of the footprint.
//!
//! Shapes are unions of closed prisms (extruded polygons, with holes) that touch only along
//! faces, never sharing vertices, so every shell is watertight and the volumes add up.
//!
//! | name | what |
//! |---|---|
//! | `pyramid` | four stacked square steps, a pin in one corner and a tab on one side |
//! | `am_artefact` | an AM test plate: through-holes, pins, a staircase, a ramp, a hollow boss |
//! | `freeform` | a block whose top is a smooth asymmetric freeform surface |
//! | `thin_wall` | thin straight walls of three heights, a curved wall and a square tube on a plate |

use std::f64::consts::TAU;

use glam::{DVec2, DVec3, Vec3};
use photopose_render::mesh::{Group, Material, Mesh};
use serde::{Deserialize, Serialize};

/// Metadata of a bundled artefact (stored in `assets/artefacts/artefacts.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ArtefactInfo {
    /// Short name (the file is `{name}.stl`).
    pub name: String,
    /// What it is.
    pub description: String,
    /// Symmetries: empty for none (the metrics then compare poses directly). Otherwise BOP's
    /// `symmetries_discrete` (4x4 row-major model_from_model transforms, mm).
    pub symmetries_discrete: Vec<[f64; 16]>,
}

/// The four artefacts, in a fixed order.
pub fn all() -> Vec<(ArtefactInfo, Mesh)> {
    let info =
        |name: &str, d: &str| ArtefactInfo { name: name.into(), description: d.into(), symmetries_discrete: vec![] };
    vec![
        (info("pyramid", "stepped pyramid, 64 mm square, 4 steps of 8 mm, corner pin and side tab"), pyramid()),
        (
            info("am_artefact", "AM test plate 90 x 70 mm: through-holes, pins, staircase, ramp, hollow boss"),
            am_artefact(),
        ),
        (info("freeform", "70 x 50 mm block with a smooth asymmetric freeform top"), freeform()),
        (
            info("thin_wall", "60 mm plate with 1.2 mm walls of three heights, a curved wall and a square tube"),
            thin_wall(),
        ),
    ]
}

/// Accumulates closed shells into one mesh.
#[derive(Default)]
struct Builder {
    positions: Vec<Vec3>,
    triangles: Vec<[u32; 3]>,
}

fn signed_area(p: &[DVec2]) -> f64 {
    (0..p.len()).map(|i| p[i].perp_dot(p[(i + 1) % p.len()])).sum::<f64>() / 2.0
}

/// A regular polygon approximating a circle (counter-clockwise).
fn circle(c: DVec2, r: f64, n: usize) -> Vec<DVec2> {
    (0..n).map(|i| c + r * DVec2::from_angle(TAU * i as f64 / n as f64)).collect()
}

fn rect(c: DVec2, w: f64, h: f64) -> Vec<DVec2> {
    let (a, b) = (w / 2.0, h / 2.0);
    vec![c + DVec2::new(-a, -b), c + DVec2::new(a, -b), c + DVec2::new(a, b), c + DVec2::new(-a, b)]
}

impl Builder {
    /// Extrude `outer` (any orientation) minus `holes` from z0 to z1, then map every
    /// vertex through `to_model` (a rigid map; orientation is preserved).
    fn extrude_with(
        &mut self,
        outer: &[DVec2],
        holes: &[Vec<DVec2>],
        z0: f64,
        z1: f64,
        to_model: impl Fn(DVec3) -> DVec3,
    ) {
        let mut rings: Vec<Vec<DVec2>> = vec![outer.to_vec()];
        rings.extend(holes.iter().cloned());
        // Outer ring counter-clockwise, holes clockwise: then every wall faces outwards.
        for (k, r) in rings.iter_mut().enumerate() {
            if (signed_area(r) > 0.0) != (k == 0) {
                r.reverse();
            }
        }
        let flat: Vec<[f64; 2]> = rings.iter().flatten().map(|p| [p.x, p.y]).collect();
        let mut hole_idx = Vec::new();
        let mut at = 0u32;
        for r in &rings[..rings.len() - 1] {
            at += r.len() as u32;
            hole_idx.push(at);
        }
        let mut tris: Vec<u32> = Vec::new();
        earcut::Earcut::<f64>::new().earcut(flat.iter().copied(), &hole_idx, &mut tris);
        let n = flat.len() as u32;
        let base = self.positions.len() as u32;
        for z in [z0, z1] {
            for p in &flat {
                self.positions.push(to_model(DVec3::new(p[0], p[1], z)).as_vec3());
            }
        }
        for t in tris.chunks_exact(3) {
            let (a, b, c) = (t[0], t[1], t[2]);
            let (pa, pb, pc) = (flat[a as usize], flat[b as usize], flat[c as usize]);
            let ccw = (pb[0] - pa[0]) * (pc[1] - pa[1]) - (pb[1] - pa[1]) * (pc[0] - pa[0]) > 0.0;
            let (b, c) = if ccw { (b, c) } else { (c, b) };
            self.triangles.push([base + n + a, base + n + b, base + n + c]); // top, +z
            self.triangles.push([base + a, base + c, base + b]); // bottom, -z
        }
        let mut start = 0u32;
        for r in &rings {
            let m = r.len() as u32;
            for i in 0..m {
                let (i0, i1) = (start + i, start + (i + 1) % m);
                let (b0, b1, t0, t1) = (base + i0, base + i1, base + n + i0, base + n + i1);
                self.triangles.push([b0, b1, t1]);
                self.triangles.push([b0, t1, t0]);
            }
            start += m;
        }
    }

    fn extrude(&mut self, outer: &[DVec2], holes: &[Vec<DVec2>], z0: f64, z1: f64) {
        self.extrude_with(outer, holes, z0, z1, |p| p);
    }

    /// A profile in the (x, z) plane extruded along y from y0 to y1.
    fn extrude_profile_y(&mut self, profile_xz: &[DVec2], y0: f64, y1: f64) {
        // Rotation about x by +90 degrees maps (x, y, z) to (x, -z, y): the profile's second
        // coordinate becomes z and the extrusion runs along -y; start at -y0.
        self.extrude_with(profile_xz, &[], -y1, -y0, |p| DVec3::new(p.x, -p.z, p.y));
    }

    /// A block over [x0, x1] x [y0, y1] from z = 0 up to the height field `top`, sampled on an
    /// nx x ny grid: top grid, four walls and a flat bottom, one closed shell.
    fn heightfield(
        &mut self,
        (x0, x1): (f64, f64),
        (y0, y1): (f64, f64),
        nx: usize,
        ny: usize,
        top: impl Fn(f64, f64) -> f64,
    ) {
        let base = self.positions.len() as u32;
        let (w, h) = (nx + 1, ny + 1);
        let xy = |i: usize, j: usize| (x0 + (x1 - x0) * i as f64 / nx as f64, y0 + (y1 - y0) * j as f64 / ny as f64);
        for j in 0..h {
            for i in 0..w {
                let (x, y) = xy(i, j);
                self.positions.push(Vec3::new(x as f32, y as f32, top(x, y) as f32));
            }
        }
        let top_id = |i: usize, j: usize| base + (j * w + i) as u32;
        for j in 0..ny {
            for i in 0..nx {
                let (a, b, c, d) = (top_id(i, j), top_id(i + 1, j), top_id(i + 1, j + 1), top_id(i, j + 1));
                self.triangles.push([a, b, c]);
                self.triangles.push([a, c, d]);
            }
        }
        // Boundary loop counter-clockwise seen from above, and its copy at z = 0.
        let mut ring: Vec<(usize, usize)> = (0..nx).map(|i| (i, 0)).collect();
        ring.extend((0..ny).map(|j| (nx, j)));
        ring.extend((1..=nx).rev().map(|i| (i, ny)));
        ring.extend((1..=ny).rev().map(|j| (0, j)));
        let bottom = self.positions.len() as u32;
        for &(i, j) in &ring {
            let (x, y) = xy(i, j);
            self.positions.push(Vec3::new(x as f32, y as f32, 0.0));
        }
        let m = ring.len();
        for k in 0..m {
            let (t0, t1) = (top_id(ring[k].0, ring[k].1), top_id(ring[(k + 1) % m].0, ring[(k + 1) % m].1));
            let (b0, b1) = (bottom + k as u32, bottom + ((k + 1) % m) as u32);
            self.triangles.push([b0, b1, t1]);
            self.triangles.push([b0, t1, t0]);
        }
        // Bottom: a fan over the (convex) boundary rectangle, facing -z.
        let flat: Vec<[f64; 2]> = ring.iter().map(|&(i, j)| [xy(i, j).0, xy(i, j).1]).collect();
        let mut tris: Vec<u32> = Vec::new();
        earcut::Earcut::<f64>::new().earcut(flat.iter().copied(), &[] as &[u32], &mut tris);
        for t in tris.chunks_exact(3) {
            let (pa, pb, pc) = (flat[t[0] as usize], flat[t[1] as usize], flat[t[2] as usize]);
            let ccw = (pb[0] - pa[0]) * (pc[1] - pa[1]) - (pb[1] - pa[1]) * (pc[0] - pa[0]) > 0.0;
            let (b, c) = if ccw { (t[1], t[2]) } else { (t[2], t[1]) };
            self.triangles.push([bottom + t[0], bottom + c, bottom + b]);
        }
    }

    fn finish(self) -> Mesh {
        let count = self.triangles.len() as u32;
        Mesh {
            positions: self.positions,
            triangles: self.triangles,
            groups: vec![Group { start: 0, count, material: 0 }],
            materials: vec![Material::default()],
            ..Default::default()
        }
    }
}

/// The rotation stage's disc: a cylinder of `radius` from z = -height to 0.
pub fn stage_disc(radius: f64, height: f64) -> Mesh {
    let mut b = Builder::default();
    b.extrude(&circle(DVec2::ZERO, radius, 96), &[], -height, 0.0);
    b.finish()
}

fn pyramid() -> Mesh {
    let mut b = Builder::default();
    for (k, side) in [64.0, 48.0, 32.0, 16.0].iter().enumerate() {
        b.extrude(&rect(DVec2::ZERO, *side, *side), &[], 8.0 * k as f64, 8.0 * (k + 1) as f64);
    }
    // A pin on the first step's corner and a tab on its -x side break every symmetry.
    b.extrude(&circle(DVec2::new(28.0, 28.0), 3.0, 40), &[], 8.0, 18.0);
    b.extrude(&rect(DVec2::new(-28.0, 6.0), 5.0, 10.0), &[], 8.0, 13.0);
    b.finish()
}

fn am_artefact() -> Mesh {
    let mut b = Builder::default();
    let holes = vec![
        circle(DVec2::new(-32.0, 22.0), 4.0, 48),
        circle(DVec2::new(-32.0, -2.0), 2.5, 40),
        circle(DVec2::new(-32.0, -22.0), 1.5, 32),
    ];
    b.extrude(&rect(DVec2::ZERO, 90.0, 70.0), &holes, 0.0, 6.0);
    // Pins of three diameters and heights.
    for (x, d, h) in [(-16.0, 4.0, 6.0), (-6.0, 6.0, 10.0), (6.0, 8.0, 14.0)] {
        b.extrude(&circle(DVec2::new(x, 25.0), d / 2.0, 48), &[], 6.0, 6.0 + h);
    }
    // A staircase of four 2 mm steps, 8 mm deep each, along +x (profile in x-z).
    let mut stairs = vec![DVec2::new(10.0, 6.0)];
    for k in 0..4 {
        let x = 10.0 + 8.0 * k as f64;
        let z = 6.0 + 2.0 * (k + 1) as f64;
        stairs.push(DVec2::new(x, z));
        stairs.push(DVec2::new(x + 8.0, z));
    }
    stairs.push(DVec2::new(42.0, 6.0));
    stairs.dedup();
    // Close the polygon at the base: (10, 6) -> (10, 8) -> ... -> (42, 14) -> (42, 6).
    b.extrude_profile_y(&stairs, -30.0, -14.0);
    // A 20 degree ramp.
    let run = 24.0;
    b.extrude_profile_y(
        &[
            DVec2::new(-20.0, 6.0),
            DVec2::new(-20.0 + run, 6.0),
            DVec2::new(-20.0 + run, 6.0 + run * 20f64.to_radians().tan()),
        ],
        -30.0,
        -18.0,
    );
    // A hollow boss off centre.
    b.extrude(&circle(DVec2::new(28.0, 14.0), 7.0, 64), &[circle(DVec2::new(28.0, 14.0), 4.0, 48)], 6.0, 16.0);
    b.finish()
}

fn freeform() -> Mesh {
    let mut b = Builder::default();
    let bump = |x: f64, y: f64, cx: f64, cy: f64, s: f64, h: f64| {
        h * (-((x - cx).powi(2) + (y - cy).powi(2)) / (2.0 * s * s)).exp()
    };
    b.heightfield((-35.0, 35.0), (-25.0, 25.0), 140, 100, |x, y| {
        4.0 + bump(x, y, -12.0, 6.0, 9.0, 14.0)
            + bump(x, y, 16.0, -8.0, 7.0, 8.0)
            + bump(x, y, 22.0, 14.0, 4.0, 5.0)
            + 2.5 * (x / 9.0).sin() * (y / 13.0 + 0.7).cos()
            + 0.04 * x
            + 3.0
    });
    b.finish()
}

fn thin_wall() -> Mesh {
    let mut b = Builder::default();
    b.extrude(&rect(DVec2::ZERO, 60.0, 60.0), &[], 0.0, 3.0);
    let t = 1.2;
    for (k, h) in [10.0, 15.0, 20.0].iter().enumerate() {
        let y = 18.0 - 8.0 * k as f64;
        b.extrude(&rect(DVec2::new(4.0, y), 40.0 - 6.0 * k as f64, t), &[], 3.0, 3.0 + h);
    }
    // A curved wall: an annular sector from 200 to 320 degrees about (0, -8).
    let (c, r0, r1) = (DVec2::new(0.0, -8.0), 18.0, 18.0 + t);
    let n = 48;
    let arc =
        |r: f64| (0..=n).map(move |i| c + r * DVec2::from_angle((200.0 + 120.0 * i as f64 / n as f64).to_radians()));
    let mut sector: Vec<DVec2> = arc(r1).collect();
    sector.extend(arc(r0).collect::<Vec<_>>().into_iter().rev());
    b.extrude(&sector, &[], 3.0, 15.0);
    // A square tube.
    b.extrude(
        &rect(DVec2::new(-20.0, -2.0), 10.0, 10.0),
        &[rect(DVec2::new(-20.0, -2.0), 10.0 - 2.0 * t, 10.0 - 2.0 * t)],
        3.0,
        15.0,
    );
    b.finish()
}

/// A mesh as binary STL bytes (deterministic: an 80-byte header naming photopose).
pub fn stl_bytes(mesh: &Mesh) -> Vec<u8> {
    let tris = mesh.triangles.iter().map(|t| {
        let v = t.map(|i| mesh.positions[i as usize]);
        let n = (v[1] - v[0]).cross(v[2] - v[0]).normalize_or_zero();
        stl_io::Triangle {
            normal: stl_io::Normal::new(n.to_array()),
            vertices: v.map(|p| stl_io::Vertex::new(p.to_array())),
        }
    });
    let mut out = Vec::new();
    stl_io::write_stl(&mut out, tris).expect("writing to memory");
    out
}

/// Mean distance (capped at `cap` mm) from surface samples of `mesh` to the nearest sample of
/// `mesh` transformed by `m` (a rigid or mirror map about the bounding-box centre in x, y):
/// near 0 for a symmetry of the shape.
pub fn symmetry_residual(mesh: &Mesh, m: glam::DMat3, samples: usize, cap: f64) -> f64 {
    let (lo, hi) = mesh.bbox();
    let c = (lo + hi) * 0.5;
    let c = DVec3::new(c.x, c.y, 0.0);
    let pts = surface_samples(mesh, samples);
    let moved: Vec<DVec3> = pts.iter().map(|p| c + m * (*p - c)).collect();
    let cell = cap;
    let key = |p: DVec3| ((p.x / cell).floor() as i64, (p.y / cell).floor() as i64, (p.z / cell).floor() as i64);
    let mut grid: std::collections::HashMap<(i64, i64, i64), Vec<DVec3>> = std::collections::HashMap::new();
    for p in &pts {
        grid.entry(key(*p)).or_default().push(*p);
    }
    let mut sum = 0.0;
    for q in &moved {
        let (i, j, k) = key(*q);
        let mut best = cap;
        for di in -1..=1 {
            for dj in -1..=1 {
                for dk in -1..=1 {
                    for p in grid.get(&(i + di, j + dj, k + dk)).into_iter().flatten() {
                        best = best.min(p.distance(*q));
                    }
                }
            }
        }
        sum += best;
    }
    sum / moved.len() as f64
}

/// Area-weighted points on the surface, from a fixed seed (deterministic).
fn surface_samples(mesh: &Mesh, n: usize) -> Vec<DVec3> {
    use rand::{RngExt, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    let tri: Vec<[DVec3; 3]> =
        mesh.triangles.iter().map(|t| t.map(|i| mesh.positions[i as usize].as_dvec3())).collect();
    let mut cdf = Vec::with_capacity(tri.len());
    let mut acc = 0.0;
    for t in &tri {
        acc += 0.5 * (t[1] - t[0]).cross(t[2] - t[0]).length();
        cdf.push(acc);
    }
    (0..n)
        .map(|_| {
            let r = rng.random::<f64>() * acc;
            let k = cdf.partition_point(|&c| c < r).min(tri.len() - 1);
            let (mut u, mut v) = (rng.random::<f64>(), rng.random::<f64>());
            if u + v > 1.0 {
                (u, v) = (1.0 - u, 1.0 - v);
            }
            let t = tri[k];
            t[0] + u * (t[1] - t[0]) + v * (t[2] - t[0])
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn artefacts_are_closed_sized_and_asymmetric() {
        for (info, mesh) in all() {
            let p = mesh.properties();
            assert!(p.closed, "{} is not closed", info.name);
            assert!(p.volume.unwrap() > 0.0, "{}: volume {:?}", info.name, p.volume);
            let extent = p.size.iter().copied().fold(0.0, f64::max);
            assert!((20.0..=100.0).contains(&extent), "{}: {extent} mm across", info.name);
            assert!(p.bbox_min[2].abs() < 1e-6, "{} does not rest on z = 0", info.name);
            // Rotations about the build axis and mirror images do not map it onto itself.
            let rz = |deg: f64| glam::DMat3::from_rotation_z(deg.to_radians());
            let mirrors = [
                glam::DMat3::from_diagonal(DVec3::new(-1.0, 1.0, 1.0)),
                glam::DMat3::from_diagonal(DVec3::new(1.0, -1.0, 1.0)),
            ];
            for (k, m) in
                [rz(90.0), rz(180.0), rz(270.0), mirrors[0], mirrors[1], mirrors[0] * rz(90.0), mirrors[1] * rz(90.0)]
                    .into_iter()
                    .enumerate()
            {
                let r = symmetry_residual(&mesh, m, 6000, 2.0);
                assert!(r > 0.15, "{}: candidate symmetry {k} leaves only {r} mm", info.name);
            }
            // Sanity of the test itself: the identity is a symmetry.
            assert!(symmetry_residual(&mesh, glam::DMat3::IDENTITY, 6000, 2.0) < 0.05);
        }
    }

    #[test]
    fn the_pyramid_has_the_stated_volume() {
        let v = pyramid().properties().volume.unwrap();
        let steps = 8.0 * (64.0f64 * 64.0 + 48.0 * 48.0 + 32.0 * 32.0 + 16.0 * 16.0);
        let pin = 10.0 * 40.0 / 2.0 * 9.0 * (TAU / 40.0).sin();
        let tab = 5.0 * 10.0 * 5.0;
        assert!((v - steps - pin - tab).abs() < 1e-3 * v, "{v} vs {}", steps + pin + tab);
    }
}
