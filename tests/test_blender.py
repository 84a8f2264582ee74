"Blender imports the BVH (every rig) and glTF files dms writes, and poses the 52 bones where dms put the joints (skipped without Blender)."
import json, shutil, subprocess
from pathlib import Path
import numpy as np
import pytest
from dms.motion import Motion
from dms.bvh import RIGS
from dms.procedural import procedural_clip
from dms.skeleton import get_skeleton

BLENDER = shutil.which("blender")
NUMPY_DIR = str(Path(np.__file__).parent.parent)   # site-packages holding numpy, for a Blender Python without one
needs_blender = pytest.mark.skipif(BLENDER is None, reason="Blender is not installed (Debian: apt-get install -y blender)")

SCRIPT = '''
import builtins, bpy, sys, json
_open = builtins.open   # Debian's Blender 3.4 importer opens files with mode "rU", which Python 3.11 removed
builtins.open = lambda f, mode="r", *a, **k: _open(f, mode.replace("U", ""), *a, **k)
jobs, dst = json.loads(sys.argv[sys.argv.index("--") + 1]), sys.argv[sys.argv.index("--") + 2]
try: import numpy   # the glTF importer needs it; Debian's blender does not pull python3-numpy in
except ImportError: sys.path.append(sys.argv[sys.argv.index("--") + 3])   # the test's own numpy (same Python 3.11)
out = {}
for src, scale in jobs:
    bpy.ops.wm.read_factory_settings(use_empty=True)
    if src.endswith(".bvh"):
        bpy.ops.import_anim.bvh(filepath=src, global_scale=scale, axis_forward="-Z", axis_up="Y", update_scene_fps=True)
    else:                   # the glTF importer keys frames at the scene's rate: set ours first
        bpy.context.scene.render.fps, bpy.context.scene.render.fps_base = 30, 1
        bpy.ops.import_scene.gltf(filepath=src)
    arm = [o for o in bpy.data.objects if o.type == "ARMATURE"][0]
    act = arm.animation_data.action if arm.animation_data else None
    r = {"bones": len(arm.data.bones), "fps": bpy.context.scene.render.fps / bpy.context.scene.render.fps_base,
         "range": list(act.frame_range) if act else None, "meshes": [o.name for o in bpy.data.objects if o.type == "MESH"],
         "frames": []}
    start = int(act.frame_range[0]) if act else 1      # BVH keys start at frame 1, glTF keys at 0
    for f in (0, 15, 30):
        bpy.context.scene.frame_set(start + f)
        r["frames"].append({b.name: list(arm.matrix_world @ b.head) for b in arm.pose.bones})
    out[src] = r
json.dump(out, open(dst, "w"))
'''

def blender_read(tmp_path, jobs) -> dict:
    "Import each (file, scale) in one Blender run; bone count, fps, action range, bone heads (y up) at our frames 0, 15, 30."
    (tmp_path / "read.py").write_text(SCRIPT)
    r = subprocess.run([BLENDER, "-b", "--factory-startup", "--python", tmp_path / "read.py", "--",
                        json.dumps([[str(f), s] for f, s in jobs]), tmp_path / "out.json", NUMPY_DIR], capture_output=True, text=True, timeout=600)
    assert (tmp_path / "out.json").exists(), r.stdout[-2000:] + r.stderr[-2000:]
    out = json.loads((tmp_path / "out.json").read_text())
    for v in out.values():   # Blender is z up: back to y up
        v["frames"] = [{k: [b[0], b[2], -b[1]] for k, b in f.items()} for f in v["frames"]]
    return out

@pytest.fixture(scope="module")
def clip():
    return procedural_clip("wave", seed=0, seconds=1.1).positions          # (34, 52, 3), fingers included

@needs_blender
def test_blender_imports_our_bvh_on_every_rig(tmp_path, clip):
    files = {None: Motion(clip).to_bvh(tmp_path / "dms.bvh")}
    files.update({r: Motion(clip).to_bvh(tmp_path / f"{r}.bvh", rig=r) for r in RIGS})
    out = blender_read(tmp_path, [(f, 1.0 / (RIGS[r].units if r else 1.0)) for r, f in files.items()])
    names = get_skeleton("smplx52").joint_names
    for r, f in files.items():
        o = out[str(f)]
        assert o["bones"] == 52 and abs(o["fps"] - 30) < 1e-3 and o["range"] == [1.0, 34.0], (r, o["bones"], o["fps"], o["range"])
        bones = [RIGS[r].bone(n) if r else n for n in names]
        for k, frame in enumerate((0, 15, 30)):
            B = np.array([o["frames"][k][b] for b in bones])
            err = np.abs(B - clip[frame]).max()
            assert err < 0.01, (r, frame, err)                            # within 1 cm of our joints


@needs_blender
def test_blender_imports_our_gltf(tmp_path, clip):
    files = {r: Motion(clip).to_gltf(tmp_path / f"{r}.glb", rig=r) for r in (None, "mixamo")}
    out = blender_read(tmp_path, [(f, 1.0) for f in files.values()])
    names = get_skeleton("smplx52").joint_names
    for r, f in files.items():
        o = out[str(f)]
        assert o["bones"] == 52 and o["meshes"] and o["range"] is not None, (r, o["bones"], o["meshes"])
        assert o["range"][1] - o["range"][0] == len(clip) - 1, o["range"]      # 34 keys, one per frame
        bones = [RIGS[r].bone(n) if r else n for n in names]
        for k, frame in enumerate((0, 15, 30)):
            err = np.abs(np.array([o["frames"][k][b] for b in bones]) - clip[frame]).max()
            assert err < 0.01, (r, frame, err)                                  # within 1 cm of our joints
