#!/usr/bin/env python3
"""Write the hostile-input corpus (tests/hostile/files/) that cases.toml runs.

Files named fuzz_* are not made here: they are inputs the fuzzers found (scripts/fuzz),
committed as found. Every file is small; the ones that claim or expand to huge sizes do so in their headers or
through compression. Rerun after changing a generator: python3 tests/hostile/make_corpus.py
"""
import base64, io, json, os, struct, zipfile, zlib

OUT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "files")
os.makedirs(OUT, exist_ok=True)


def put(name, data):
    mode = "wb" if isinstance(data, bytes) else "w"
    with open(os.path.join(OUT, name), mode) as f:
        f.write(data)


# ---- meshes -------------------------------------------------------------------------------
tri = struct.pack("<9f", 0, 0, 0, 10, 0, 0, 0, 10, 0)
buf = "data:application/octet-stream;base64," + base64.b64encode(tri).decode()


def gltf(nodes, scene_nodes, buffer_uri=buf, byte_length=36, view_length=36, count=3):
    return json.dumps({
        "asset": {"version": "2.0"},
        "buffers": [{"uri": buffer_uri, "byteLength": byte_length}],
        "bufferViews": [{"buffer": 0, "byteLength": view_length}],
        "accessors": [{"bufferView": 0, "componentType": 5126, "count": count, "type": "VEC3",
                       "min": [0, 0, 0], "max": [10, 10, 0]}],
        "meshes": [{"primitives": [{"attributes": {"POSITION": 0}}]}],
        "nodes": nodes,
        "scenes": [{"nodes": scene_nodes}],
        "scene": 0,
    })


put("cycle.gltf", gltf([{"mesh": 0, "children": [1]}, {"children": [0]}], [0]))
# 40 levels of two nodes that both have the two nodes of the next level as children: 2^40 paths.
dag = []
for i in range(40):
    nxt = [2 * i + 2, 2 * i + 3] if i < 39 else []
    dag += [{"mesh": 0, "children": nxt}, {"children": nxt}]
put("dag_2pow40.gltf", gltf(dag, [0, 1]))
put("accessor_overrun.gltf", gltf([{"mesh": 0}], [0], count=3000, view_length=36))
put("view_overrun.gltf", gltf([{"mesh": 0}], [0], view_length=3600, count=3))
for name, uri in [("uri_parent", "../secret.bin"), ("uri_file", "file:///etc/passwd"),
                  ("uri_http", "http://example.com/b.bin"), ("uri_percent", "%2e%2e/secret.bin")]:
    put(name + ".gltf", gltf([{"mesh": 0}], [0], buffer_uri=uri))
put("ok_triangle.gltf", gltf([{"mesh": 0}], [0]))
put("mtllib_escape.obj", "mtllib ../../../../../../etc/passwd\nv 0 0 0\nv 10 0 0\nv 0 10 0\nf 1 2 3\n")
put("map_kd_escape.mtl", "newmtl m\nKd 1 1 1\nmap_Kd ../../../../etc/hostname\n")
put("map_kd_escape.obj", "mtllib map_kd_escape.mtl\nusemtl m\nv 0 0 0\nv 10 0 0\nv 0 10 0\nf 1 2 3\n")
put("huge_ply_header.ply", "ply\nformat binary_little_endian 1.0\nelement vertex 1000000000000\n"
    "property float x\nproperty float y\nproperty float z\nelement face 1\n"
    "property list uchar int vertex_indices\nend_header\n")
put("huge_stl_header.stl", b"\0" * 80 + struct.pack("<I", 4_000_000_000) + b"\0" * 50)
put("nan_vertex.stl", b"\0" * 80 + struct.pack("<I", 1) + struct.pack("<12fH", 0, 0, 1, float("nan"), 0, 0, 1, 0, 0, 0, 1, 0, 0))
put("ok_triangle.stl", b"\0" * 80 + struct.pack("<I", 1) + struct.pack("<12fH", 0, 0, 1, 0, 0, 0, 10, 0, 0, 0, 10, 0, 0))

# ---- cameras ------------------------------------------------------------------------------
def yaml_cam(w, h, fx=500.0, d=(0, 0, 0, 0, 0)):
    return ("%YAML:1.0\n---\nimage_width: {w}\nimage_height: {h}\ncamera_matrix: !!opencv-matrix\n"
            "   rows: 3\n   cols: 3\n   dt: d\n   data: [ {fx}, 0., 320., 0., {fx}, 240., 0., 0., 1. ]\n"
            "distortion_coefficients: !!opencv-matrix\n   rows: 5\n   cols: 1\n   dt: d\n"
            "   data: [ {d} ]\n").format(w=w, h=h, fx=fx, d=", ".join(str(x) for x in d))


put("cam_width_1e9.yml", yaml_cam(1_000_000_000, 480))
put("cam_width_u32max.yml", yaml_cam(4294967295, 4294967295))
put("cam_fold_k1.yml", yaml_cam(640, 480, d=(-100, 0, 0, 0, 0)))
put("cam_nan_fx.yml", yaml_cam(640, 480, fx=".nan"))
put("cam_ok.yml", yaml_cam(640, 480))
put("cam_yaml_alias_bomb.yml", "a: &a [x, x, x, x, x, x, x, x, x]\nb: &b [*a, *a, *a, *a, *a, *a, *a, *a, *a]\n"
    "c: &c [*b, *b, *b, *b, *b, *b, *b, *b, *b]\nd: &d [*c, *c, *c, *c, *c, *c, *c, *c, *c]\n"
    "e: &e [*d, *d, *d, *d, *d, *d, *d, *d, *d]\nf: &f [*e, *e, *e, *e, *e, *e, *e, *e, *e]\n"
    "g: &g [*f, *f, *f, *f, *f, *f, *f, *f, *f]\nh: &h [*g, *g, *g, *g, *g, *g, *g, *g, *g]\n"
    "image_width: *h\n")


def xml_cam(w="640", extra=""):
    return ('<?xml version="1.0"?>\n' + extra + '<opencv_storage>\n<image_width>' + w + '</image_width>\n'
            '<image_height>480</image_height>\n<camera_matrix type_id="opencv-matrix"><rows>3</rows><cols>3</cols>'
            '<dt>d</dt><data>500. 0. 320. 0. 500. 240. 0. 0. 1.</data></camera_matrix>\n</opencv_storage>\n')


put("cam_entity_in_number.xml", xml_cam("&lol9;640"))
put("cam_billion_laughs.xml", xml_cam("&lol3;", '<!DOCTYPE l [<!ENTITY lol "lol"><!ENTITY lol1 "&lol;&lol;&lol;&lol;">'
    '<!ENTITY lol2 "&lol1;&lol1;&lol1;&lol1;"><!ENTITY lol3 "&lol2;&lol2;&lol2;&lol2;">]>\n'))
put("cam_xxe.xml", xml_cam("&x;", '<!DOCTYPE r [<!ENTITY x SYSTEM "file:///etc/passwd">]>\n'))
put("cam_deep.xml", '<?xml version="1.0"?>\n<opencv_storage>' + "<a>" * 20_000 + "</a>" * 20_000 + "</opencv_storage>\n")
put("cam_huge_matrix.xml", xml_cam().replace("<rows>3</rows><cols>3</cols>", "<rows>4294967296</rows><cols>4294967296</cols>"))
put("cam_ok.xml", xml_cam())

# ---- surfaces -----------------------------------------------------------------------------
put("sdf_star_eof.sdf", "aISO-1.0\nNumPoints=2\nNumProfiles=2\nXscale=1e-6\nYscale=1e-6\nZscale=1e-6\n*")
put("sdf_huge_grid.sdf", "aISO-1.0\nNumPoints=4294967296\nNumProfiles=4294967296\nXscale=1e-6\nYscale=1e-6\nZscale=1e-6\n*\n1 2 3 4\n*\n")
put("sdf_nan_scale.sdf", "aISO-1.0\nNumPoints=2\nNumProfiles=2\nXscale=nan\nYscale=1e-6\nZscale=1e-6\n*\n1 2 3 4\n*\n")


def x3p(name, size_x=2, size_y=2, values=(1e-6, 2e-6, 3e-6, 4e-6), root="ISO5436_2", ns=True, xml=None,
        data=None, number=None):
    body = ("<Record1><Revision>ISO5436 - 2000</Revision><FeatureType>SUR</FeatureType><Axes>"
            "<CX><AxisType>I</AxisType><DataType>D</DataType><Increment>{inc}</Increment><Offset>0</Offset></CX>"
            "<CY><AxisType>I</AxisType><DataType>D</DataType><Increment>1e-6</Increment><Offset>0</Offset></CY>"
            "<CZ><AxisType>A</AxisType><DataType>D</DataType></CZ></Axes></Record1>"
            "<Record3><MatrixDimension><SizeX>{sx}</SizeX><SizeY>{sy}</SizeY><SizeZ>1</SizeZ></MatrixDimension>"
            "<DataLink><PointDataLink>bindata/data.bin</PointDataLink></DataLink></Record3>").format(
                inc=number or "1e-6", sx=size_x, sy=size_y)
    if ns:
        doc = '<?xml version="1.0" encoding="UTF-8"?><p:{r} xmlns:p="http://www.opengps.eu/2008/ISO5436_2">{b}</p:{r}>'.format(r=root, b=body)
    else:
        doc = '<?xml version="1.0" encoding="UTF-8"?><{r}>{b}</{r}>'.format(r=root, b=body)
    b = io.BytesIO()
    with zipfile.ZipFile(b, "w", zipfile.ZIP_DEFLATED) as z:
        for member, content in [("main.xml", xml if xml is not None else doc),
                                ("bindata/data.bin", data if data is not None else struct.pack("<%dd" % len(values), *values))]:
            info = zipfile.ZipInfo(member, date_time=(2020, 1, 1, 0, 0, 0))  # reproducible bytes
            info.compress_type = zipfile.ZIP_DEFLATED
            z.writestr(info, content)
    put(name, b.getvalue())


x3p("x3p_namespaced_ok.x3p")
x3p("x3p_wrapping_size.x3p", size_x=4294967296, size_y=4294967296)
x3p("x3p_all_nan.x3p", values=(float("nan"),) * 4)
x3p("x3p_entity_in_number.x3p", number="&lol9;1e-6")
x3p("x3p_deep_xml.x3p", xml="<ISO5436_2>" + "<a>" * 1_000_000 + "</a>" * 1_000_000 + "</ISO5436_2>")
x3p("x3p_xml_bomb.x3p", xml="<ISO5436_2>" + " " * (40 << 20) + "</ISO5436_2>")
x3p("x3p_data_bomb.x3p", data=b"\0" * (64 << 20))


def sur(compressed, nx=2, ny=2, streams=None):
    h = bytearray(512)
    h[0:12] = b"DSCOMPRESSED" if compressed else b"DIGITAL SURF"
    struct.pack_into("<h", h, 14, 1)   # objects
    struct.pack_into("<h", h, 18, 2)   # studiable: surface
    struct.pack_into("<h", h, 98, 16)  # bits
    struct.pack_into("<iii", h, 108, nx, ny, nx * ny)
    struct.pack_into("<fff", h, 120, 1.0, 1.0, 1.0)
    for o in (180, 196, 212):
        h[o:o + 2] = b"um"
    struct.pack_into("<fff", h, 276, 1.0, 1.0, 1.0)
    if not compressed:
        return bytes(h) + struct.pack("<%dh" % (nx * ny), *range(nx * ny))
    body = struct.pack("<I", len(streams))
    for raw_len, z in streams:
        body += struct.pack("<II", raw_len, len(z))
    return bytes(h) + body + b"".join(z for _, z in streams)


bomb = zlib.compress(b"\0" * (64 << 20), 9)
put("sur_inflate_bomb.sur", sur(True, streams=[(2_500_000_000 & 0xFFFFFFFF, bomb)]))
put("sur_inflate_lies.sur", sur(True, streams=[(8, bomb)]))
put("sur_ok.sur", sur(False))

# ---- poses --------------------------------------------------------------------------------
put("pose_rvec_1e308.json", json.dumps({"rvec": [1e308, 1e308, 0], "tvec": [0, 0, 400]}))
put("pose_not_rotation.json", json.dumps({"R": [1, 0, 0, 0, 1, 0, 0, 0, 2], "t": [0, 0, 400]}))
put("pose_ok.json", json.dumps({"rvec": [2.6, 0, 0], "tvec": [0, 0, 400]}))

# ---- rigs (the bundled rig with one value changed) ----------------------------------------
RIG = open(os.path.join(os.path.dirname(OUT), "..", "..", "assets", "rig", "default.toml")).read()


def rig(name, old, new):
    assert old in RIG, old
    put(name, RIG.replace(old, new, 1))


rig("rig_ring_lamps_1e12.toml", "ring_lamps = 8", "ring_lamps = 1000000000000")
rig("rig_ring_lamps_40.toml", "ring_lamps = 8", "ring_lamps = 40")
rig("rig_texture_size_1e6.toml", "size = 1024", "size = 1000000")
rig("rig_nan_intensity.toml", "ring_intensity = 9.0e5", "ring_intensity = nan")
rig("rig_inf_background.toml", "color = [0.008, 0.008, 0.01]", "color = [inf, 0.008, 0.01]")
rig("rig_nan_travel.toml", "travel_mm = [0.0, 200.0]", "travel_mm = [nan, 200.0]")
rig("rig_negative_travel.toml", "travel_mm = [0.0, 200.0]", "travel_mm = [-2000.0, -1000.0]")
rig("rig_offset_1e9.toml", "offset_radius_mm = 12.0", "offset_radius_mm = 1e9")
rig("rig_supersample_1e7.toml", "supersample = 2", "supersample = 10000000")
rig("rig_image_size_huge.toml", "image_size = [640, 480]", "image_size = [100000, 100000]")
rig("rig_unknown_key.toml", "ring_lamps = 8", "ring_lamps = 8\nring_lamp = 9")
put("rig_ok_small.toml", RIG.replace("image_size = [640, 480]", "image_size = [64, 48]").replace("size = 1024", "size = 64"))

# A closed tetrahedron 0.02 units across: a 20 mm part drawn in metres, read as millimetres.
tet = [(0, 0, 0), (0.02, 0, 0), (0, 0.02, 0), (0, 0, 0.02)]
faces = [(0, 2, 1), (0, 1, 3), (0, 3, 2), (1, 2, 3)]
stl = b"\0" * 80 + struct.pack("<I", 4)
for f in faces:
    stl += struct.pack("<12fH", 0, 0, 0, *tet[f[0]], *tet[f[1]], *tet[f[2]], 0)
put("part_in_metres.stl", stl)

put("points.txt", "0 0 0\n")
