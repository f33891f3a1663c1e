"""The markdown table of ``impl_table.jsonl`` (experiments/gpu/impl_table.py's records of one call).

    python experiments/gpu/impl_summary.py OUT/impl_table.jsonl [--out OUT/impl_table.md]

One row per setting (tag) and P: evaluations/s and physics steps/s of the full evaluation, the
ratio to native MuJoCo's rate at the same P in the same call (the host's threads), and the
setting's agreement with native MuJoCo on 400 gaits (feasibility agreement, Spearman of the
fitness, mean / worst Q-best overlap, the same best gait, two evaluations bit-identical); then
the robust rows (P / K gaits on K robots, batched model fields) the same way.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def load(path: Path) -> list[dict]:
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def table(recs: list[dict]) -> str:
    agree = {r["tag"]: r for r in recs if r.get("part") == "agreement"}
    native = {(r["part"], r.get("population", r.get("rollouts"))): r for r in recs
              if r.get("backend") == "mujoco"}
    lines = []
    for part, size_key, title in (("plain", "population", "P"),
                                  ("robust", "rollouts", "P x K rollouts")):
        rows = [r for r in recs if r.get("part") == part and r.get("backend") == "mjx"]
        if not rows:
            continue
        lines += [f"| setting | {title} | evals/s | M physics steps/s | x native | compile + "
                  "first call (s) | feasibility agreement | Spearman | overlap mean / worst | "
                  "same best | repeat bit-identical |",
                  "|---|---:|---:|---:|---:|---:|---:|---:|---|---|---|"]
        for r in rows:
            n = r[size_key]
            nat = native.get((part, n))
            a = agree.get(r["tag"], {})
            ratio = f"{nat['seconds'] / r['seconds']:.2f}" if nat else ""
            ag = (f"{a['feasibility_agreement']:.3f} | {a['spearman_fitness']:.3f} | "
                  f"{a['overlap_mean']:.3f} / {a['overlap_worst']:.2f} | "
                  f"{'yes' if a['same_best'] else 'no'} | "
                  f"{'yes' if a['bit_identical'] else 'no'}") if a else " | | | |"
            lines.append(f"| {r['tag']} ({r['precision']}) | {n:,} | {r['evals_per_s']:,.0f} | "
                         f"{r['steps_per_s'] / 1e6:.2f} | {ratio} | {r['first_s']:.1f} | {ag} |")
        nrows = sorted((k[1], v) for k, v in native.items() if k[0] == part)
        for n, v in nrows:
            lines.append(f"| native MuJoCo ({v['threads']} threads) | {n:,} | "
                         f"{v['evals_per_s']:,.0f} | {v['steps_per_s'] / 1e6:.2f} | 1.00 | | "
                         "reference | | | | |")
        lines.append("")
    skipped = [r for r in recs if "skipped" in r]
    if skipped:
        lines.append("Skipped (the call's time ran out): " + ", ".join(
            f"{r['tag']} {r['part']} {r.get('population', r.get('rollouts'))}" for r in skipped))
    dev = {r.get("device") for r in recs} - {None}
    lines.append(f"Device: {', '.join(sorted(dev))}.")
    return "\n".join(lines) + "\n"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("jsonl", type=Path)
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args(argv)
    text = table(load(args.jsonl))
    print(text, end="")
    if args.out:
        args.out.write_text(text)


if __name__ == "__main__":
    main()
