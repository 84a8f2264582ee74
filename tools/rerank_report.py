#!/usr/bin/env python
"""What reranking by a separately trained retriever buys, on the held-out split of the bundled data.

    python tools/rerank_report.py CHECKPOINT --train-retriever RETRIEVER_DIR      # once: tiny, 1000 steps, seed 1
    python tools/rerank_report.py CHECKPOINT --retriever RETRIEVER_DIR --n 3 [--controls] [--repeats 1]

The retriever (dms.evaluator.train_retriever) trains on about 80 % of the training families, with its own seed;
the evaluator that scores the result is CHECKPOINT/evaluator, trained apart from it."""
from __future__ import annotations
import argparse, sys, time

def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("checkpoint", help="pipeline folder with an evaluator/")
    ap.add_argument("--retriever", help="retriever folder to rerank with")
    ap.add_argument("--train-retriever", metavar="DIR", help="train a retriever into DIR and stop")
    ap.add_argument("--n", type=int, default=3, help="candidates per prompt (default 3)")
    ap.add_argument("--controls", action="store_true", help="also run the control suite (seeds 0 and 1)")
    ap.add_argument("--repeats", type=int, default=1, help="repeats of the evaluate table (0: skip it)")
    ap.add_argument("--data", default="bundled:400", help="dataset whose test split is used")
    a = ap.parse_args(argv)
    import torch
    from pathlib import Path
    from dms.recipes import load_dataset
    from dms.evaluator import load_evaluator, rerank_with, train_retriever, evaluator_config
    torch.set_num_threads(1)
    if a.train_retriever:
        train = load_dataset("bundled:600", "train", 0)
        train_retriever(train, evaluator_config("tiny", max_frames=160, min_frames=60), out_dir=a.train_retriever,
                        steps=1000, seed=1, keep=0.8, lr=1e-3, batch_size=32, progress=True)
        return 0
    if not a.retriever: ap.error("give --retriever DIR (or --train-retriever DIR)")
    from dms.pipeline import DMS
    from dms.controls import run_controls
    from dms.harness import evaluate_pipe
    ck, t0 = Path(a.checkpoint), time.time()
    pipe = DMS.from_pretrained(ck)
    rr = rerank_with(pipe, a.n, a.retriever)
    if a.controls:
        ct = run_controls(rr, seeds=(0, 1), steps=24)
        print(f"## Control suite, best of {a.n}: {ct.fraction:.0%}\n\n{ct.to_markdown()}\n", flush=True)
    if a.repeats:
        evaluator = load_evaluator(ck / "evaluator", text_encoder=pipe.text_encoder)
        test, train = load_dataset(a.data, "test", 0), load_dataset(a.data, "train", 0)
        table = evaluate_pipe(rr, test, evaluator, repeats=a.repeats, steps=24, seed=0, name=f"dms, best of {a.n}",
                              train_clips=train, progress=False)
        print(table.to_markdown(), flush=True)
    print(f"done in {time.time() - t0:.0f} s")
    return 0

if __name__ == "__main__":
    sys.exit(main())
