#!/usr/bin/env python
"""The held-out report of a trained pipeline folder: every number on the bundled test split (whole procedural
families and three real clips with their mirrors, never seen by any part in training).

    python tools/heldout_report.py CHECKPOINT [--evaluator DIR] [--data bundled:400] [--repeats 3] [--seeds 0 1] [--out FILE.md]

Prints (and writes to --out) its sections: the tokenizer's reconstruction (MPJPE, root-aligned body and
wrist-relative hands), the global predictor on the tokenizer's reconstructions (root xz error after 4 s), where foot
skating comes from (the data, the tokenizer on the true root, with the global predictor's root), the control
suite of paraphrased prompts (dms.controls), and the `dms evaluate` table (dms.recipes.evaluate_pipeline: the
T2M-GPT/MoMask protocol with the evaluator trained on the train split only)."""
from __future__ import annotations
import argparse, sys, time
from pathlib import Path

def skating_section(test, feats, tok, gm) -> str:
    """Where foot skating comes from, on the real test clips: the data, the tokenizer's reconstruction put on the data's
    own root path (all four root features), and the reconstruction with the global predictor's root (as in generation),
    also after clean feet (what DMS returns)."""
    import numpy as np, torch
    from dms.core import module_device
    from dms.representation import features_to_positions
    from dms.metrics import foot_skating_ratio
    from dms.clean_feet import clean_feet
    rows = {"data": [], "tokenizer, true root": [], "tokenizer + global predictor": [], "tokenizer + global predictor, clean feet": []}
    root = tok.layout.root
    for c, f in zip(test, feats):
        with torch.no_grad():
            rec = tok.decode(tok.encode(torch.as_tensor(f)[None].to(module_device(tok))))[0, :len(f)].cpu().numpy()
        true_root = rec.copy(); true_root[:, root] = f[:, root]
        rows["data"].append(foot_skating_ratio(c.positions, c.fps))
        rows["tokenizer, true root"].append(foot_skating_ratio(features_to_positions(true_root), c.fps))
        gen = features_to_positions(gm.fill_root(rec))
        rows["tokenizer + global predictor"].append(foot_skating_ratio(gen, c.fps))
        rows["tokenizer + global predictor, clean feet"].append(foot_skating_ratio(clean_feet(gen, fps=c.fps), c.fps))
    return ("## Foot skating of the test clips (fraction of frame steps with a toe under 5 cm sliding over 0.5 m/s)\n\n"
            "| motion | skating |\n|---|---|\n" + "".join(f"| {k} | {np.mean(v):.3f} |\n" for k, v in rows.items()))

def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("checkpoint", help="pipeline folder (tokenizer/, global/, generator/, evaluator/)")
    ap.add_argument("--evaluator", default=None, help="evaluator folder (default: CHECKPOINT/evaluator)")
    ap.add_argument("--data", default="bundled:400", help="dataset whose test split is used (default bundled:400)")
    ap.add_argument("--repeats", type=int, default=3, help="repeats of the evaluate table (the field uses 20)")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1], help="seeds of the control suite")
    ap.add_argument("--steps", type=int, default=None, help="decoding steps (default: the pipeline's own, its pipeline.json 'decoding')")
    ap.add_argument("--clean-feet", action=argparse.BooleanOptionalAction, default=True,
                    help="evaluate motion as generate writes it, feet cleaned (default); --no-clean-feet: the raw decoded motion")
    ap.add_argument("--no-critic", action="store_true", help="re-mask by confidence instead of the token critic")
    ap.add_argument("--guidance-until", type=float, default=None,
                    help="guide only the first fraction of the decoding steps (SampleConfig.guidance_until; default: the pipeline's)")
    ap.add_argument("--critic-until", type=float, default=None,
                    help="re-mask by the critic only in the first fraction of the steps, by confidence after (default: the pipeline's)")
    ap.add_argument("--audio-share", type=float, default=None,
                    help="with text and audio, guide by each alone (SampleConfig.audio_share, compositional guidance; default: the pipeline's)")
    ap.add_argument("--rerank", type=int, default=1, help="best of N candidates by the retriever (dms.evaluator.Reranked; default 1: off)")
    ap.add_argument("--retriever", default=None, help="retriever folder for --rerank (default: CHECKPOINT/retriever)")
    ap.add_argument("--out", default=None, help="also write the report (Markdown)")
    ap.add_argument("--sections", nargs="+", default=["tokenizer", "global", "skating", "controls", "blind", "evaluate"],
                    choices=["tokenizer", "global", "skating", "controls", "blind", "validation", "music", "blind_music", "evaluate"],
                    help="which sections to make (default all but validation; 'blind' is the suite's second wording, "
                         "dms.controls.BLIND_PROMPTS, 'validation' the wording decoding settings are picked on, tools/guidance_sweep.py; "
                         "'music' and 'blind_music' the two wordings with a 120 BPM track under every prompt, dms.controls.with_music)")
    a = ap.parse_args(argv)
    import torch
    from dms.recipes import load_dataset, evaluate_pipeline
    from dms.representation import motion_features
    from dms.tokenizer_training import load_tokenizer, reconstruction_metrics
    from dms.global_motion import load_global, trajectory_metrics
    from dms.pipeline import DMS, pipeline_decoding
    from dms.controls import run_controls, with_music, PROMPTS, BLIND_PROMPTS
    from dms.sampling import sample_config
    torch.set_num_threads(1)
    decoding = sample_config(pipeline_decoding(a.checkpoint), steps=a.steps, guidance_until=a.guidance_until,
                             critic_until=a.critic_until, audio_share=a.audio_share)   # the pipeline's own, with the flags given
    a.steps = decoding.steps
    schedule = "".join(f", {name.replace('_', ' ')} {getattr(decoding, name):g}" for name in ("guidance_until", "critic_until")
                       if getattr(decoding, name) < 1) + (f", audio share {decoding.audio_share:g}" if decoding.audio_share is not None else "")
    ck, t0, out = Path(a.checkpoint), time.time(), []
    test = load_dataset(a.data, "test")
    feats = [motion_features(c.positions, "gpvc") for c in test]
    out.append(f"# Held-out report: `{ck}`\n\nTest split of `{a.data}`: {len(test)} clips, "
               f"{len({c.family for c in test})} families (`python tools/heldout_report.py {' '.join(sys.argv[1:])}`).\n")
    tok = load_tokenizer(ck / "tokenizer")
    if "tokenizer" in a.sections:
        rm = reconstruction_metrics(tok, feats)
        out.append("## Tokenizer reconstruction (4 s windows)\n\n| body MPJPE, root-aligned (mm) | hands, wrist-relative (mm) | "
               "hands, root-aligned (mm) | body code usage | body perplexity |\n|---|---|---|---|---|\n"
               f"| {rm['mpjpe_body_mm']:.1f} | {rm['mpjpe_hands_wrist_mm']:.1f} | {rm['mpjpe_hands_mm']:.1f} | "
               f"{rm['body_usage']:.2f} | {rm['body_perplexity']:.0f} |\n")
    if "global" in a.sections:
        gm = load_global(ck / "global")
        tr_rec, tr_true = trajectory_metrics(gm, feats, tokenizer=tok), trajectory_metrics(gm, feats)
        out.append("## Global predictor, root xz error after 4 s (m)\n\n| input | median | mean | windows |\n|---|---|---|---|\n"
               f"| tokenizer reconstructions | {tr_rec['root_err_end_median_m']:.3f} | {tr_rec['root_err_end_m']:.3f} | {tr_rec['windows']} |\n"
               f"| true local motion | {tr_true['root_err_end_median_m']:.3f} | {tr_true['root_err_end_m']:.3f} | {tr_true['windows']} |\n")
    if "skating" in a.sections:
        out.append(skating_section(test, feats, tok, load_global(ck / "global")))
    print("\n".join(out), flush=True)
    suites = [(k, t) for k, t in (("controls", ""), ("blind", ", blind wording"), ("validation", ", validation wording"),
                                  ("music", ", with music (120 BPM under every prompt)"),
                                  ("blind_music", ", blind wording with music (120 BPM under every prompt)")) if k in a.sections]
    if suites:
        from dms.evaluator import rerank_with
        pipe = rerank_with(DMS.from_pretrained(ck), a.rerank, a.retriever or ck / "retriever")    # loaded once for all suites
    for key, title in suites:
        if key == "validation":
            from guidance_sweep import val_prompts                       # tools/guidance_sweep.py, beside this file
            prompts = val_prompts()
        else: prompts = BLIND_PROMPTS if key.startswith("blind") else PROMPTS
        if key.endswith("music"): prompts = with_music(prompts)
        ct = run_controls(pipe, seeds=tuple(a.seeds), steps=a.steps, prompts=prompts, use_critic=not a.no_critic, cfg=decoding)
        out.append(f"## Control suite{title}{schedule}: {ct.fraction:.0%} of checks hold ({sum(r['holds'] for r in ct.rows)} of "
                   f"{len(ct.rows)})\n\n" + ct.to_markdown() + "\n")
        print(out[-1], flush=True)
    if "evaluate" in a.sections:
        table = evaluate_pipeline(ck, data=a.data, repeats=a.repeats, steps=a.steps, evaluator_dir=a.evaluator, progress=False,
                                  clean_feet=a.clean_feet, use_critic=not a.no_critic, rerank=a.rerank, retriever_dir=a.retriever,
                                  cfg=decoding)
        out.append(f"## `dms evaluate` ({a.repeats} repeats, {a.steps} steps{schedule}{', no critic' if a.no_critic else ''}{f', best of {a.rerank}' if a.rerank > 1 else ''}{', clean feet' if a.clean_feet else ', raw feet (no clean feet)'})\n\n{table}\n")
        print(out[-1], flush=True)
    out.append(f"Report made in {time.time() - t0:.0f} s.\n")
    if a.out: Path(a.out).write_text("\n".join(out))
    return 0

if __name__ == "__main__":
    sys.exit(main())
