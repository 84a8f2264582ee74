"tools/edit_report.py: the edit checks and seams of a pipeline, per decoding setting."
import json

def test_edit_report_measures_every_audio_free_check(ckpt, tmp_path, capsys, tool):
    from dms.controls import CONTROLS, PROMPTS
    out = tmp_path / "r.json"
    assert tool("edit_report").main([str(ckpt), "--seeds", "0", "--wording", "suite", "--steps", "2", "--guidance-until", "0.5",
                         "--out", str(out)]) == 0
    res = json.loads(out.read_text())
    assert res == json.loads(capsys.readouterr().out)                              # printed and written alike
    silent = {p.key for p in PROMPTS if p.bpm is None}
    assert res["total"] == sum(set(c.needs) <= silent for c in CONTROLS) == 16      # every check but the two dances
    assert 0 <= res["held"] <= res["total"] and res["seam_accel_median"] > 0 and res["inner_accel_median"] > 0
    assert (res["steps"], res["guidance_until"], res["critic_until"]) == (2, 0.5, 1.0)
