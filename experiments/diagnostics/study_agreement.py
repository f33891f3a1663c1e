"""Do two runs of the gait study (experiments/studies/baselines_gait.py) say the same? E.g.
MJX on a GPU against native MuJoCo on the CPU:

    python experiments/diagnostics/study_agreement.py runs/bg_native runs/bg_gpu \
        [--out agreement.md]

Per method in both: the median [IQR] of the final best cost of each study's seeds, the two-sided
Mann-Whitney U p-value between the two sets of final costs (a small p: the backends disagree on
what the method reaches), each study's rank of the method by median, and the wall times. Reads
``<study>/curves/<method>.npz``; the method labels are baselines_gait.py's.
"""

from __future__ import annotations

import argparse
import importlib.util
import sys
from pathlib import Path

import numpy as np
from scipy.stats import spearmanr

from edagait_jax.stats import mann_whitney, markdown_table, median_iqr_text

MAKES = ("the agreement table that docs/gpu.md describes (its 'Studies: many runs in one "
         "program'): a GPU study of experiments/studies/baselines_gait.py against the native "
         "one of "
         "docs/data/baselines_gait_4k/ (one H200's: "
         "docs/data/h200_baselines_gait_4k_mjx/agreement_with_native.md)")


def _methods() -> dict:
    """baselines_gait.py's METHODS (slug -> label, ...; in its order), read from the script
    beside this one."""
    path = Path(__file__).resolve().parents[1] / "studies" / "baselines_gait.py"
    spec = importlib.util.spec_from_file_location("_baselines_gait", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.METHODS


METHODS = _methods()


def load(study: Path) -> dict[str, dict]:
    """``{slug: npz contents}`` of the methods a study finished, in baselines_gait.py's order."""
    if not (study / "curves").is_dir():
        raise SystemExit(f"{study}: no curves/ folder (not an "
                         "experiments/studies/baselines_gait.py out)")
    return {slug: dict(np.load(study / "curves" / f"{slug}.npz")) for slug in METHODS
            if (study / "curves" / f"{slug}.npz").exists()}


def table(a: dict, b: dict, names=("A", "B")) -> tuple[list[str], dict]:
    common = [s for s in a if s in b]
    if not common:
        raise SystemExit("the two studies share no method")
    med = {k: {s: float(np.median(d[s]["history"][-1])) for s in common}
           for k, d in zip(names, (a, b), strict=True)}
    rank = {k: {s: i + 1 for i, s in enumerate(sorted(common, key=med[k].get))} for k in names}
    cells = []
    for s in common:
        fa, fb = a[s]["history"][-1], b[s]["history"][-1]
        wa, wb = (float(d[s]["wall_s"]) for d in (a, b))
        tag = [" (all methods)" if bool(d[s].get("batched", False)) else "" for d in (a, b)]
        cells.append([METHODS[s][0], median_iqr_text(fa), median_iqr_text(fb),
                      f"{mann_whitney(fa, fb).pvalue:.2g}",
                      f"{rank[names[0]][s]} / {rank[names[1]][s]}",
                      f"{wa:.0f}{tag[0]} / {wb:.0f}{tag[1]}"])
    lines = markdown_table(
        ["method", f"{names[0]}: median final best [IQR]", f"{names[1]}: median [IQR]",
         "Mann-Whitney p", f"rank {names[0]} / {names[1]}",
         f"wall {names[0]} / {names[1]} (s)"], cells, "lllrll")
    rho = spearmanr([med[names[0]][s] for s in common], [med[names[1]][s] for s in common])[0]
    return lines, {"methods": len(common), "rank_spearman": float(rho)}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0], epilog=f"Makes {MAKES}.")
    ap.add_argument("a", type=Path)
    ap.add_argument("b", type=Path)
    ap.add_argument("--names", default=None, help="two comma-separated column names")
    ap.add_argument("--out", type=Path, default=None, help="also write the table here")
    args = ap.parse_args(argv)
    names = tuple(args.names.split(",")) if args.names else (args.a.name, args.b.name)
    if len(names) != 2:
        ap.error("--names: two names")
    lines, summary = table(load(args.a), load(args.b), names)
    lines += ["", f"{summary['methods']} methods; Spearman of the two studies' method medians "
              f"{summary['rank_spearman']:.3f}."]
    text = "\n".join(lines) + "\n"
    print(text, end="")
    if args.out:
        args.out.write_text(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
