"""Import a unif GLB into Blender headlessly and report what Blender made of
it (JSON on stdout): armature bones, the mesh's vertex groups, the action's
frame range, and the evaluated (skinned) mesh's bounding box at a few frames.

    pip install bpy==5.0.1        # Python 3.11
    python3 scripts/blender-check.py [--static] avatar.glb [frame ...]

Frames are Blender scene frames (the glTF importer keys at the scene's fps,
24 by default, from frame 1). Exits non-zero when the file does not import
as one skinned mesh on an armature, or has no action (the animation of
`unif export-rig --motion`); `--static` accepts a rig without one (an
export without `--motion`).
"""

import json
import os
import sys

import bpy


def main() -> int:
    # Blender and its glTF importer log to stdout; keep stdout for the JSON
    # alone by pointing file descriptor 1 at stderr until the report.
    sys.stdout.flush()
    report_fd = os.dup(1)
    os.dup2(2, 1)
    try:
        out, code = check(sys.argv[1:])
    finally:
        sys.stdout.flush()
        os.dup2(report_fd, 1)
        os.close(report_fd)
    if out is not None:
        print(json.dumps(out, indent=1))
    return code


def check(args: list) -> tuple:
    """The report (None for a usage error) and the exit code."""
    static = "--static" in args
    args = [a for a in args if a != "--static"]
    if not args:
        print(__doc__, file=sys.stderr)
        return None, 2
    path = args[0]
    if not os.path.isfile(path):
        print(f"error: {path}: no such file", file=sys.stderr)
        return None, 2
    try:
        frames = [int(f) for f in args[1:]] or [1]
    except ValueError:
        print(f"error: frames must be integers, got {args[1:]}", file=sys.stderr)
        return None, 2
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.import_scene.gltf(filepath=path)
    arms = [o for o in bpy.context.scene.objects if o.type == "ARMATURE"]
    # Skinned meshes (Blender's importer may add bone-shape meshes too).
    meshes = [
        o
        for o in bpy.context.scene.objects
        if o.type == "MESH" and any(m.type == "ARMATURE" for m in o.modifiers)
    ]
    out = {
        "file": path,
        "objects": [f"{o.name} ({o.type})" for o in bpy.context.scene.objects],
        "armatures": len(arms),
        "skinned_meshes": len(meshes),
    }
    if len(arms) != 1 or len(meshes) != 1:
        return out, 1
    arm, mesh = arms[0], meshes[0]
    out["bones"] = len(arm.data.bones)
    out["bone_names"] = [b.name for b in arm.data.bones]
    out["vertex_groups"] = len(mesh.vertex_groups)
    out["vertices"] = len(mesh.data.vertices)
    out["armature_modifier"] = any(m.type == "ARMATURE" for m in mesh.modifiers)
    out["parent"] = mesh.parent.name if mesh.parent else None
    action = arm.animation_data.action if arm.animation_data else None
    out["action"] = action.name if action else None
    if action:
        out["action_frames"] = list(action.frame_range)
    out["fps"] = bpy.context.scene.render.fps
    boxes = {}
    for f in frames:
        bpy.context.scene.frame_set(f)
        dg = bpy.context.evaluated_depsgraph_get()
        ev = mesh.evaluated_get(dg)
        m = ev.to_mesh()
        w = ev.matrix_world
        pts = [w @ v.co for v in m.vertices]
        lo = [min(p[i] for p in pts) for i in range(3)]
        hi = [max(p[i] for p in pts) for i in range(3)]
        # Blender is z-up: report in glTF's y-up frame (x, z, -y).
        boxes[str(f)] = {
            "min_gltf": [lo[0], lo[2], -hi[1]],
            "max_gltf": [hi[0], hi[2], -lo[1]],
        }
        ev.to_mesh_clear()
    out["evaluated_bounds"] = boxes
    return out, 0 if out["armature_modifier"] and (action or static) else 1


if __name__ == "__main__":
    sys.exit(main())
