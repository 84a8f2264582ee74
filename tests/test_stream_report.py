"tools/stream_report.py: the control checks and joins of streamed motion, per decoding setting."
import json

def test_stream_report_measures_every_check_on_streamed_motion(ckpt, tmp_path, capsys, tool):
    from dms.controls import CONTROLS
    out = tmp_path / "r.json"
    assert tool("stream_report").main([str(ckpt), "--seeds", "0", "--wording", "suite", "--steps", "2", "--guidance-until", "0.5",
                         "--seconds", "3", "--out", str(out)]) == 0
    res = json.loads(out.read_text())
    assert res == json.loads(capsys.readouterr().out)                              # printed and written alike
    assert res["total"] == len(CONTROLS) == 18 and (res["dance_total"], res["seconds"]) == (2, 3.0)
    assert 0 <= res["held"] <= res["total"] and 0 <= res["dance_held"] <= 2
    assert res["join_speed_median"] > 0 and res["inside_max_speed_median"] > 0     # 3 s in 1 s chunks: pieces join
    assert (res["steps"], res["guidance_until"], res["critic_until"]) == (2, 0.5, 1.0)
