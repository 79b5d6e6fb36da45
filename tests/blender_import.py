"""Run inside Blender (``blender -b --python tests/blender_import.py -- FILE``): import a GLB or
OBJ as Blender's own importers do and print, per mesh object, its lowest and highest world z
(Blender is z-up) and its material's base colour, as one ``RESULT {json}`` line."""

import json
import sys

import bpy

path = sys.argv[sys.argv.index("--") + 1]
bpy.ops.wm.read_factory_settings(use_empty=True)
if path.endswith(".obj"):
    bpy.ops.import_scene.obj(filepath=path)
else:
    # Debian's Blender 3.4 guesses flat faces from the normals with np.bool, which numpy 1.24
    # removed: its default shading option fails on any glTF file; "smooth" skips the guess
    bpy.ops.import_scene.gltf(filepath=path, import_shading="SMOOTH")
out = {}
for ob in bpy.data.objects:
    if ob.type != "MESH":
        continue
    zs = [(ob.matrix_world @ v.co).z for v in ob.data.vertices]
    mat = ob.active_material
    col = None
    if mat is not None and mat.use_nodes and "Principled BSDF" in mat.node_tree.nodes:
        col = list(mat.node_tree.nodes["Principled BSDF"].inputs["Base Color"].default_value)[:3]
    elif mat is not None:
        col = list(mat.diffuse_color)[:3]
    out[ob.name] = {"min_z": min(zs), "max_z": max(zs), "color": col}
print("RESULT " + json.dumps(out))
