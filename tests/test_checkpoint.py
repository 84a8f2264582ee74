"""Checkpoint integration tests: exact resume after SIGKILL mid-save, corruption fallback, refusal of pickles."""
import json, os, pickle, signal, subprocess, sys, textwrap
from pathlib import Path
import pytest
import torch
from dms.checkpoint import (CheckpointError, latest_checkpoint, list_checkpoints, load_checkpoint, load_model, load_tensors,
                            save_checkpoint, save_model, sha256_file, verify_dir, write_manifest)

N = 6  # steps per half of the interrupted run

SCRIPT = textwrap.dedent(f"""
    import os, signal, sys
    from pathlib import Path
    import torch
    torch.set_num_threads(1)
    import dms.checkpoint as ck
    from dms.checkpoint import save_tensors
    from dms.train import TrainConfig, fit, make_loader

    ckpt_dir, mode, out = sys.argv[1], sys.argv[2], sys.argv[3]
    N = {N}
    cfg = TrainConfig(lr=1e-2, warmup=2, steps=2 * N, batch_size=8, ckpt_every=N, keep_last=2, log_every=4, seed=3)
    g = torch.Generator().manual_seed(0)
    x = torch.randn(40, 5, generator=g); y = x @ torch.randn(5, 2, generator=g)
    ds = torch.utils.data.TensorDataset(x, y)   # 40 samples / 8 = 5 batches: the run crosses epochs

    torch.manual_seed(0)
    model = torch.nn.Sequential(torch.nn.Linear(5, 16), torch.nn.Dropout(0.2), torch.nn.GELU(), torch.nn.Linear(16, 2))

    def step_fn(model, batch):  # noise from the global RNG and dropout: resume must restore RNG states
        x, y = batch
        x = x + 0.05 * torch.randn_like(x)
        loss = torch.nn.functional.mse_loss(model(x), y)
        return {{"loss": loss, "noise_check": float(torch.rand(()))}}

    if mode == "kill":   # SIGKILL ourselves half-way through writing the optimizer state of the step-2N checkpoint
        real = ck._write_bytes
        def killer(path, data):
            if f"step_{{2 * N:08d}}" in str(path) and Path(path).name == "optimizer.pt":
                with open(path, "wb") as f: f.write(data[: len(data) // 2]); f.flush(); os.fsync(f.fileno())
                os.kill(os.getpid(), signal.SIGKILL)
            real(path, data)
        ck._write_bytes = killer

    hist = fit(model, step_fn, make_loader(ds, cfg), cfg, ckpt_dir=ckpt_dir if ckpt_dir != "-" else None, progress=False)
    save_tensors(out, dict(model.state_dict()))
    Path(out + ".json").write_text(__import__("json").dumps(list(hist)))
""")


def _run(tmp_path, *args):
    script = tmp_path / "train_script.py"
    script.write_text(SCRIPT)
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    return subprocess.run([sys.executable, str(script), *map(str, args)], capture_output=True, text=True, env=env, timeout=300)


def test_sigkill_during_save_then_exact_resume(tmp_path):
    ck = tmp_path / "ckpt"
    r = _run(tmp_path, ck, "kill", tmp_path / "never.safetensors")
    assert r.returncode == -signal.SIGKILL, r.stderr[-2000:]
    assert [s for s, _ in list_checkpoints(ck)] == [N]                    # step 2N never became a checkpoint
    assert any(p.name.startswith(".tmp-step_") for p in ck.iterdir())     # ... its half-written folder is left over
    r = _run(tmp_path, ck, "resume", tmp_path / "resumed.safetensors")
    assert r.returncode == 0, r.stderr[-2000:]
    assert not any(p.name.startswith(".tmp-step_") for p in ck.iterdir()) # leftovers are cleaned up
    assert [s for s, _ in list_checkpoints(ck)] == [N, 2 * N]
    r = _run(tmp_path, "-", "full", tmp_path / "full.safetensors")
    assert r.returncode == 0, r.stderr[-2000:]
    a, b = load_tensors(tmp_path / "resumed.safetensors"), load_tensors(tmp_path / "full.safetensors")
    assert a.keys() == b.keys()
    for k in a: assert torch.equal(a[k], b[k]), k                         # bit-identical parameters
    ha = json.loads((tmp_path / "resumed.safetensors.json").read_text())
    hb = json.loads((tmp_path / "full.safetensors.json").read_text())
    assert ha == hb                                                        # same logged losses (and RNG draws)


def _toy(tmp_path, steps=(1, 2, 3)):
    model = torch.nn.Linear(3, 2)
    opt = torch.optim.AdamW(model.parameters())
    for s in steps:
        model(torch.randn(4, 3)).sum().backward(); opt.step(); opt.zero_grad()
        save_checkpoint(tmp_path, s, model, opt, state={"s": s}, keep_last=5)
    return model, opt


@pytest.mark.parametrize("damage", ["truncate", "flip", "delete", "manifest"])
def test_damaged_newest_checkpoint_falls_back(tmp_path, damage, caplog):
    _toy(tmp_path)
    newest = tmp_path / "step_00000003"
    f = newest / "model.safetensors"
    if damage == "truncate": f.write_bytes(f.read_bytes()[:-10])
    elif damage == "flip":
        b = bytearray(f.read_bytes()); b[-1] ^= 0xFF; f.write_bytes(bytes(b))
    elif damage == "delete": f.unlink()
    else: (newest / "manifest.json").write_text("{not json")
    with pytest.raises(CheckpointError): verify_dir(newest)
    with caplog.at_level("WARNING", logger="dms.checkpoint"):
        assert latest_checkpoint(tmp_path).name == "step_00000002"
    assert "step_00000003" in caplog.text
    m = torch.nn.Linear(3, 2)
    assert load_checkpoint(latest_checkpoint(tmp_path), m)["s"] == 2


def test_no_good_checkpoint(tmp_path):
    assert latest_checkpoint(tmp_path / "missing") is None
    _toy(tmp_path, steps=(1,))
    (tmp_path / "step_00000001" / "trainer_state.json").write_text("{}")
    assert latest_checkpoint(tmp_path) is None


class _Evil:
    def __init__(self, marker): self.marker = marker
    def __reduce__(self): return (os.system, (f"touch {self.marker}",))


@pytest.mark.parametrize("how", ["pickle", "torch.save"])
def test_malicious_pickle_is_refused(tmp_path, how):
    model, opt = _toy(tmp_path / "ck", steps=(1,))
    folder = tmp_path / "ck" / "step_00000001"
    marker = tmp_path / "pwned"
    evil = {"state": {}, "param_groups": _Evil(marker)}
    with open(folder / "optimizer.pt", "wb") as f:
        pickle.dump(evil, f) if how == "pickle" else torch.save(evil, f)
    m = json.loads((folder / "manifest.json").read_text())   # an attacker controls the manifest too
    write_manifest(folder, list(m["files"]), kind="train", step=1)
    verify_dir(folder)                                       # hashes match: only weights_only=True stands in the way
    with pytest.raises(CheckpointError, match="refused to load"):
        load_checkpoint(folder, torch.nn.Linear(3, 2), torch.optim.AdamW(torch.nn.Linear(3, 2).parameters()))
    assert not marker.exists()


def test_save_model_refuses_non_dataclass_config(tmp_path):
    with pytest.raises(ValueError, match="dataclass instance"): save_model(tmp_path, torch.nn.Linear(2, 2), {"d": 2})
    with pytest.raises(ValueError, match="torch.nn.Module"): save_model(tmp_path, "model", None)


def test_load_model_shape_mismatch(tmp_path):
    from dataclasses import dataclass

    @dataclass(frozen=True)
    class C:
        d: int = 2  # width

    class M(torch.nn.Module):
        def __init__(self, cfg: C):
            super().__init__(); self.cfg = cfg; self.lin = torch.nn.Linear(cfg.d, cfg.d)

    save_model(tmp_path, M(C(3)))
    (tmp_path / "config.json").write_text('{"d": 4}')
    sha = sha256_file(tmp_path / "config.json"); m = json.loads((tmp_path / "manifest.json").read_text())
    m["files"]["config.json"] = {"size": (tmp_path / "config.json").stat().st_size, "sha256": sha}
    (tmp_path / "manifest.json").write_text(json.dumps(m))
    with pytest.raises(CheckpointError, match="do not fit M"): load_model(tmp_path, M, C)
    with pytest.raises(ValueError, match="pass config_cls"): load_model(tmp_path, torch.nn.Linear)
