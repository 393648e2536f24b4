"""Paper Table 1 at paper shape, counted (not timed): the full profile's rollout and training on fake tensors.

    python benchmarks/paper_scale.py            # about 15 minutes on 2 CPU cores; no GPU, no weights
    python benchmarks/paper_scale.py --ks 17 81 # fewer key-frame counts

For K in {81, 33, 17, 9} (frame-to-frame, KeyWorld-40/20/10): FLOPs per episode of each rollout component
(T5, key-frame generation = sampling steps x one denoising step + the VAE, gaps, FILM) and each component's peak
GPU memory (every resident model's weights + the component's activations, bf16, FILM in the chunk that fits the
budget beside them); the speed-up over frame-to-frame at equal hardware efficiency, beside the paper's measured
Table 1; and one generator training step per GPU for full fine-tuning, LoRA r64 and ZeRO-2 on 8 and 4 GPUs.
Writes ``benchmarks/results/paper_scale.md`` and ``.csv``.
How everything is counted: :mod:`kw.counting`, :mod:`kw.tools.paper_shape_costs`.
"""

from __future__ import annotations

import argparse
import csv
import time
from pathlib import Path

from kw.tools.paper_shape_costs import GB, PAPER_KS, PaperShape, generator_training, rollout_costs

RESULTS = Path(__file__).resolve().parent / "results"
# Paper Table 1 (KeyWorld-20, seconds, mean of the four suites) and the speed-ups the paper states (section 4.2)
PAPER_TABLE1 = {"generate": 159.54, "gap": 0.27, "interpolate": 11.80, "total": 171.60, "frame_to_frame": 991.10}
PAPER_SPEEDUP = {9: 8.56, 17: 5.68, 33: 3.12}
NAMES = {81: "frame-to-frame", 33: "KeyWorld-40", 17: "KeyWorld-20", 9: "KeyWorld-10"}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ks", type=int, nargs="+", default=list(PAPER_KS))
    parser.add_argument("--budget-gb", type=float, default=40.0, help="GPU memory FILM's chunk must fit (A800)")
    parser.add_argument("--text-on-gpu", action="store_true", help="count T5 on the GPU (the full profile: CPU)")
    args = parser.parse_args()
    shape = PaperShape()
    start = time.perf_counter()
    costs = {
        c.k: c
        for c in rollout_costs(
            sorted(set(args.ks) | {81}), shape, args.budget_gb, text_on_cpu=False if args.text_on_gpu else None
        )
    }
    print(f"rollout counted in {time.perf_counter() - start:.0f} s", flush=True)
    f2f = costs[81]
    rows = []
    for k in sorted(costs, reverse=True):
        c = costs[k]
        rows.append(
            {
                "K": k,
                "variant": NAMES.get(k, f"K={k}"),
                **{f"{name} TFLOP": round(c.flops[name] / 1e12, 1) for name in c.flops},
                "speed-up": round(c.speedup_over(f2f), 2),
                "gaps+interp share": round(c.fill_share, 4),
                "paper speed-up": PAPER_SPEEDUP.get(k, ""),
                "FILM chunk": c.film_chunk,
                **{f"peak {name} GB": round(b / GB, 1) for name, b in c.peaks.items()},
            }
        )
    training = [
        generator_training(17, 0, 1, shape),
        generator_training(17, 64, 1, shape),
        generator_training(17, 0, 8, shape),
        generator_training(17, 0, 4, shape),
    ]
    print(f"all counted in {time.perf_counter() - start:.0f} s", flush=True)
    RESULTS.mkdir(exist_ok=True)
    with open(RESULTS / "paper_scale.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    lines = [
        "# Table 1 at paper shape, counted (not timed)",
        "",
        "Counted on fake tensors by `python benchmarks/paper_scale.py` (kw.counting): CogVideoX1.5-5B-I2V, "
        f"T5-XXL, ResNet-50 and FILM at {shape.height}x{shape.width}, {shape.frames} frames, "
        f"{shape.steps} sampling steps, guidance {shape.guidance} (batch 2 a step), bf16. FLOPs assume equal "
        "hardware efficiency for every component; peaks are lower bounds (no CUDA context, workspace or "
        f"fragmentation); FILM's chunk is the largest that fits {args.budget_gb:g} GB beside the other "
        "models.",
        "",
        "| variant | K | generate TFLOP | gap TFLOP | interpolate TFLOP | total TFLOP | speed-up (counted) | "
        "speed-up (paper, timed) | gaps + interp. share |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['variant']} | {r['K']} | {r['generate TFLOP']:,} | {r['gap TFLOP']:,} | "
            f"{r['interpolate TFLOP']:,} | {r['total TFLOP']:,} | {r['speed-up']}x | "
            f"{str(r['paper speed-up']) + 'x' if r['paper speed-up'] else '-'} | "
            f"{100 * r['gaps+interp share']:.1f}% |"
        )
    paper_share = (PAPER_TABLE1["gap"] + PAPER_TABLE1["interpolate"]) / PAPER_TABLE1["total"]
    lines += [
        "",
        f"The paper's measured KeyWorld-20 (Table 1, mean of four suites): {PAPER_TABLE1['total']} s against "
        f"{PAPER_TABLE1['frame_to_frame']} s frame-to-frame, gaps + interpolation {100 * paper_share:.1f}% of "
        "it.",
        "",
        "## Peak GPU memory per rollout component (GB, bf16)",
        "",
        "The rollout keeps every model on the GPU throughout (T5 "
        f"{'in host memory: `rollout.text_encoder_on_cpu`' if f2f.text_on_cpu else 'too'}), so each component "
        "runs beside all of their weights: each cell is those resident weights + the component's activations.",
        "",
        "| variant | resident weights | T5 | denoising step | VAE encode | VAE decode (tiled) | gaps | FILM (chunk) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r, c in zip(rows, (costs[r["K"]] for r in rows)):
        text = "CPU" if c.text_on_cpu else r["peak text GB"]
        lines.append(
            f"| {r['variant']} | {c.resident / GB:.1f} | {text} | {r['peak denoise step GB']} | "
            f"{r['peak vae encode GB']} | {r['peak vae decode GB']} | {r['peak gap GB']} | "
            f"{r['peak interpolate GB'] if c.film_chunk else '-'} ({c.film_chunk}) |"
        )
    lines += [
        "",
        "## One generator training step per GPU (K = 17 key frames, batch 1 per GPU, gradient checkpointing)",
        "",
        "| set-up | parameters | trainable | weights + grads + optimizer GB | activations GB | peak GB |",
        "|---|---|---|---|---|---|",
    ]
    for t in training:
        lines.append(
            f"| {t.setup} | {t.parameters / 1e9:.2f} B | {t.trainable / 1e6:,.1f} M | {t.state / GB:.1f} | "
            f"{t.activations / GB:.1f} | {t.peak / GB:.1f} |"
        )
    (RESULTS / "paper_scale.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
