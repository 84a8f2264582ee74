"""Trainer tests: accumulation equivalence, data kinds, resume, bad inputs, AMP, schedule properties."""
import dataclasses, json, math
import pytest
import torch
from hypothesis import given, settings, strategies as st
from dms.checkpoint import config_from_dict, config_to_dict, list_checkpoints
from dms.train import History, TrainConfig, cosine_with_warmup, fit, make_loader

torch.set_num_threads(1)


def _data(n=32, seed=0):
    g = torch.Generator().manual_seed(seed)
    x = torch.randn(n, 4, generator=g)
    return torch.utils.data.TensorDataset(x, x @ torch.randn(4, 2, generator=g))


def _model(seed=0):
    torch.manual_seed(seed)
    return torch.nn.Sequential(torch.nn.Linear(4, 16), torch.nn.GELU(), torch.nn.Linear(16, 2))


def _mse(model, batch):
    x, y = batch
    return {"loss": torch.nn.functional.mse_loss(model(x), y), "extra": 1.5}


CFG = TrainConfig(lr=1e-2, warmup=2, steps=12, batch_size=8, log_every=3, seed=0)


def _params(m): return torch.cat([p.detach().flatten() for p in m.parameters()])


def test_grad_accum_matches_big_batch():
    a, b = _model(), _model()
    ca, cb = CFG, dataclasses.replace(CFG, grad_accum=4)
    ha = fit(a, _mse, make_loader(_data(), ca), ca, progress=False)
    hb = fit(b, _mse, make_loader(_data(), cb), cb, progress=False)
    assert torch.allclose(_params(a), _params(b), atol=1e-6)
    assert ha.series("loss")[1] == pytest.approx(hb.series("loss")[1], abs=1e-6)
    assert not torch.allclose(_params(a), _params(_model()))


def test_history_rows_and_eval_modes(tmp_path):
    class Frozen0(torch.nn.Sequential):   # keeps its first layer in eval mode, as a model with a frozen encoder would
        def train(self, mode=True):
            super().train(mode); self[0].eval(); return self
    m = Frozen0(*_model())
    seen = []
    def ev(model):
        seen.append(model.training)
        return {"loss": float(_mse(model, _data(8, seed=1)[:])["loss"])}
    h = fit(m, _mse, make_loader(_data(), CFG), dataclasses.replace(CFG, eval_every=6), eval_fn=ev, progress=False)
    assert h.series("loss")[0] == [3, 6, 9, 12]
    assert h.series("eval_loss")[0] == [6, 12] and seen == [False, False]
    assert h.last("extra") == 1.5 and h.last("lr") > 0 and "grad_norm" in h.keys()
    assert m[0].training is False and m[2].training is True
    h.to_json(tmp_path / "h.json"); assert History.from_json(tmp_path / "h.json") == h
    assert h.series("loss")[1][-1] < h.series("loss")[1][0]


def test_data_kinds_list_callable_iterator():
    batches = list(make_loader(_data(), CFG))
    epochs = []
    def per_epoch(e):
        epochs.append(e); return batches
    h1 = fit(_model(), _mse, batches, CFG, progress=False)
    h2 = fit(_model(), _mse, per_epoch, CFG, progress=False)
    assert h1.series("loss") == h2.series("loss") and epochs == [0, 1, 2]      # 4 batches per epoch, 12 steps
    h3 = fit(_model(), _mse, iter(batches * 3), CFG, progress=False)
    assert h3.series("loss") == h1.series("loss")
    with pytest.raises(ValueError, match="ran out after 4 batches"):
        fit(_model(), _mse, iter(batches), CFG, progress=False)


def test_resume_with_stop_at_and_iterator(tmp_path):
    batches = list(make_loader(_data(), CFG))
    ref = _model(); fit(ref, _mse, lambda e: batches, CFG, progress=False)
    m = _model(); c = dataclasses.replace(CFG, ckpt_every=5, keep_last=1)
    fit(m, _mse, iter(batches * 3), c, ckpt_dir=tmp_path, progress=False, stop_at=7)
    assert [s for s, _ in list_checkpoints(tmp_path)] == [7]
    m2 = _model(seed=5)
    h = fit(m2, _mse, iter(batches * 3), c, ckpt_dir=tmp_path, progress=False)   # a fresh iterator is fast-forwarded
    assert torch.allclose(_params(ref), _params(m2), atol=1e-7)
    assert h.series("loss")[0] == [3, 6, 9, 12]
    h_again = fit(m2, _mse, iter(batches * 3), c, ckpt_dir=tmp_path, progress=False)  # already done: nothing to do
    assert h_again == h


def test_bad_step_fn_and_data():
    dl = make_loader(_data(), CFG)
    with pytest.raises(ValueError, match="must return a dict with a 'loss'"):
        fit(_model(), lambda m, b: _mse(m, b)["loss"], dl, CFG, progress=False)
    with pytest.raises(ValueError, match="scalar tensor"):
        fit(_model(), lambda m, b: {"loss": (m(b[0]) - b[1]).pow(2)}, dl, CFG, progress=False)
    with pytest.raises(FloatingPointError, match="at step 0"):
        fit(_model(), lambda m, b: {"loss": m(b[0]).sum() * float("nan")}, dl, CFG, progress=False)
    with pytest.raises(ValueError, match="no batches"):
        fit(_model(), _mse, make_loader(_data(4), CFG), CFG, progress=False)
    with pytest.raises(ValueError, match="cfg must be a TrainConfig"):
        fit(_model(), _mse, dl, {"lr": 1}, progress=False)
    with pytest.raises(ValueError, match="training data must be"):
        fit(_model(), _mse, 42, CFG, progress=False)
    frozen = _model(); [p.requires_grad_(False) for p in frozen.parameters()]
    with pytest.raises(ValueError, match="nothing to train"):
        fit(frozen, _mse, dl, CFG, progress=False)


@pytest.mark.parametrize("kw", [dict(lr=0), dict(lr=float("nan")), dict(warmup=-1), dict(grad_accum=0), dict(amp="fp32"),
                                dict(min_lr_ratio=2.0), dict(steps=1.5)])
def test_bad_config(kw):
    with pytest.raises(ValueError, match="TrainConfig"): TrainConfig(**kw)


def test_config_json_round_trip():
    c = TrainConfig(lr=1e-3, betas=(0.8, 0.9), amp="bf16")
    assert config_from_dict(TrainConfig, json.loads(json.dumps(config_to_dict(c)))) == c


def test_amp_bf16_on_cpu_trains():
    m = _model(); c = dataclasses.replace(CFG, amp="bf16", steps=20, lr=2e-2)
    h = fit(m, _mse, make_loader(_data(), c), c, progress=False)
    assert m[0].weight.dtype == torch.float32                  # weights stay fp32, only the compute is bf16
    assert h.series("loss")[1][-1] < 0.5 * h.series("loss")[1][0]


@settings(max_examples=200, deadline=None)
@given(warmup=st.integers(0, 50), total=st.integers(1, 500), r=st.floats(0, 1), s=st.integers(0, 600))
def test_schedule_bounds_and_monotone(warmup, total, r, s):
    v = cosine_with_warmup(s, warmup, total, r)
    assert 0 < v <= 1 + 1e-12 or (v == 0 and r == 0 and s >= total)
    if s >= warmup: assert r - 1e-12 <= v and cosine_with_warmup(s + 1, warmup, total, r) <= v + 1e-12
    else: assert cosine_with_warmup(s + 1, warmup, total, r) >= v - 1e-12 or s + 1 >= warmup


def test_resume_with_changed_config_warns_and_continues(tmp_path, caplog):
    c = dataclasses.replace(CFG, ckpt_every=6)
    m = _model(); fit(m, _mse, make_loader(_data(), c), c, ckpt_dir=tmp_path, progress=False)
    longer = dataclasses.replace(c, steps=15)
    with caplog.at_level("WARNING", logger="dms.train"):
        h = fit(m, _mse, make_loader(_data(), longer), longer, ckpt_dir=tmp_path, progress=False)
    assert "changed TrainConfig" in caplog.text and "'steps': (12, 15)" in caplog.text
    assert h.series("loss")[0] == [3, 6, 9, 12, 15]
    assert [s for s, _ in list_checkpoints(tmp_path)] == [6, 12, 15]


def test_nan_eval_metric_does_not_break_checkpoints(tmp_path):
    c = dataclasses.replace(CFG, steps=4, eval_every=2, ckpt_every=2)
    h = fit(_model(), _mse, make_loader(_data(), c), c, eval_fn=lambda m: {"score": float("nan")}, ckpt_dir=tmp_path, progress=False)
    assert math.isnan(h.last("eval_score"))
    h2 = fit(_model(), _mse, make_loader(_data(), c), c, ckpt_dir=tmp_path, progress=False)   # resumes (already done)
    assert len(h2) == len(h) and math.isnan(h2.last("eval_score"))
