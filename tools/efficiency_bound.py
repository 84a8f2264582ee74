#!/usr/bin/env python
"""How close masked decoding can come to the sampling benchmark's efficiency goal: the products' share of the work and
their rate, in the sample and back to back, against the same reference matmul.

    python tools/efficiency_bound.py [--config base] [--steps 4] [--until 0.5] [--rounds 7] [--kernels fused]

One process, a random `config` generator, 10 s of motion (75 tokens), guidance 6 with the critic, on oneDNN's packed
products (SampleConfig(kernels='onednn'); 'fused' adds dms's compiled attention, for models at least 128 wide, whose
products it packs). Each round times, in turn: the reference (the FF layer's shape over the
guided batch, as `python -m dms.bench sampling` takes it), every product of one sample replayed back to back with
nothing between them, and one real sample whose products are timed where they run. It prints one JSON line of medians:
  ref_gflops       the reference's rate (the mean of a burst before and one after the sample)
  seq_gflops       the sample's products back to back; inplace_gflops the same products inside the sample
  product_share    the products' share of the sample's FLOPs (attention included, as the benchmark counts them)
  product_time     their share of the sample's wall time
  efficiency       the benchmark's ratio, FLOPs / wall time / reference
  bound            the ratio if everything but the products took no time
Run it on an otherwise idle machine; the ratios compare measurements taken seconds apart."""
from __future__ import annotations
import argparse, json, statistics, time
import torch


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--config", default="base", help="generator preset (default base)")
    ap.add_argument("--steps", type=int, default=4, help="decoding steps (default 4)")
    ap.add_argument("--until", type=float, default=0.5, help="guidance_until and critic_until (default 0.5)")
    ap.add_argument("--rounds", type=int, default=7, help="rounds; the medians are printed (default 7)")
    ap.add_argument("--kernels", default="onednn", choices=["onednn", "fused"],
                    help="the sampler's kernels: oneDNN's products alone, or with dms's fused attention (default onednn)")
    a = ap.parse_args(argv)
    from dms.sampling import sample, product_kernels
    from dms.bench import count_flops, matmul_gflops, random_generator
    if not torch.backends.mkldnn.is_available(): raise SystemExit("this torch build has no oneDNN: nothing to measure")
    model, n, text, mask, audio = random_generator(a.config, seconds=10.0, text_len=16, batch=1, seed=0)   # the benchmark's inputs
    cfg = model.cfg
    if a.kernels == "fused" and product_kernels("fused", model) != "onednn":
        raise SystemExit(f"--kernels fused multiplies a {cfg.dim}-wide model's matrices with torch's own products, which this "
                         "tool does not time; use --kernels onednn")
    kw = dict(text=text, text_mask=mask, audio=audio, steps=a.steps, guidance=6.0, use_critic=True, seed=0,
              guidance_until=a.until, critic_until=a.until, kernels=a.kernels)
    ops = torch.ops.mkldnn
    product = ops._linear_pointwise
    calls, spent = [], [0.0]

    class Timed:   # stands in for oneDNN's product while a sample runs: times each call, records one sample's calls
        record = False
        def __call__(self, x, w, b, *rest):
            t = time.perf_counter(); y = product(x, w, b, *rest); spent[0] += time.perf_counter() - t
            if self.record: calls.append((x.clone(), w, b, rest, 2 * x.shape[0] * x.shape[1] * y.shape[1]))
            return y

    timed = Timed()
    with count_flops() as fl: sample(model, n, **{**kw, "kernels": "aten"})   # the benchmark's FLOPs: eager, torch's ops
    ops._linear_pointwise = timed                                              # apply_linear looks it up at each call
    try:
        sample(model, n, **kw); timed.record = True; sample(model, n, **kw); timed.record = False
        pflops = sum(c[-1] for c in calls)
        rows = 2 * n * cfg.num_streams
        def back_to_back():
            for x, w, b, rest, _ in calls: product(x, w, b, *rest)
        out = []
        for _ in range(a.rounds):
            ref = matmul_gflops(rows, cfg.dim, cfg.ff_mult * cfg.dim, repeats=30, kernels="onednn")
            back_to_back(); t = time.perf_counter(); back_to_back(); seq = time.perf_counter() - t
            spent[0] = 0.0; t = time.perf_counter(); sample(model, n, **kw); wall = time.perf_counter() - t; prod = spent[0]
            ref = (ref + matmul_gflops(rows, cfg.dim, cfg.ff_mult * cfg.dim, repeats=30, kernels="onednn")) / 2
            out.append(dict(ref_gflops=ref, seq_gflops=pflops / seq / 1e9, inplace_gflops=pflops / prod / 1e9,
                            wall_ms=wall * 1e3, product_ms=prod * 1e3, product_time=prod / wall,
                            efficiency=fl["flops"] / wall / 1e9 / ref, bound=fl["flops"] / prod / 1e9 / ref))
    finally:
        ops._linear_pointwise = product
    med = {k: round(statistics.median(r[k] for r in out), 3) for k in out[0]}
    print(json.dumps(dict(config=a.config, steps=a.steps, until=a.until, kernels=a.kernels, gflop=round(fl["flops"] / 1e9, 2),
                          product_share=round(pflops / fl["flops"], 3), rounds=a.rounds, threads=torch.get_num_threads(), **med)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
