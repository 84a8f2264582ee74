"Tests of dms.controls: paraphrases are no training captions; the checks hold on right motion and fail on mirrored motion."
import re
import numpy as np
import pytest
from dms import controls as C
from dms.data import mirror_clip
from dms.procedural import PROCEDURAL_KINDS, procedural_clip
from dms.representation import mirror_positions


def _norm(s): return " ".join(re.sub(r"[^a-z0-9 ]", " ", s.lower()).split())


def test_no_prompt_is_a_training_caption():
    "None of the control prompts appears among the procedural generator's captions (both sides, many seeds)."
    seen = set()
    for kind in PROCEDURAL_KINDS:
        for s in range(40):
            c = procedural_clip(kind, seed=s)
            seen |= {_norm(t) for t in c.captions} | {_norm(t) for t in mirror_clip(c).captions}
    from dms.data import bundled_clips
    seen |= {_norm(t) for c in bundled_clips(n_procedural=0, mocap=True) for t in c.captions}   # the real clips too
    assert len(seen) > 100                                     # the sample covers the phrasings
    known = procedural_clip("wave", seed=0).captions[0]
    assert _norm(known.upper() + ".") in seen                  # the check does see a training caption, whatever its case
    clash = [p.text for p in C.PROMPTS + C.BLIND_PROMPTS if _norm(p.text) in seen]
    assert clash == []


@pytest.mark.parametrize("prompts", ["PROMPTS", "BLIND_PROMPTS"])
def test_prompt_keys_cover_every_control(prompts):
    prompts = getattr(C, prompts)
    keys = {p.key for p in prompts}
    assert len(keys) == len(prompts)
    assert {k for c in C.CONTROLS for k in c.needs} <= keys


@pytest.fixture(scope="module")
def ref():
    return {s: C.reference_motions(s) for s in (0, 1)}


def _model(ref, flip=False, swap=None):
    "A stand-in pipeline returning the reference motion of a prompt (mirrored with `flip`; `swap` maps keys to others)."
    def pipe(text, audio, seconds, seed, **kw):
        key = next(p.key for p in C.PROMPTS if p.text == text and
                   (p.bpm is None or np.array_equal(audio[0], C._audio(p, seconds, seed)[0])))
        pos = ref[seed][(swap or {}).get(key, key)]
        return mirror_positions(pos) if flip else pos
    return pipe


def test_right_motion_passes_and_mirrored_fails(ref):
    assert C.run_controls(_model(ref), seeds=(0, 1)).fraction == 1.0
    flipped = C.run_controls(_model(ref, flip=True), seeds=(0,))
    failed = {r["check"] for r in flipped.rows if not r["holds"]}
    assert {"wave_left", "wave_right", "turn_left", "turn_right", "point_left", "point_right"} <= failed
    assert {"speed_order", "jump", "squat", "still", "dance_90", "dance_130"}.isdisjoint(failed)   # no side in these


def test_wrong_speed_tempo_and_stillness_fail(ref):
    "Speeds in the wrong order, one dance for both tempi, a walk for 'stand still' and a squat for a jump are caught."
    swap = dict(stroll="jog", jog="stroll", dance_130="dance_90", still="walk", jump="squat")
    rows = {r["check"]: r for r in C.run_controls(_model(ref, swap=swap), seeds=(0,)).rows}
    assert not any(rows[k]["holds"] for k in ("speed_order", "dance_130", "still", "jump"))
    assert rows["dance_90"]["holds"] and rows["squat"]["holds"]


def test_table_and_bad_input(ref):
    tab = C.run_controls(_model(ref), seeds=(0,))
    md = tab.to_markdown()
    assert md.startswith("| check | expect | seed 0 |") and f"{len(C.CONTROLS)} of {len(C.CONTROLS)} hold (100 %)" in md
    with pytest.raises(ValueError, match="seeds must name at least one seed"): C.run_controls(_model(ref), seeds=())
    with pytest.raises(ValueError, match="lacks the prompt keys"): C.measure_controls({"jump": ref[0]["jump"]})
    with pytest.raises(ValueError, match="positions"): C.measure_controls({k: np.zeros((2, 52, 3)) for k in ref[0]})
    with pytest.raises(ValueError, match="side must be"): C.hand_raise(ref[0]["jump"], "middle")
