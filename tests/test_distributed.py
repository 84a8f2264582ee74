"""DDP on CPU (gloo): 2 processes with half the batch each reproduce a 1-process run (loss and parameters),
with gradient accumulation, and after stopping and resuming from a checkpoint."""
import json, os, subprocess, sys, textwrap
import pytest
import torch
from dms.checkpoint import load_tensors

SCRIPT = textwrap.dedent("""
    import json, sys
    import torch
    torch.set_num_threads(1)
    import torch.distributed as dist
    from dms.checkpoint import save_tensors
    from dms.train import TrainConfig, fit, init_distributed, make_loader

    out = sys.argv[1]
    info = init_distributed()                     # no-op in a plain `python script.py` run
    g = torch.Generator().manual_seed(0)
    x = torch.randn(48, 6, generator=g); y = torch.tanh(x @ torch.randn(6, 3, generator=g))
    ds = torch.utils.data.TensorDataset(x, y)

    def step_fn(model, batch):
        x, y = batch
        return {"loss": torch.nn.functional.mse_loss(model(x), y)}

    def make_model(seed=1):
        torch.manual_seed(seed)   # DDP also broadcasts rank 0's weights, but every rank starts equal anyway
        return torch.nn.Sequential(torch.nn.Linear(6, 32), torch.nn.GELU(), torch.nn.Linear(32, 3))

    for name, accum in (("plain", 1), ("accum", 2), ("resume", 1)):
        model = make_model()
        cfg = TrainConfig(lr=3e-2, warmup=2, steps=8, batch_size=8, grad_accum=accum, log_every=1, seed=0, grad_clip=0.5,
                          ckpt_every=3)
        if name == "resume":   # stop after 5 steps (checkpoint), then continue with a fresh model from the checkpoint
            fit(model, step_fn, make_loader(ds, cfg), cfg, ckpt_dir=out + ".ck", progress=False, stop_at=5)
            model = make_model(seed=99)
        hist = fit(model, step_fn, make_loader(ds, cfg), cfg, progress=False, ckpt_dir=out + ".ck" if name == "resume" else None)
        if info.is_main:
            save_tensors(f"{out}.{name}.safetensors", dict(model.state_dict()))
            open(f"{out}.{name}.json", "w").write(json.dumps({"world": info.world_size, "loss": hist.series("loss")[1]}))
    if dist.is_initialized(): dist.destroy_process_group()
""")


def _run(cmd, tmp_path):
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    r = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=240, cwd=tmp_path)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-4000:]


@pytest.mark.skipif(not torch.distributed.is_available() or not torch.distributed.is_gloo_available(), reason="needs gloo")
def test_two_processes_match_one(tmp_path):
    script = tmp_path / "ddp_script.py"
    script.write_text(SCRIPT)
    _run([sys.executable, str(script), str(tmp_path / "one")], tmp_path)
    _run([sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node", "2", str(script),
          str(tmp_path / "two")], tmp_path)
    for name in ("plain", "accum", "resume"):
        one, two = (json.loads((tmp_path / f"{w}.{name}.json").read_text()) for w in ("one", "two"))
        assert (one["world"], two["world"]) == (1, 2)
        assert len(one["loss"]) == len(two["loss"]) == 8
        assert max(abs(a - b) for a, b in zip(one["loss"], two["loss"])) < 1e-5, (one, two)
        assert one["loss"][-1] < one["loss"][0]    # it trained
        pa, pb = load_tensors(tmp_path / f"one.{name}.safetensors"), load_tensors(tmp_path / f"two.{name}.safetensors")
        for k in pa: assert torch.allclose(pa[k], pb[k], atol=1e-5, rtol=0), (name, k, (pa[k] - pb[k]).abs().max())
        moved = load_tensors(tmp_path / f"one.{name}.safetensors")
    for w in ("one", "two"):   # stopping and resuming changes nothing
        pr, pp = load_tensors(tmp_path / f"{w}.resume.safetensors"), load_tensors(tmp_path / f"{w}.plain.safetensors")
        for k in pr: assert torch.allclose(pr[k], pp[k], atol=1e-6, rtol=0), (w, k)
    # the two configurations must differ from the initial weights (a test that cannot pass by doing nothing)
    torch.manual_seed(1)
    init = torch.nn.Sequential(torch.nn.Linear(6, 32), torch.nn.GELU(), torch.nn.Linear(32, 3)).state_dict()
    assert not torch.allclose(init["0.weight"], moved["0.weight"])
