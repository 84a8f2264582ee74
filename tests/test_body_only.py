"Body-only HumanML3D mode: one body stream on t2m22 (HumanML3D's own 263-d features at 20 fps), end to end."
import json

import numpy as np
import pytest
import torch

from dms.cli import main
from dms.fixtures import write_fixture_dataset
from dms.generator import GeneratorConfig, MotionGenerator, generator_config
from dms.representation import humanml3d_features, recover_from_ric, synthetic_walk
from dms.tokenizer_training import load_tokenizer
from dms.vqvae import BODY_ONLY, PartNormalizer, TokenizerConfig, WholeBodyTokenizer, tokenizer_config, vq_config

torch.set_num_threads(1)
TINY = dict(width=16, depth=1, num_codes=16, kmeans_iters=2)


def _walk_features(T=81, seed=0):
    return humanml3d_features(synthetic_walk(T, "t2m22", fps=20.0, seed=seed))   # (T-1, 263)


def _body_tokenizer(**kw):
    f = _walk_features()
    cfg = tokenizer_config("tiny", **BODY_ONLY, **{**TINY, **kw})
    return WholeBodyTokenizer.from_config(cfg, PartNormalizer.fit([f], cfg.codes, cfg.skeleton)), f


def test_body_only_config_has_one_stream_of_263_features():
    cfg = tokenizer_config("tiny", **BODY_ONLY)
    assert cfg.streams == ("body",) and cfg.left_hand is None and cfg.right_hand is None
    assert cfg.body.input_dim == 263 and cfg.keep_root_xz and cfg.skeleton == "t2m22"
    whole = tokenizer_config("tiny")
    assert whole.streams == ("body", "left_hand", "right_hand") and whole.body.input_dim == 135 and not whole.keep_root_xz
    with pytest.raises(ValueError, match=r"needs a VQConfig for each of \('body',\)"):
        TokenizerConfig(vq_config("tiny", "body", **BODY_ONLY), vq_config("tiny", "left_hand"), None, "gprvc", "t2m22", True)
    with pytest.raises(ValueError, match="left_hand"):
        TokenizerConfig(vq_config("tiny", "body"))               # smplx52 needs both hands


def test_body_only_tokenizer_keeps_the_root_velocity_and_round_trips(tmp_path):
    tok, f = _body_tokenizer()
    x = torch.as_tensor(f[None, :80])
    codes = tok.encode(x)
    assert codes.shape == (1, 20, 1) and tok.streams == ("body",) and tok.fps == 20.0 and not tok.needs_global
    y = tok.decode(codes)
    assert y.shape == (1, 80, 263)
    assert y[0, :, 1:3].abs().sum() > 0                          # root xz velocity decoded, not zeroed
    with pytest.raises(ValueError, match=r"codes must have shape \(b, n, 1\)"): tok.decode(torch.zeros(1, 4, 3, dtype=torch.long))
    with pytest.raises(ValueError, match="263"): tok.encode(torch.zeros(1, 8, 317))
    out = tok.training_step(x)
    assert out["loss"].requires_grad and "body_recon" in out and not any(k.startswith("left_hand") for k in out)
    tok.save(tmp_path / "tok")
    back = load_tokenizer(tmp_path / "tok")
    assert back.config == tok.config and sorted(p.name for p in (tmp_path / "tok").glob("normalizer_*")) == ["normalizer_body.npz"]
    torch.testing.assert_close(back.decode(codes), tok.decode(codes))


def test_bundled_three_stream_tokenizer_is_unchanged():
    tok = load_tokenizer()
    assert tok.streams == ("body", "left_hand", "right_hand") and tok.needs_global and tok.fps == 30.0
    assert tok.config.keep_root_xz is False and len(tok.codebook_sizes) == 3


def test_one_stream_generator_config_and_forward():
    cfg = generator_config("tiny", codebook_sizes=(16,), text_dim=8, audio_dim=4, streams=("body",))
    assert cfg.num_streams == 1 and cfg.stream_names == ("body",)
    assert GeneratorConfig.from_dict(json.loads(cfg.to_json())) == cfg
    assert GeneratorConfig(codebook_sizes=(8, 8, 8)).stream_names == ("body", "left_hand", "right_hand")   # old configs
    with pytest.raises(ValueError, match="streams must be 1 distinct names"):
        generator_config("tiny", codebook_sizes=(16,), streams=("body", "left_hand"))
    model = MotionGenerator(cfg).eval()
    logits, critic = model(torch.zeros(2, 6, 1, dtype=torch.long), text=torch.randn(2, 3, 8))
    assert logits.shape == (2, 6, 1, 16) and critic.shape == (2, 6, 1)


def test_random_body_only_pipeline_decodes_to_t2m22_at_20_fps(tmp_path):
    from dms.pipeline import DMS, tiny_random_pipeline
    from dms.text import tiny_text_encoder
    te = tiny_text_encoder("bert", dim=32)
    tok, _ = _body_tokenizer()
    gen = MotionGenerator(generator_config("tiny", text_dim=te.dim, codebook_sizes=tok.codebook_sizes, streams=tok.streams, window=8))
    pipe = DMS(te, None, tok, None, gen)
    m = pipe(text="a person walks", seconds=3.0, steps=2)                      # 60 frames = 15 tokens: two windows
    assert m.positions.shape == (60, 22, 3) and m.fps == 20.0 and m.features.shape == (60, 263)
    assert pipe(timeline=[{"start": 0, "end": 3, "text": "walks"}], seconds=None, steps=2).positions.shape == (60, 22, 3)
    pipe.save_pretrained(tmp_path / "p")
    assert not (tmp_path / "p" / "global").exists()
    back = DMS.from_pretrained(tmp_path / "p", text_encoder=te)
    assert back.global_predictor is None and back.streams == ("body",)
    np.testing.assert_allclose(back(text="a person walks", seconds=1.0, steps=2).positions,
                               pipe(text="a person walks", seconds=1.0, steps=2).positions, atol=1e-5)
    whole = tiny_random_pipeline(text_encoder=te)
    with pytest.raises(ValueError, match="a global predictor is needed"):
        DMS(te, whole.audio_features, whole.tokenizer, None, whole.generator)
    with pytest.raises(ValueError, match="tokenizer streams"):
        DMS(te, None, tok, None, MotionGenerator(generator_config("tiny", text_dim=te.dim, codebook_sizes=tok.codebook_sizes,
                                                                   streams=("left_hand",), window=8)))


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    "`dms train all` on a HumanML3D fixture folder (12 clips: 9 train, 3 test), 30 steps per part."
    tmp = tmp_path_factory.mktemp("h3d")
    data, _ = write_fixture_dataset("humanml3d", tmp / "HumanML3D", n=12)
    root = tmp / "run"
    assert main(["train", "all", "--data", f"humanml3d:{data}", "--steps", "30", "--out", str(root), "--quiet"]) == 0
    return data, root


def test_train_all_writes_a_body_only_pipeline(trained):
    data, root = trained
    tcfg = json.loads((root / "tokenizer" / "config.json").read_text())
    assert tcfg["skeleton"] == "t2m22" and tcfg["codes"] == "gprvc" and tcfg["keep_root_xz"] is True
    assert tcfg["left_hand"] is None and tcfg["body"]["input_dim"] == 263
    assert json.loads((root / "generator" / "config.json").read_text())["streams"] == ["body"]
    assert not (root / "global").exists()                          # the root velocity is in the tokens
    info = json.loads((root / "pipeline.json").read_text())
    assert info["parts"]["global"]["skipped"] and set(info["parts"]) == {"tokenizer", "global", "generator", "evaluator"}


def test_train_all_normalizes_with_the_release_mean_std(trained):
    "The tokenizer is trained on, and saves, HumanML3D's own Mean.npy/Std.npy (as MoMask, T2M-GPT), not split statistics."
    from dms.representation import Normalizer
    data, root = trained
    norm = Normalizer.load(root / "tokenizer" / "normalizer_body.npz")
    np.testing.assert_array_equal(norm.mean, np.load(data / "Mean.npy").astype(np.float32))
    np.testing.assert_array_equal(norm.std, np.load(data / "Std.npy").astype(np.float32))
    info = json.loads((root / "pipeline.json").read_text())
    assert info["parts"]["tokenizer"]["data"] == f"humanml3d:{data}"


def test_mean_std_are_read_from_the_folder_or_fitted_with_a_warning(tmp_path, caplog):
    from dms.recipes import body_only_normalizer, load_dataset
    data, _ = write_fixture_dataset("humanml3d", tmp_path / "HumanML3D", n=4)
    recs = load_dataset(f"humanml3d:{data}", "train")
    norm, what = body_only_normalizer(recs)
    assert what == f"{data}/Mean.npy, Std.npy"
    np.testing.assert_array_equal(norm.parts["body"].std, np.load(data / "Std.npy").astype(np.float32))
    x = recs[0].features[None]
    np.testing.assert_allclose(norm.normalize(x)["body"], (x - np.load(data / "Mean.npy")) / np.load(data / "Std.npy"), atol=1e-5)
    (data / "Std.npy").unlink()
    with caplog.at_level("WARNING", logger="dms.recipes"):
        assert body_only_normalizer(recs) == (None, "training split")
    assert "has no Mean.npy/Std.npy" in caplog.text and str(data) in caplog.text
    np.save(data / "Std.npy", np.ones(251, np.float32))                     # KIT-ML's width: one clear error
    with pytest.raises(ValueError, match=r"Std\.npy must have shape \(263\)"):
        body_only_normalizer(recs)


def test_generate_from_a_body_only_pipeline(trained, tmp_path, capsys):
    _, root = trained
    out = tmp_path / "x.npy"
    assert main(["generate", "--checkpoint", str(root), "--text", "a person walks forward", "--seconds", "3",
                 "--steps", "4", "--out", str(out), "--quiet"]) == 0
    assert "at 20 fps" in capsys.readouterr().out
    pos = np.load(out)
    assert pos.shape == (60, 22, 3) and np.isfinite(pos).all()
    from dms.pipeline import DMS
    pipe = DMS.from_pretrained(root)
    assert pipe.global_predictor is None and pipe.audio_features is None and pipe.streams == ("body",)
    m = pipe(text="a person jumps", seconds=2.0, steps=4, seed=1, clean_feet=False)
    assert m.positions.shape == (40, 22, 3) and m.fps == 20.0 and m.skeleton == "t2m22"
    assert m.features.shape == (40, 263)                           # HumanML3D features, for the field's t2m evaluator
    np.testing.assert_allclose(recover_from_ric(m.features), m.positions, atol=1e-5)
    c = pipe(text="a person jumps", seconds=2.0, steps=4, seed=1)   # the default cleans the feet: only the legs below the hips
    legs = [4, 5, 7, 8, 10, 11]
    rest = [j for j in range(22) if j not in legs]
    np.testing.assert_array_equal(c.positions[:, rest], m.positions[:, rest]); assert c.conditions["clean_feet"]
    np.testing.assert_array_equal(c.features, m.features)          # features: the decoded ones, before clean feet
    with pytest.raises(ValueError, match="part_text keys must be among this pipeline's streams"):
        pipe(part_text={"left_hand": "waves"}, seconds=1.0, steps=2)
    with pytest.raises(ValueError, match="no audio path"):
        pipe(text="dances", audio=(np.zeros(16000, np.float32), 16000), seconds=1.0, steps=2)


def test_evaluate_a_body_only_pipeline(trained, capsys):
    data, root = trained
    assert main(["evaluate", "--checkpoint", str(root), "--data", f"humanml3d:{data}", "--repeats", "1",
                 "--max-texts", "8", "--steps", "2", "--quiet"]) == 0
    out = capsys.readouterr().out
    assert "FID" in out and "real" in out


def test_evaluate_a_body_only_pipeline_with_the_t2m_evaluator(trained, tmp_path, capsys):
    "`dms evaluate --evaluator t2m:DIR` on a fixture with the evaluator's real key names (small sizes, made-up numbers)."
    from dms.t2m_eval import T2MConfig, write_t2m_fixture
    data, root = trained
    t2m = write_t2m_fixture(tmp_path / "T2M-GPT", T2MConfig(movement_hidden=16, movement_dim=8, motion_hidden=12,
                                                             word_dim=10, text_hidden=12, embed_dim=6))
    out = tmp_path / "eval.json"
    assert main(["evaluate", "--checkpoint", str(root), "--data", f"humanml3d:{data}", "--evaluator", f"t2m:{t2m}",
                 "--repeats", "1", "--max-texts", "8", "--steps", "2", "--out", str(out), "--quiet"]) == 0
    assert "FID" in capsys.readouterr().out
    res = json.loads(out.read_text())
    assert res["notes"]["evaluator"] == f"t2m:{t2m}" and res["notes"]["cases"] == 6      # the 3 test motions + 3 segments
    assert np.isfinite(res["rows"]["dms"]["fid"]["mean"]) and res["rows"]["real"]["fid"]["mean"] == pytest.approx(0, abs=1e-9)
