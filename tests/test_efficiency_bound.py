"tools/efficiency_bound.py: the products' share of a sample and the efficiency bound it implies, one JSON line."
import json, subprocess, sys
from pathlib import Path
import pytest, torch

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.skipif(not torch.backends.mkldnn.is_available(), reason="this torch has no oneDNN")
def test_efficiency_bound_reports_the_products_share_and_a_bound_above_the_efficiency():
    r = subprocess.run([sys.executable, str(ROOT / "tools/efficiency_bound.py"), "--config", "tiny", "--steps", "2",
                        "--rounds", "1"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    row = json.loads(r.stdout.strip().splitlines()[-1])
    assert (row["config"], row["steps"], row["rounds"]) == ("tiny", 2, 1)
    assert 0.5 < row["product_share"] < 1                  # tiny's products are most of its FLOPs, attention the rest
    assert 0 < row["product_time"] < 1 and row["product_ms"] < row["wall_ms"]
    assert 0 < row["efficiency"] < row["bound"]            # the products alone take less time than the whole sample
    assert abs(row["bound"] * row["product_time"] - row["efficiency"]) < 0.02 * row["bound"]   # the same FLOPs over both times


def test_sampling_benchmark_reports_the_efficiency_against_either_kernels_reference(monkeypatch):
    "`efficiency` divides by a reference by the sampler's own kernels; `efficiency_best` by the faster of torch's and oneDNN's, run by run."
    from dms import bench
    if not torch.backends.mkldnn.is_available(): pytest.skip("this torch has no oneDNN: one kernel, one reference")
    kernels = []
    orig = bench._matmul_rate
    monkeypatch.setattr(bench, "_matmul_rate", lambda *a: kernels.append(a[-1]) or orig(*a))
    r = bench.bench_sampling("tiny", seconds=1, steps=2, repeats=3, ar=False, kernels="aten")
    assert kernels == ["aten", "onednn"] * 3                                  # a burst of each after every timed run
    assert (r["reference_kernels"], r["other_kernels"]) == ("aten", "onednn")
    assert r["efficiency_best"] <= r["efficiency"] and r["efficiency_best_range"][1] <= r["efficiency_range"][1]
    assert r["matmul_gflops_other"] > 0
    packed = bench.bench_sampling("tiny", seconds=1, steps=2, repeats=1, ar=False, kernels="onednn")
    assert (packed["reference_kernels"], packed["other_kernels"]) == ("onednn", "aten")
    assert bench.bench_sampling("tiny", seconds=1, steps=2, repeats=1, ar=False, bf16=True)["efficiency_best"] is None   # one dtype's reference only
