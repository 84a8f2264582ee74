"""Shard tests: round trips (hypothesis), window correctness, process/worker splits, resume with fit, bad inputs."""
import dataclasses, json
import numpy as np
import pytest
import torch
from hypothesis import HealthCheck, given, settings, strategies as st
from dms.shards import ShardDataset, ShardWindows, ShardWriter, write_clips
from dms.train import TrainConfig, fit

torch.set_num_threads(1)
# ShardWindows is deprecated (goes in 0.3: trainers read dms.windows.WindowDataset); these tests keep the old class honest
pytestmark = pytest.mark.filterwarnings("ignore:dms.shards.ShardWindows goes in 0.3:DeprecationWarning")


def test_shard_windows_is_deprecated_for_the_one_window_dataset(tmp_path):
    ds = _write(tmp_path / "ds", _clips([16, 20]))
    with pytest.warns(DeprecationWarning, match="one window dataset, dms.windows.WindowDataset"): ShardWindows(ds, window=16)


def _clips(lengths, d=3, seed=0):
    rng = np.random.default_rng(seed)
    return [{"features": rng.standard_normal((T, d)).astype(np.float32), "audio": rng.standard_normal((T, 2)).astype(np.float16),
             "tokens": rng.integers(0, 512, (T // 4, 3))} for T in lengths]


def _write(root, clips, caps=None, shard_mb=1e-3):
    with ShardWriter(root, rates={"tokens": 4}, shard_mb=shard_mb) as w:
        for i, c in enumerate(clips): w.add(c, captions=(caps or {}).get(i, [f"clip {i}"]), name=f"n{i}")
    return ShardDataset(root)


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(lengths=st.lists(st.integers(4, 64).map(lambda t: t // 4 * 4), min_size=1, max_size=12),
       caps=st.lists(st.lists(st.text(min_size=0, max_size=12), max_size=3), min_size=12, max_size=12),
       shard_mb=st.sampled_from([1e-4, 1e-3, 10]))
def test_round_trip(tmp_path_factory, lengths, caps, shard_mb):
    root = tmp_path_factory.mktemp("rt") / "ds"
    clips = _clips(lengths)
    ds = _write(root, clips, dict(enumerate(caps)), shard_mb)
    assert len(ds) == len(clips)
    assert ds.num_frames.tolist() == lengths
    for i, c in enumerate(clips):
        got = ds.clip(i)
        for f in c: np.testing.assert_array_equal(np.asarray(got[f]), c[f])
        assert ds.captions(i) == [str(s) for s in caps[i]] and ds.name(i) == f"n{i}"


def test_windows_are_aligned_slices_and_deterministic(tmp_path):
    clips = _clips([40, 12, 64, 20, 32, 36, 48, 28])
    ds = _write(tmp_path / "ds", clips)
    w = ShardWindows(ds, window=16, windows_per_clip=3, seed=7)
    a = list(w)
    assert len(a) == len(w) == 3 * 7                      # the 12-frame clip is too short
    for s in a:
        c, t0 = clips[s["clip"]], s["start"]
        assert t0 % 4 == 0 and t0 + 16 <= len(c["features"])
        np.testing.assert_array_equal(s["features"].numpy(), c["features"][t0:t0 + 16])
        np.testing.assert_array_equal(s["audio"].numpy(), c["audio"][t0:t0 + 16].astype(np.float32))
        np.testing.assert_array_equal(s["tokens"].numpy(), c["tokens"][t0 // 4:t0 // 4 + 4])
        assert s["features"].dtype == torch.float32 and s["tokens"].dtype == torch.int64
        assert s["caption"] == f"clip {s['clip']}" and ds.caption(s["caption_id"]) == s["caption"]
    key = lambda xs: [(s["clip"], s["start"]) for s in xs]
    assert key(list(w)) == key(a)                          # same (seed, epoch): same stream
    w.set_epoch(1)
    assert key(list(w)) != key(a)                          # next epoch: reshuffled
    assert key(list(ShardWindows(ds, window=16, windows_per_clip=3, seed=8))) != key(a)


def test_process_and_worker_splits_partition_the_epoch(tmp_path):
    ds = _write(tmp_path / "ds", _clips([16] * 10))
    full = sorted(s["clip"] for s in ShardWindows(ds, window=16, seed=1))
    parts = [[s["clip"] for s in ShardWindows(ds, window=16, seed=1, rank=r, world_size=3)] for r in range(3)]
    assert sorted(sum(parts, [])) == full == list(range(10))
    assert all(not (set(parts[i]) & set(parts[j])) for i in range(3) for j in range(i))
    dl = torch.utils.data.DataLoader(ShardWindows(ds, window=16, seed=1), batch_size=2, num_workers=2)
    assert sorted(torch.cat([b["clip"] for b in dl]).tolist()) == full


def test_fit_resumes_exactly_on_shard_windows(tmp_path):
    clips = _clips([32, 40, 24, 48, 36, 28], d=4, seed=1)
    ds = _write(tmp_path / "ds", clips)
    def loader(): return torch.utils.data.DataLoader(ShardWindows(ds, window=8, seed=3, windows_per_clip=2), batch_size=4, drop_last=True)
    def step(model, b):
        x = b["features"]                                    # (b, t, d): predict the next frame
        return {"loss": torch.nn.functional.mse_loss(model(x[:, :-1]), x[:, 1:])}
    def model():
        torch.manual_seed(0); return torch.nn.Linear(4, 4)
    cfg = TrainConfig(lr=1e-2, warmup=1, steps=10, batch_size=4, log_every=2, ckpt_every=4)   # 3 batches per epoch
    ref = model(); fit(ref, step, loader(), cfg, progress=False)
    m = model(); fit(m, step, loader(), cfg, ckpt_dir=tmp_path / "ck", progress=False, stop_at=5)
    m2 = model(); torch.nn.init.zeros_(m2.weight)
    fit(m2, step, loader(), cfg, ckpt_dir=tmp_path / "ck", progress=False)
    assert torch.equal(ref.weight, m2.weight) and torch.equal(ref.bias, m2.bias)
    seen = []
    def record(model, b):
        seen.append(b["clip"].tolist()); return step(model, b)
    fit(model(), record, loader(), dataclasses.replace(cfg, steps=6, ckpt_every=0), progress=False)
    assert seen[:3] != seen[3:]                              # fit calls set_epoch on the IterableDataset: reshuffled
    assert sorted(sum(seen[:3], [])) == sorted(sum(seen[3:], []))


def test_write_clips_and_bad_inputs(tmp_path):
    class C:
        def __init__(self, i): self.name, self.captions, self.x = f"c{i}", ["ünïcode ✓", "two"], np.ones((8 + i, 2)) * i
    ds = write_clips(tmp_path / "wc", [C(i) for i in range(3)], {"x": lambda c: c.x})
    assert ds.captions(2) == ["ünïcode ✓", "two"] and float(ds.clip(2)["x"][0, 0]) == 2.0
    with pytest.raises(FileExistsError, match="already exists"): write_clips(tmp_path / "wc", [C(0)], {"x": lambda c: c.x})
    ds2 = write_clips(tmp_path / "wc", [C(5)], {"x": lambda c: c.x}, overwrite=True)
    assert len(ds2) == 1
    with pytest.raises(ValueError, match="no clips"): ShardWriter(tmp_path / "empty").close()
    with pytest.raises(RuntimeError):
        with ShardWriter(tmp_path / "crash") as w:
            w.add({"x": np.zeros((4, 2))}); raise RuntimeError("boom")
    assert not (tmp_path / "crash").exists() and not list(tmp_path.glob(".crash.tmp-*"))
    with pytest.raises(FileNotFoundError, match="does not exist"): ShardWriter(tmp_path / "no" / "such")
    w = ShardWriter(tmp_path / "bad")
    with pytest.raises(ValueError, match="along axis 0"): w.add({"x": np.float32(1.0)})
    with pytest.raises(ValueError, match="non-empty dict"): w.add({})
    w.abort()


def test_damaged_and_foreign_folders(tmp_path):
    ds = _write(tmp_path / "ds", _clips([16, 16]))
    with pytest.raises(FileNotFoundError, match="not a shard folder"): ShardDataset(tmp_path)
    meta = json.loads((tmp_path / "ds" / "index.json").read_text())
    (tmp_path / "ds" / "index.json").write_text(json.dumps({**meta, "format": "other/9"}))
    with pytest.raises(ValueError, match="format 'other/9'"): ShardDataset(tmp_path / "ds")
    (tmp_path / "ds" / "index.json").write_text(json.dumps(meta))
    (tmp_path / "ds" / "shard_00000" / "audio.bin").unlink()
    with pytest.raises(ValueError, match="audio.bin is missing"): ShardDataset(tmp_path / "ds")
    with pytest.raises(ValueError, match="positive multiple of 4"): ShardWindows(ds, window=0)
