//! Every real mesh file loads with the values an independent tool computes.
//!
//! `tests/reference/meshes.json` was produced by `tests/reference/mesh_reference.py` with
//! trimesh 4 and scipy: triangle counts, bounding boxes, areas, watertightness, volumes and
//! centres of mass from trimesh; diameters as the brute-force maximum pairwise distance
//! over the convex hull's vertices.

use photopose_render::mesh::{LoadOptions, MeshErrorKind, Units, load_mesh};

use crate::common::{data, repo_root};

fn reference() -> serde_json::Map<String, serde_json::Value> {
    let text = std::fs::read_to_string(repo_root().join("tests/reference/meshes.json")).unwrap();
    serde_json::from_str(&text).unwrap()
}

fn close(a: f64, b: f64, rel: f64) -> bool {
    (a - b).abs() <= rel * b.abs().max(1e-9)
}

#[test]
fn every_real_mesh_matches_the_reference() {
    for (file, r) in reference() {
        let (mesh, report) = load_mesh(&data(&file), &LoadOptions::default()).unwrap_or_else(|e| panic!("{e}"));
        let p = mesh.properties();
        let n = r["triangles"].as_u64().unwrap() as usize;
        // trimesh keeps degenerate faces; photopose drops and counts them.
        assert_eq!(p.triangles + report.degenerate_dropped, n, "{file}");
        for k in 0..3 {
            let (lo, hi) = (r["bbox_min"][k].as_f64().unwrap(), r["bbox_max"][k].as_f64().unwrap());
            let tol = 1e-6 * p.diameter;
            assert!((p.bbox_min[k] - lo).abs() <= tol && (p.bbox_max[k] - hi).abs() <= tol, "{file} bbox");
        }
        assert!(close(p.diameter, r["diameter"].as_f64().unwrap(), 1e-6), "{file} diameter {}", p.diameter);
        assert!(close(p.area, r["area"].as_f64().unwrap(), 1e-5), "{file} area {}", p.area);
        if let Some(w) = r.get("watertight").and_then(|v| v.as_bool()) {
            // trimesh keeps featuretype.ply's vertices split by normal; welded, it is the
            // same closed solid as featuretype.STL.
            let expect = w || file.ends_with("featuretype.ply");
            assert_eq!(p.closed, expect, "{file} closed ({} boundary, {} bad edges)", p.boundary_edges, p.bad_edges);
            if let Some(v) = r["volume"].as_f64() {
                assert!(close(p.volume.unwrap(), v, 1e-6), "{file} volume {:?} vs {v}", p.volume);
                let com = r["center_mass"].as_array().unwrap();
                for (k, c) in com.iter().enumerate().take(3) {
                    let c = c.as_f64().unwrap();
                    assert!((p.center_of_mass.unwrap()[k] - c).abs() < 1e-6 * p.diameter, "{file} com");
                }
            }
        }
    }
}

#[test]
fn the_nist_artefact_is_a_closed_solid() {
    let (mesh, report) =
        load_mesh(&data("meshes/oasis_nist/NIST_Test_Artifact_ver3b.stl"), &LoadOptions::default()).unwrap();
    assert_eq!(report.units, Units::Mm);
    let p = mesh.properties();
    assert!(p.closed && !p.inward);
    assert_eq!(p.triangles, 7392);
    // 100 mm square artefact rotated 45 degrees: 100 * sqrt(2) across.
    assert!((p.size[0] - 141.4214).abs() < 1e-3 && (p.size[2] - 17.0).abs() < 1e-9);
}

#[test]
fn unit_override_scales_to_mm() {
    let f = data("meshes/trimesh/plate_holes.STL");
    let (mm, _) = load_mesh(&f, &LoadOptions::default()).unwrap();
    let (inch, rep) = load_mesh(&f, &LoadOptions { units: Some(Units::In), ..Default::default() }).unwrap();
    assert_eq!(rep.units, Units::In);
    assert!(close(inch.diameter(), mm.diameter() * 25.4, 1e-6));
    // glTF defaults to metres.
    let (b, rep) = load_mesh(&data("gltf/khronos_Box_embedded/Box.gltf"), &LoadOptions::default()).unwrap();
    assert_eq!(rep.units, Units::M);
    assert!(close(b.diameter(), 1000.0 * 3f64.sqrt(), 1e-6));
}

#[test]
fn textures_load_including_names_with_spaces() {
    // fuze.obj.mtl: `map_Kd fuze uv.jpg`.
    let (m, rep) = load_mesh(&data("meshes/trimesh/fuze.obj"), &LoadOptions::default()).unwrap();
    assert!(rep.missing_textures.is_empty());
    let tex = m.materials.iter().find_map(|m| m.base_color_texture.clone()).expect("fuze texture");
    assert!(tex.width() > 100 && m.uvs.is_some());
    for f in ["gltf/BoxTextured/glTF/BoxTextured.gltf", "gltf/BoxTextured/glTF-Binary/BoxTextured.glb"] {
        let (m, _) = load_mesh(&data(f), &LoadOptions::default()).unwrap();
        let tex = m.materials.iter().find_map(|m| m.base_color_texture.clone()).expect("Cesium logo");
        assert_eq!((tex.width(), tex.height()), (211, 211), "{f}");
        assert!(m.uvs.is_some());
    }
    // A texture the MTL names but that is not there: the mesh loads, the report says so.
    let (_, rep) = load_mesh(&data("obj/tobj/cornell_box.obj"), &LoadOptions::default()).unwrap();
    assert_eq!(rep.missing_textures.len(), 2, "{:?}", rep.missing_textures);
    assert!(rep.missing_textures[0].contains("this diffuse texture has spaces.jpg"));
}

#[test]
fn duck_node_transforms_are_applied() {
    // Duck.glb's mesh sits under a node with a 0.01 scale and rotation; without the node
    // transform the bbox would be ~100x larger.
    let (m, _) = load_mesh(&data("gltf/Duck/glTF-Binary/Duck.glb"), &LoadOptions::default()).unwrap();
    let p = m.properties();
    assert!(p.diameter > 1500.0 && p.diameter < 2500.0, "{}", p.diameter);
}

#[test]
fn broken_inputs_are_clear_errors() {
    let err = load_mesh(&data("obj/tobj/invalid_index.obj"), &LoadOptions::default()).unwrap_err();
    assert!(err.to_string().contains("invalid_index.obj"), "{err}");
    let dir = tempfile::tempdir().unwrap();
    // Truncated binary STL.
    let full = std::fs::read(data("meshes/oasis_nist/NIST_Test_Artifact_ver3b.stl")).unwrap();
    let cut = dir.path().join("cut.stl");
    std::fs::write(&cut, &full[..full.len() - 100]).unwrap();
    let err = load_mesh(&cut, &LoadOptions::default()).unwrap_err();
    assert!(matches!(err.kind, MeshErrorKind::TruncatedStl { triangles: 7392, .. }), "{err}");
    assert!(err.to_string().starts_with(&cut.display().to_string()));
    // Empty file.
    let empty = dir.path().join("empty.stl");
    std::fs::write(&empty, b"").unwrap();
    assert!(load_mesh(&empty, &LoadOptions::default()).is_err());
    // NaN in an ASCII STL.
    let nan = dir.path().join("nan.stl");
    std::fs::write(&nan, "solid x\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 1 0 0\nvertex NaN 1 0\nendloop\nendfacet\nendsolid x\n").unwrap();
    let err = load_mesh(&nan, &LoadOptions::default()).unwrap_err();
    assert!(matches!(err.kind, MeshErrorKind::NonFinite { .. } | MeshErrorKind::Parse(_)), "{err}");
    // Size limit.
    let err = load_mesh(
        &data("meshes/oasis_nist/NIST_Test_Artifact_ver3b.stl"),
        &LoadOptions { max_triangles: 100, ..Default::default() },
    )
    .unwrap_err();
    assert!(matches!(err.kind, MeshErrorKind::TooLarge(_)), "{err}");
    // glTF pointing outside its folder.
    let g = std::fs::read_to_string(data("gltf/BoxTextured/glTF/BoxTextured.gltf")).unwrap();
    let evil = dir.path().join("evil.gltf");
    std::fs::write(&evil, g.replace("\"BoxTextured0.bin\"", "\"../../etc/passwd\"")).unwrap();
    let err = load_mesh(&evil, &LoadOptions::default()).unwrap_err();
    assert!(matches!(err.kind, MeshErrorKind::UnsafeUri(_)), "{err}");
    let evil2 = dir.path().join("evil2.gltf");
    std::fs::write(&evil2, g.replace("\"BoxTextured0.bin\"", "\"https://example.com/x.bin\"")).unwrap();
    assert!(matches!(load_mesh(&evil2, &LoadOptions::default()).unwrap_err().kind, MeshErrorKind::UnsafeUri(_)));
}

/// PLY in both binary byte orders (written here from the real cube_binary.ply's geometry).
#[test]
fn ply_both_endiannesses_and_polygons() {
    let (cube, _) = load_mesh(&data("meshes/assimp/cube_binary.ply"), &LoadOptions::default()).unwrap();
    let dir = tempfile::tempdir().unwrap();
    for (fmt, be) in [("binary_big_endian", true), ("binary_little_endian", false)] {
        // Quads: pair up the cube's triangles into 6 faces of 4 corners where possible is
        // file-specific, so write each triangle pair as one quad-less face list instead and
        // add one explicit quad.
        let mut bytes = format!(
            "ply\nformat {fmt} 1.0\nelement vertex {}\nproperty float x\nproperty float y\nproperty float z\nproperty uchar red\nproperty uchar green\nproperty uchar blue\nelement face {}\nproperty list uchar int vertex_indices\nend_header\n",
            cube.positions.len() + 4,
            cube.triangles.len() + 1
        )
        .into_bytes();
        let f32b = |v: f32| if be { v.to_be_bytes() } else { v.to_le_bytes() };
        let i32b = |v: i32| if be { v.to_be_bytes() } else { v.to_le_bytes() };
        let quad = [[10.0f32, 0.0, 0.0], [11.0, 0.0, 0.0], [11.0, 1.0, 0.0], [10.0, 1.0, 0.0]];
        for p in cube.positions.iter().map(|p| p.to_array()).chain(quad) {
            for c in p {
                bytes.extend(f32b(c));
            }
            bytes.extend([255u8, 0, 0]);
        }
        for t in &cube.triangles {
            bytes.push(3);
            for &i in t {
                bytes.extend(i32b(i as i32));
            }
        }
        let n = cube.positions.len() as i32;
        bytes.push(4);
        for i in 0..4 {
            bytes.extend(i32b(n + i));
        }
        let f = dir.path().join(format!("{fmt}.ply"));
        std::fs::write(&f, bytes).unwrap();
        let (m, rep) = load_mesh(&f, &LoadOptions::default()).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(rep.polygons_triangulated, 1, "{fmt}");
        assert_eq!(m.triangles.len(), cube.triangles.len() + 2, "{fmt}");
        assert_eq!(&m.positions[..cube.positions.len()], &cube.positions[..], "{fmt}");
        assert_eq!(m.colors.as_ref().unwrap()[0], [1.0, 0.0, 0.0, 1.0], "{fmt}");
    }
}

/// cornell_box.obj uses negative (relative) face indices and an object with no faces.
/// trimesh 4 resolves them wrongly (its bbox tops out at y = 330); the values here come from
/// resolving the indices by hand (index -k is the k-th latest vertex): 18 quads, bbox
/// (0, 0, 0) to (556, 548.8, 559.2).
#[test]
fn obj_relative_indices() {
    let (m, _) = load_mesh(&data("obj/tobj/cornell_box.obj"), &LoadOptions::default()).unwrap();
    let p = m.properties();
    assert_eq!(p.triangles, 36);
    assert_eq!(p.bbox_min, [0.0, 0.0, 0.0]);
    for (a, b) in p.bbox_max.iter().zip([556.0, 548.8, 559.2]) {
        assert!((a - b).abs() < 1e-4, "{a} vs {b}");
    }
    assert!(m.groups.len() >= 7, "one group per object: {}", m.groups.len());
}

/// The small tobj and PLY edge cases, with counts read off the files by hand.
#[test]
fn obj_and_ply_edge_cases() {
    let load = |f: &str| load_mesh(&data(f), &LoadOptions::default());
    for f in ["obj/tobj/empty_name_triangle.obj", "obj/tobj/triangle.obj"] {
        let (m, _) = load(f).unwrap();
        assert_eq!(m.triangles.len(), 1, "{f}");
        assert_eq!(m.positions, vec![glam::Vec3::ZERO, glam::Vec3::X, glam::Vec3::Y]);
    }
    // Only line elements: no surface to render.
    let err = load("obj/tobj/lines.obj").unwrap_err();
    assert!(matches!(err.kind, MeshErrorKind::Empty), "{err}");
    let (m, _) = load("obj/tobj/triangle_colored.obj").unwrap();
    assert_eq!(m.colors.as_ref().unwrap()[..3], [[1.0, 0.0, 0.0, 1.0], [0.0, 1.0, 0.0, 1.0], [0.0, 0.0, 1.0, 1.0]]);
    // Two triangles, one quad (two triangles) and one triangle without UVs.
    let (m, _) = load("obj/tobj/quad.obj").unwrap();
    assert_eq!(m.triangles.len(), 5);
    assert!(m.uvs.is_none(), "one object lacks UVs, so UVs are not kept half-filled");
    let (m, _) = load("obj/tobj/quad_colored_merge.obj").unwrap();
    assert_eq!(m.triangles.len(), 2);
    assert_eq!(m.colors.as_ref().unwrap().len(), m.positions.len());
    // Blender PLY with quads, normals and UVs.
    let (m, rep) = load("meshes/trimesh/cube_blender_uv.ply").unwrap();
    assert_eq!((m.triangles.len(), rep.polygons_triangulated), (12, 6));
    assert!(m.normals.is_some() && m.uvs.is_some());
    assert!(m.properties().closed);
    // The same Duck is stored twice in the shared data.
    let (a, _) = load("meshes/trimesh/Duck.glb").unwrap();
    let (b, _) = load("gltf/Duck/glTF-Binary/Duck.glb").unwrap();
    assert_eq!(a.triangles.len(), b.triangles.len());
}
