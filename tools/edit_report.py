#!/usr/bin/env python
"""How well `DMS.edit` follows a new prompt inside the span it regenerates, and how smooth its seams are, per
decoding setting: the control suite's checks (dms.controls) measured on the edited span.

    python tools/edit_report.py [CHECKPOINT] [--seeds 0 1 2 3] [--wording suite blind] [--steps S --guidance-until G --critic-until K]

Without decoding flags the edits run the plain loop (`SampleConfig()`: 24 steps, every step guided and critic-scored).

For each seed a base motion is generated ("a person goes forward on foot at an ordinary pace", 8 s); then for every
control prompt without audio (16 of the 18) frames 60-180 (seconds 2-6) of all parts are regenerated with that prompt
as text, and every check that reads only those prompts is measured on frames 60-180 of the result. The seam value of
an edit is the largest joint acceleration (m/s^2) over frames 56-63 (the start of the span and the first frames of its
fade-in) and 180-187 (the 4-frame fade-out after it, and 4 more), next to the largest inside the span away from its
ends (frames 70-170). The windows stay put when `--blend` changes the fade."""
from __future__ import annotations
import argparse, json, statistics, sys, time

BASE = "a person goes forward on foot at an ordinary pace"
SPAN = (60, 180)

def max_accel(p, fps: float = 30.0):
    "Largest joint acceleration per frame, (T-2,) m/s^2."
    import numpy as np
    a = np.diff(p, n=2, axis=0) * fps * fps                                       # (T-2, J, 3)
    return np.linalg.norm(a, axis=-1).max(-1)

def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("checkpoint", nargs="?", default=None, help="pipeline folder (default: the bundled model)")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3])
    ap.add_argument("--wording", nargs="+", choices=("suite", "blind"), default=["suite", "blind"])
    ap.add_argument("--steps", type=int, default=None, help="decoding steps of the edits; settings not given are SampleConfig()'s, the plain loop (default 24)")
    ap.add_argument("--guidance-until", type=float, default=None, help="default 1 (every step guided)")
    ap.add_argument("--critic-until", type=float, default=None, help="default 1 (every step critic-scored)")
    ap.add_argument("--blend", type=int, default=None, help="frames to fade over at each end of the span (default: edit's own, 4)")
    ap.add_argument("--out", default=None, help="also write the JSON summary here")
    a = ap.parse_args(argv)
    import numpy as np
    from dms.pipeline import DMS
    from dms.controls import PROMPTS, BLIND_PROMPTS, CONTROLS, measure_controls
    from dms.sampling import sample_config
    pipe = DMS.from_pretrained(a.checkpoint)
    sc = sample_config(steps=a.steps, guidance_until=a.guidance_until, critic_until=a.critic_until)
    wordings = dict(suite=PROMPTS, blind=BLIND_PROMPTS)
    held, total, seams, inner, t_edit, per_check = 0, 0, [], [], [], {}
    lo, hi = SPAN
    for s in a.seeds:
        base = pipe(text=BASE, seconds=8.0, seed=s)
        for w in a.wording:
            prompts = [p for p in wordings[w] if p.bpm is None]
            keys = {p.key for p in prompts}
            controls = [c for c in CONTROLS if set(c.needs) <= keys]
            spans = {}
            for p in prompts:
                t = time.perf_counter()
                out = pipe.edit(base, frames=SPAN, text=p.text, seed=s, cfg=sc, **({} if a.blend is None else dict(blend=a.blend)))
                t_edit.append(time.perf_counter() - t)
                pos = out.positions
                spans[p.key] = pos[lo:hi]
                acc = max_accel(pos)                                                   # acc[i] is at frame i + 1
                seams.append(float(max(acc[lo - 5:lo + 3].max(), acc[hi - 1:hi + 7].max())))   # frames lo-4..lo+3, hi..hi+7
                inner.append(float(acc[lo + 10:hi - 10].max()))
            for r in measure_controls(spans, controls):
                held += r["holds"]; total += 1
                per_check.setdefault(f"{w}:{r['check']}", []).append(bool(r["holds"]))
    res = dict(checkpoint=a.checkpoint or "bundled", blend=4 if a.blend is None else a.blend, steps=sc.steps, guidance_until=sc.guidance_until, critic_until=sc.critic_until,
               seeds=a.seeds, wording=a.wording, held=held, total=total,
               seam_accel_median=round(statistics.median(seams), 2), inner_accel_median=round(statistics.median(inner), 2),
               edit_s_median=round(statistics.median(t_edit), 3),
               fails={k: len(v) - sum(v) for k, v in per_check.items() if not all(v)})
    print(json.dumps(res))
    if a.out:
        with open(a.out, "w") as fh: json.dump(res, fh, indent=1)
    return 0

if __name__ == "__main__":
    sys.exit(main())
