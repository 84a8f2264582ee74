#!/usr/bin/env python
"""How well `DMS.stream` follows its prompt and the music, and how smooth its joins are, per decoding setting: the
control suite's checks (dms.controls) measured on streamed motion.

    python tools/stream_report.py [CHECKPOINT] [--seeds 0 1 2 3] [--wording suite blind] [--steps 8 --guidance-until G --critic-until K] [--audio-share F]

Every prompt of the chosen wordings is streamed for --seconds (6, the suite's length) in 1 s chunks with a 1 s
look-ahead over a synthetic beat track: its own tempo for the two dance prompts, 120 BPM for the others (a stream is
never silent, so these checks run with music playing, unlike the offline suite's). All 18 checks of a wording are
measured on the joined pieces (raw, as a stream yields them: no foot cleaning). A join's speed is the mean joint speed
of the frame step into a piece's first frame; it is set beside the largest speed inside the pieces."""
from __future__ import annotations
import argparse, json, statistics, sys, time

def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("checkpoint", nargs="?", default=None, help="pipeline folder (default: the bundled model)")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3])
    ap.add_argument("--wording", nargs="+", choices=("suite", "blind"), default=["suite", "blind"])
    ap.add_argument("--steps", type=int, default=8, help="decoding steps per window (default 8, the stream's)")
    ap.add_argument("--guidance-until", type=float, default=1.0, help="default 1 (every step guided)")
    ap.add_argument("--critic-until", type=float, default=1.0, help="default 1 (every step critic-scored)")
    ap.add_argument("--audio-share", type=float, default=None, help="compositional guidance (SampleConfig.audio_share; default: joint)")
    ap.add_argument("--seconds", type=float, default=6.0, help="seconds of audio (and motion) per stream")
    ap.add_argument("--out", default=None, help="also write the JSON summary here")
    a = ap.parse_args(argv)
    import numpy as np
    import dms.stream  # noqa: F401  (adds DMS.stream)
    from dms.pipeline import DMS
    from dms.stream import feed
    from dms.audio import synth_beat_track
    from dms.bench import joint_speed
    from dms.controls import PROMPTS, BLIND_PROMPTS, CONTROLS, measure_controls
    pipe, sr = DMS.from_pretrained(a.checkpoint), 22050
    wordings = dict(suite=PROMPTS, blind=BLIND_PROMPTS)
    held, total, dance_held, dance_total, joins, inside, wall, per_check = 0, 0, 0, 0, [], [], [], {}
    for s in a.seeds:
        for w in a.wording:
            motions = {}
            for p in wordings[w]:
                wave = synth_beat_track(bpm=p.bpm or 120.0, seconds=a.seconds, sample_rate=sr, seed=s)
                t = time.perf_counter()
                pieces = list(pipe.stream(feed(wave, sr, 1.0), sr, text=p.text, steps=a.steps, seed=s,
                                          guidance_until=a.guidance_until, critic_until=a.critic_until,
                                          audio_share=a.audio_share))
                wall.append(time.perf_counter() - t)
                pos = np.concatenate([q.positions for q in pieces])
                v = joint_speed(pos)                                           # v[i]: frame i -> i + 1
                at = [q.conditions["start_frame"] - 1 for q in pieces[1:] if 1 <= q.conditions["start_frame"] <= len(v)]
                keep = np.ones(len(v), bool); keep[at] = False
                joins.append(float(v[at].max()) if at else 0.0); inside.append(float(v[keep].max()))
                motions[p.key] = pos
            for r in measure_controls(motions, CONTROLS):
                held += r["holds"]; total += 1
                if r["check"].startswith("dance_"): dance_held += r["holds"]; dance_total += 1
                per_check.setdefault(f"{w}:{r['check']}", []).append(bool(r["holds"]))
    res = dict(checkpoint=a.checkpoint or "bundled", steps=a.steps, guidance_until=a.guidance_until,
               critic_until=a.critic_until, audio_share=a.audio_share, seconds=a.seconds, seeds=a.seeds, wording=a.wording, held=held, total=total,
               dance_held=dance_held, dance_total=dance_total, join_speed_median=round(statistics.median(joins), 3),
               inside_max_speed_median=round(statistics.median(inside), 3), stream_s_median=round(statistics.median(wall), 3),
               fails={k: len(v) - sum(v) for k, v in per_check.items() if not all(v)})
    print(json.dumps(res))
    if a.out:
        with open(a.out, "w") as fh: json.dump(res, fh, indent=1)
    return 0

if __name__ == "__main__":
    sys.exit(main())
