# Render photopose scene descriptions (`photopose dataset describe`) with Blender Cycles.
#
#   blender -b --factory-startup -P scripts/cycles_render.py -- SCENES_DIR OUT_DIR [SAMPLES [BOUNCES]]
#
# CYCLES_PART_SURFACE (environment, JSON like the descriptions' "surface") replaces the
# part's surface, for measuring what the material changes.
# CYCLES_POINT_SHADOWS=0 (environment) renders the point lamps (the ring's) without
# shadows, as the rasteriser draws them (it shadows light 0 only), for measuring what their
# shadows change.
# BOUNCES (default 12) limits the light paths: 0 renders direct light only (no
# interreflection between the part's faces), for measuring what interreflection changes.
# Writes OUT_DIR/ID.exr per scene_ID.json: linear light, no tone mapping, the description's
# pinhole view. Blender's world is the camera's OpenCV frame (x right, y down, z forward) in
# millimetres; the Blender camera sits at the origin turned 180 degrees about x. Lights keep
# the rasteriser's units: a point light of intensity I gets 4 pi I watts (irradiance I / d^2
# at d mm), a directional light of irradiance E a sun of strength E; ambient is the world's
# radiance for every ray but camera rays, which see the background radiance. Existing
# renders are kept, so an interrupted run continues; each file is written under a temporary
# name and renamed. Runs inside Blender's Python (no numpy needed).
import json
import math
import os
import struct
import sys

import bpy
from mathutils import Matrix, Vector

argv = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else []
if len(argv) < 2:
    sys.exit("usage: blender -b --factory-startup -P cycles_render.py -- SCENES_DIR OUT_DIR [SAMPLES [BOUNCES]]")
scenes_dir, out_dir = argv[0], argv[1]
samples = int(argv[2]) if len(argv) > 2 else 128
bounces = int(argv[3]) if len(argv) > 3 else 12
point_shadows = os.environ.get("CYCLES_POINT_SHADOWS", "1") != "0"
part_surface = json.loads(os.environ["CYCLES_PART_SURFACE"]) if os.environ.get("CYCLES_PART_SURFACE") else None
os.makedirs(out_dir, exist_ok=True)


def read_stl(path):
    """Vertices (welded) and triangles of a binary or ASCII STL."""
    data = open(path, "rb").read()
    tris = []
    if len(data) >= 84 and 84 + 50 * struct.unpack_from("<I", data, 80)[0] == len(data):
        n = struct.unpack_from("<I", data, 80)[0]
        for i in range(n):
            v = struct.unpack_from("<9f", data, 84 + 50 * i + 12)
            tris.append((v[0:3], v[3:6], v[6:9]))
    else:
        pts = [tuple(map(float, l.split()[1:4])) for l in data.decode().splitlines() if l.strip().startswith("vertex")]
        tris = [tuple(pts[i:i + 3]) for i in range(0, len(pts) - 2, 3)]
    index, verts, faces = {}, [], []
    for t in tris:
        face = []
        for p in t:
            key = tuple(round(c, 5) for c in p)
            if key not in index:
                index[key] = len(verts)
                verts.append(p)
            face.append(index[key])
        if len(set(face)) == 3:
            faces.append(face)
    return verts, faces


def material(name, surface):
    m = bpy.data.materials.new(name)
    m.use_nodes = True
    bsdf = m.node_tree.nodes["Principled BSDF"]
    bsdf.inputs["Base Color"].default_value = (*surface["base_color"], 1.0)
    bsdf.inputs["Metallic"].default_value = surface["metallic"]
    bsdf.inputs["Roughness"].default_value = surface["roughness"]
    bsdf.inputs["Specular"].default_value = 0.5  # F0 = 0.04 for dielectrics, as the rasteriser
    return m


def body_object(path, name):
    verts, faces = read_stl(path)
    mesh = bpy.data.meshes.new(name)
    mesh.from_pydata(verts, [], faces)
    mesh.update()
    for p in mesh.polygons:
        p.use_smooth = True
    mesh.use_auto_smooth = True  # smooth within 30 degrees, sharp creases
    mesh.auto_smooth_angle = math.radians(30.0)
    obj = bpy.data.objects.new(name, mesh)
    bpy.context.scene.collection.objects.link(obj)
    return obj


def matrix(pose):
    r, t = pose["R"], pose["t"]
    return Matrix(((r[0], r[1], r[2], t[0]), (r[3], r[4], r[5], t[1]), (r[6], r[7], r[8], t[2]), (0, 0, 0, 1)))


bpy.ops.wm.read_factory_settings(use_empty=True)
scene = bpy.context.scene
scene.render.engine = "CYCLES"
scene.cycles.device = "CPU"
scene.cycles.samples = samples
scene.cycles.use_denoising = False
scene.cycles.max_bounces = bounces
scene.cycles.glossy_bounces = bounces
scene.cycles.diffuse_bounces = min(bounces, 4)
scene.cycles.transmission_bounces = bounces
scene.cycles.transparent_max_bounces = 8
scene.cycles.sample_clamp_direct = 0.0
scene.cycles.sample_clamp_indirect = 0.0
scene.view_settings.view_transform = "Standard"
scene.view_settings.look = "None"
scene.view_settings.exposure = 0.0
scene.view_settings.gamma = 1.0
scene.render.image_settings.file_format = "OPEN_EXR"
scene.render.image_settings.color_depth = "32"
scene.render.image_settings.exr_codec = "ZIP"
scene.render.resolution_percentage = 100
scene.render.pixel_aspect_x = scene.render.pixel_aspect_y = 1.0

cam_data = bpy.data.cameras.new("camera")
cam_data.sensor_fit = "HORIZONTAL"
cam_data.sensor_width = 36.0
cam_data.clip_start = 1.0
cam_data.clip_end = 1e6
cam = bpy.data.objects.new("camera", cam_data)
scene.collection.objects.link(cam)
scene.camera = cam
cam.matrix_world = Matrix.Rotation(math.pi, 4, "X")

world = bpy.data.worlds.new("world")
scene.world = world
world.use_nodes = True
nt = world.node_tree
nt.nodes.clear()
ambient_node = nt.nodes.new("ShaderNodeBackground")
background_node = nt.nodes.new("ShaderNodeBackground")
path_node = nt.nodes.new("ShaderNodeLightPath")
mix = nt.nodes.new("ShaderNodeMixShader")
out = nt.nodes.new("ShaderNodeOutputWorld")
nt.links.new(path_node.outputs["Is Camera Ray"], mix.inputs[0])
nt.links.new(ambient_node.outputs[0], mix.inputs[1])
nt.links.new(background_node.outputs[0], mix.inputs[2])
nt.links.new(mix.outputs[0], out.inputs["Surface"])

bodies = {}
lights = []
files = sorted(f for f in os.listdir(scenes_dir) if f.startswith("scene_") and f.endswith(".json"))
done = 0
for name in files:
    d = json.load(open(os.path.join(scenes_dir, name)))
    if d.get("format") != "photopose-scene/1":
        sys.exit(f"{name}: format {d.get('format')!r}, expected photopose-scene/1")
    target = os.path.join(out_dir, "%06d.exr" % d["id"])
    if os.path.exists(target):
        continue
    view = d["view"]
    scene.render.resolution_x, scene.render.resolution_y = view["width"], view["height"]
    cam_data.lens = view["f_px"] * cam_data.sensor_width / view["width"]
    for key in ("part", "stage"):
        body = d[key]
        if body["mesh"] not in bodies:
            bodies[body["mesh"]] = body_object(os.path.join(scenes_dir, body["mesh"]), body["mesh"])
    used = {d["part"]["mesh"], d["stage"]["mesh"]}
    for mesh_name, obj in bodies.items():
        obj.hide_render = mesh_name not in used
    for key in ("part", "stage"):
        obj = bodies[d[key]["mesh"]]
        obj.matrix_world = matrix(d[key]["cam_from_model"])
        obj.data.materials.clear()
        surface = part_surface if key == "part" and part_surface else d[key]["surface"]
        obj.data.materials.append(material(key, surface))
    for light in lights:
        bpy.data.objects.remove(light, do_unlink=True)
    lights = []
    for i, l in enumerate(d["lights"]):
        rgb = l["intensity"] if l["kind"] == "point" else l["irradiance"]
        peak = max(rgb)
        if peak <= 0:
            continue
        if l["kind"] == "point":
            data = bpy.data.lights.new("lamp%d" % i, type="POINT")
            data.energy = 4.0 * math.pi * peak
            data.shadow_soft_size = 1.0
            data.cycles.cast_shadow = point_shadows
            obj = bpy.data.objects.new("lamp%d" % i, data)
            obj.location = l["position_mm"]
        else:
            data = bpy.data.lights.new("sun%d" % i, type="SUN")
            data.energy = peak
            data.angle = 0.0
            obj = bpy.data.objects.new("sun%d" % i, data)
            rot = Vector((0.0, 0.0, -1.0)).rotation_difference(Vector(l["direction"]))
            obj.matrix_world = rot.to_matrix().to_4x4()
        data.color = [c / peak for c in rgb]
        scene.collection.objects.link(obj)
        lights.append(obj)
    ambient_node.inputs["Color"].default_value = (*d["ambient"], 1.0)
    ambient_node.inputs["Strength"].default_value = 1.0
    background_node.inputs["Color"].default_value = (*d["background"], 1.0)
    background_node.inputs["Strength"].default_value = 1.0
    partial = os.path.join(out_dir, ".%06d.partial.exr" % d["id"])
    scene.render.filepath = partial
    bpy.ops.render.render(write_still=True)
    os.replace(partial, target)
    done += 1
    print(f"rendered {target}", flush=True)
print(f"{done} rendered, {len(files) - done} already there")
