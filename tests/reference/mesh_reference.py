#!/usr/bin/env python3
"""Independent reference values for the mesh tests, computed with trimesh (and numpy).

Run: python3 tests/reference/mesh_reference.py ../shared/data > /tmp/ref.json
The numbers in tests/integration/mesh.rs were produced by this script with trimesh 4.x.
Diameter: brute-force max pairwise vertex distance (scipy pdist), the BOP definition.
"""
import json, sys, os
import numpy as np
import trimesh
from scipy.spatial.distance import pdist
from scipy.spatial import ConvexHull

root = sys.argv[1]
files = [
    "meshes/oasis_nist/NIST_Test_Artifact_ver3b.stl",
    "meshes/oasis_nist/BlockWithHole.stl",
    "meshes/oasis_nist/Parameter_quality_nut_1.stl",
    "meshes/oasis_nist/Subminiature_Tensile_Bar_Blank_1.stl",
    "meshes/oasis_nist/Spiral_lattice_cone_1.stl",
    "meshes/trimesh/20mm-xyz-cube.stl",
    "meshes/trimesh/angle_block.STL",
    "meshes/trimesh/featuretype.STL",
    "meshes/trimesh/idler_riser.STL",
    "meshes/trimesh/plate_holes.STL",
    "meshes/trimesh/octagonal_pocket.stl",
    "meshes/trimesh/octagonal_pocket.ply",
    "meshes/trimesh/1002_tray_bottom.STL",
    "meshes/trimesh/featuretype.ply",
    "meshes/assimp/Spider_ascii.stl",
    "meshes/assimp/cube_binary.ply",
]
out = {}
for f in files:
    m = trimesh.load(os.path.join(root, f), force="mesh", process=False)
    v = np.unique(np.asarray(m.vertices, dtype=np.float64), axis=0)
    hull = v[ConvexHull(v).vertices] if len(v) > 3 else v
    d = float(pdist(hull).max())
    mm = trimesh.load(os.path.join(root, f), force="mesh")  # merged vertices for watertightness
    out[f] = {
        "triangles": int(len(m.faces)),
        "bbox_min": m.bounds[0].tolist(),
        "bbox_max": m.bounds[1].tolist(),
        "diameter": d,
        "area": float(m.area),
        "watertight": bool(mm.is_watertight),
        "volume": float(abs(mm.volume)) if mm.is_watertight else None,
        "center_mass": mm.center_mass.tolist() if mm.is_watertight else None,
    }

# glTF (metres, node transforms applied by trimesh's scene graph) and OBJ.
for f in ["gltf/khronos_Box_embedded/Box.gltf", "gltf/BoxTextured/glTF/BoxTextured.gltf",
          "gltf/BoxTextured/glTF-Binary/BoxTextured.glb", "gltf/Duck/glTF-Binary/Duck.glb",
          "gltf/Avocado/glTF/Avocado.gltf", "meshes/trimesh/fuze.obj", "meshes/trimesh/box.obj",
          "meshes/trimesh/BoxTextured.ply", "meshes/assimp/cube_uv.ply"]:
    s = trimesh.load(os.path.join(root, f))
    m = s.to_geometry() if hasattr(s, "to_geometry") else s
    scale = 1000.0 if f.startswith("gltf/") else 1.0
    v = np.asarray(m.vertices, dtype=np.float64) * scale
    out[f] = {
        "triangles": int(len(m.faces)),
        "bbox_min": v.min(axis=0).tolist(),
        "bbox_max": v.max(axis=0).tolist(),
        "diameter": float(pdist(v[ConvexHull(v).vertices]).max()),
        "area": float(m.area) * scale * scale,
    }
json.dump(out, open(os.environ.get("REF_OUT", "/dev/stdout"), "w"), indent=1)
