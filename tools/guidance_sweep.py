#!/usr/bin/env python
"""Choose decoding settings on VALIDATION paraphrases, never on the control suite's own prompts.

    python tools/guidance_sweep.py CHECKPOINT [--guidance 3 6 9] [--steps 24] [--seeds 0 1]

The 18 prompts below are other wordings of the control suite's checks (dms.controls.PROMPTS holds the test
wordings); a setting picked here is then reported once on the suite with tools/heldout_report.py."""
from __future__ import annotations
import argparse, sys

VAL = (("wave_left", "a person raises the left hand high and waves", None),
       ("wave_right", "someone holds the right arm up and waves hello", None),
       ("point_left", "a person extends the left arm to point forward", None),
       ("point_right", "pointing with the right arm, someone indicates a spot ahead", None),
       ("fist_left", "a person clenches the left hand into a fist", None),
       ("fist_right", "someone makes a fist with the right hand", None),
       ("open_left", "a person spreads the fingers of the left hand wide", None),
       ("open_right", "someone opens the right hand with the fingers spread", None),
       ("turn_left", "a person turns around toward the left side", None),
       ("turn_right", "someone turns to the right while standing", None),
       ("stroll", "a person wanders forward slowly", None),
       ("walk", "a person walks ahead at a regular speed", None),
       ("jog", "someone runs forward at a light jog", None),
       ("jump", "a person hops up into the air", None),
       ("squat", "someone bends the knees and squats down low", None),
       ("still", "a person stands without moving at all", None),
       ("dance_90", "a person dances along to the rhythm", 90.0),
       ("dance_130", "a person dances along to the rhythm", 130.0))

def val_prompts() -> tuple:
    "VAL as `dms.controls.Prompt`s (the dance prompts carry their tempo)."
    from dms.controls import Prompt
    return tuple(Prompt(k, t) if bpm is None else Prompt(k, t, bpm=bpm) for k, t, bpm in VAL)

def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("checkpoint", help="pipeline folder")
    ap.add_argument("--guidance", type=float, nargs="+", default=[3.0, 6.0, 9.0], help="guidance scales to try")
    ap.add_argument("--steps", type=int, default=24, help="decoding steps")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1], help="seeds per prompt")
    a = ap.parse_args(argv)
    import torch
    from dms.pipeline import DMS
    from dms.controls import run_controls
    torch.set_num_threads(1)
    prompts = val_prompts()
    pipe = DMS.from_pretrained(a.checkpoint)
    for g in a.guidance:
        ct = run_controls(pipe, seeds=tuple(a.seeds), prompts=prompts, guidance=g, steps=a.steps)
        fails = [f"{r['check']}/s{r['seed']}" for r in ct.rows if not r["holds"]]
        print(f"guidance {g}: {ct.fraction:.0%} ({sum(r['holds'] for r in ct.rows)}/{len(ct.rows)}) fails {fails}", flush=True)
    return 0

if __name__ == "__main__":
    sys.exit(main())
