"""Run inside Blender (``blender -b --python tests/blender_rig.py -- FILE BONE``): import a
rigged GLB, then print as one ``RESULT {json}`` line the armature's bone count, the skinned
body's lowest and highest world z (Blender is z-up) at the stored pose, and how far its
vertices move when ``BONE`` turns 30 degrees (the most, and the share that moves)."""

import json
import math
import sys

import bpy

path, bone = sys.argv[sys.argv.index("--") + 1 :][:2]
bpy.ops.wm.read_factory_settings(use_empty=True)
# Debian's Blender 3.4 with numpy 1.24: the default shading guess uses the removed np.bool
bpy.ops.import_scene.gltf(filepath=path, import_shading="SMOOTH")
arm = next(o for o in bpy.data.objects if o.type == "ARMATURE")
body = next(o for o in bpy.data.objects if o.type == "MESH" and o.find_armature() is arm)


def world_vertices():
    deps = bpy.context.evaluated_depsgraph_get()
    ev = body.evaluated_get(deps)
    mesh = ev.to_mesh()
    pts = [ev.matrix_world @ v.co for v in mesh.vertices]
    ev.to_mesh_clear()
    return pts


before = world_vertices()
pb = arm.pose.bones[bone]
pb.rotation_mode = "XYZ"
pb.rotation_euler[0] += math.radians(30)
bpy.context.view_layer.update()
after = world_vertices()
moved = [(a - b).length for a, b in zip(after, before, strict=True)]
print(
    "RESULT "
    + json.dumps(
        {
            "bones": len(arm.data.bones),
            "min_z": min(p.z for p in before),
            "max_z": max(p.z for p in before),
            "moved_max": max(moved),
            "moved_share": sum(m > 1e-4 for m in moved) / len(moved),
            "vertices": len(before),
        }
    )
)
