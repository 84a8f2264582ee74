"""Write nbs/stream_latency.json (the stream chapter's latency and memory plot) from `python -m dms.bench stream
--out FILE` results: `python tools/stream_plot_data.py "MACHINE" OUT1.json [OUT2.json ...]`. Keeps, per run, the
settings, the summary, each chunk's stage times (chunks that made motion) and the memory every 10 s of audio."""
import json, sys
from pathlib import Path
from dms.stream import STAGES, motion_rows

def plot_run(res: dict) -> dict:
    made = motion_rows(res["rows"])
    run = {k: res[k] for k in ("seconds", "steps", "chunk_s", "lookahead", "threads", "realtime", "summary")}
    run["generator"] = res["model"]
    run["audio_s"] = [r["audio_s"] for r in made]
    run.update({k: [round(r.get(k, 0.0), 2) for r in made] for k in STAGES})
    run["rss_mb"], last = [], -10.0
    for s, m in res["rss_mb"]:
        if s - last >= 10.0: run["rss_mb"].append([s, round(m, 1)]); last = s
    return run

if __name__ == "__main__":
    machine, outs = sys.argv[1], sys.argv[2:]
    if not outs: sys.exit("usage: python tools/stream_plot_data.py MACHINE OUT.json [OUT.json ...]")
    runs = [plot_run(json.loads(Path(p).read_text())) for p in outs]
    Path("nbs/stream_latency.json").write_text(json.dumps(dict(machine=machine, runs=runs)))
    print(f"wrote nbs/stream_latency.json: {len(runs)} runs")
