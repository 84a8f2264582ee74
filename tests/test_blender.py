"Blender imports the BVH files dms writes, and poses the 52 bones where dms put the joints (skipped without Blender)."
import json, shutil, subprocess
import numpy as np
import pytest
from dms.motion import Motion
from dms.procedural import procedural_clip
from dms.skeleton import get_skeleton

BLENDER = shutil.which("blender")

SCRIPT = '''
import builtins, bpy, sys, json
_open = builtins.open   # Debian's Blender 3.4 importer opens files with mode "rU", which Python 3.11 removed
builtins.open = lambda f, mode="r", *a, **k: _open(f, mode.replace("U", ""), *a, **k)
src, dst = sys.argv[sys.argv.index("--") + 1:]
bpy.ops.wm.read_factory_settings(use_empty=True)
bpy.ops.import_anim.bvh(filepath=src, global_scale=1.0, axis_forward="-Z", axis_up="Y", update_scene_fps=True)
arm = [o for o in bpy.data.objects if o.type == "ARMATURE"][0]
out = {"bones": len(arm.data.bones), "fps": bpy.context.scene.render.fps, "frames": []}
for f in (1, 16, 31):
    bpy.context.scene.frame_set(f)
    out["frames"].append({b.name: list(arm.matrix_world @ b.head) for b in arm.pose.bones})
json.dump(out, open(dst, "w"))
'''

@pytest.mark.skipif(BLENDER is None, reason="Blender is not installed (Debian: apt-get install blender)")
def test_blender_imports_our_bvh(tmp_path):
    pos = procedural_clip("wave", seed=0, seconds=1.1).positions          # (34, 52, 3), fingers included
    Motion(pos).to_bvh(tmp_path / "wave.bvh")
    (tmp_path / "read.py").write_text(SCRIPT)
    r = subprocess.run([BLENDER, "-b", "--factory-startup", "--python", tmp_path / "read.py", "--", tmp_path / "wave.bvh",
                        tmp_path / "out.json"], capture_output=True, text=True, timeout=300)
    assert (tmp_path / "out.json").exists(), r.stdout[-2000:] + r.stderr[-2000:]
    out = json.loads((tmp_path / "out.json").read_text())
    assert out["bones"] == 52 and out["fps"] == 30
    names = get_skeleton("smplx52").joint_names
    for k, frame in enumerate((0, 15, 30)):                               # Blender frames are 1-based
        B = np.array([out["frames"][k][n] for n in names])               # Blender is z up
        assert np.abs(np.stack([B[:, 0], B[:, 2], -B[:, 1]], -1) - pos[frame]).max() < 1e-3
