"Integration and bad-input tests for dms.ablations (tiny random parts; no trained weights needed)."
import json
import numpy as np
import pytest
import torch
from dms import ablations as A
from dms.evaluator import Evaluator, evaluator_config
from dms.pipeline import tiny_random_pipeline
from dms.procedural import procedural_clips

torch.set_num_threads(1)

@pytest.fixture(scope="module")
def pipe():
    return tiny_random_pipeline(0)

def test_score_decoding_rows(pipe):
    clips = procedural_clips(3, seed=0)
    ev = Evaluator(evaluator_config("tiny", text_dim=pipe.text_encoder.dim), text_encoder=pipe.text_encoder).eval()
    res = A.score_decoding(pipe, clips, ev, {"s1": dict(steps=1), "s2c": dict(steps=2, use_critic=False)}, repeats=1)
    assert sorted(res) == ["s1", "s2c"]
    assert res["s2c"]["settings"] == dict(steps=2, use_critic=False)
    assert res["s1"]["rows"]["real"] == res["s2c"]["rows"]["real"]      # same cases and seeds for every setting
    assert res["s1"]["rows"]["real"]["fid"]["mean"] == pytest.approx(0.0, abs=1e-6)
    assert res["s1"]["rows"]["s1"]["fid"]["mean"] > 0                  # random weights are not the data
    json.dumps(res)                                                    # stored as JSON

def test_decoding_fn_caps_length(pipe):
    fn = A.decoding_fn(pipe, steps=1, max_seconds=1.0)
    out = fn(["a person walks"], [None], [10.0], 0)
    assert len(out) == 1 and out[0].shape[1:] == (52, 3) and len(out[0]) <= 31

def test_decoding_fn_same_seed_same_motion(pipe):
    fn = A.decoding_fn(pipe, steps=2)
    a, b = fn(["wave"], [None], [1.0], 3)[0], fn(["wave"], [None], [1.0], 3)[0]
    np.testing.assert_allclose(a, b)

def test_reconstruct_rejects_bad_input(pipe):
    with pytest.raises(ValueError, match="features\\[0\\]"):
        A.reconstruct(pipe.tokenizer, [np.zeros((100, 317, 1), np.float32)])
    with pytest.raises(ValueError, match="nothing to reconstruct"):
        A.reconstruct(pipe.tokenizer, [np.zeros((30, 317), np.float32)])

def test_history_at_and_summary(tmp_path):
    hf = tmp_path / "history.json"
    hf.write_text(json.dumps([{"step": 5, "eval_mpjpe_body_mm": 1.5}]))
    assert A.history_at(hf, 5) == {"mpjpe_body_mm": 1.5}
    with pytest.raises(ValueError, match="step 6"):
        A.history_at(hf, 6)
    p = tmp_path / "s.json"
    A.update_summary("x", 1, p); A.update_summary("x", 2, p)
    assert A.load_summary(p) == {"x": 2}

def test_markdown_table_handles_missing_and_nan():
    t = A.markdown_table({"r": {"a": float("nan"), "b": None}}, {"a": "A", "b": "B", "c": "C"})
    assert t.splitlines()[-1] == "| r | – | – | – |"
