"tools/gpu_bench.sh, issue 16's GPU run prepared for a device machine, runs end to end here on the CPU."
import json, os, subprocess, sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

def test_gpu_bench_script_writes_a_line_per_run_and_fails_on_a_bad_one(tmp_path):
    env = {**os.environ, "DEVICE": "cpu", "CONFIGS": "tiny nonsense", "BATCHES": "1 2", "SETTINGS": "2 0.5 0.5 --no-critic",
           "LEN": "1", "REPEATS": "1", "PY": sys.executable, "OUT": str(tmp_path)}
    r = subprocess.run(["bash", str(ROOT / "tools/gpu_bench.sh")], env=env, capture_output=True, text=True, timeout=300)
    assert r.returncode == 1, r.stdout + r.stderr                           # the 'nonsense' preset's lines failed
    assert r.stdout.count("FAILED: nonsense") == 2 and "FAILED: tiny" not in r.stdout
    rows = [json.loads(line) for line in (tmp_path / "sampling.jsonl").read_text().splitlines()]
    # one JSON line per run, in order, with the extra flag passed through (--no-critic: 2 steps, 2 passes)
    assert [(x["config"], x["batch"], x["steps"], x["mlm_evals"], x["device"]) for x in rows] == \
        [("tiny", 1, 2, 2, "cpu"), ("tiny", 2, 2, 2, "cpu")]
    assert abs(rows[1]["per_sample_ms"] - rows[1]["mlm_ms"] / 2) < 0.01      # both rounded in the JSON
    assert "torch" in (tmp_path / "device.txt").read_text()
