"""The robustness of saved gaits (``edagait robustness``): each gait file replayed on the same
freshly perturbed robots (:func:`edagait_jax.robust.robustness`), summarized per file.

    report = robustness_of_files(["runs/a/best_gait.json"], Perturbations(), num=200, seed=12345)
    print(report.text())
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from edagait_jax.runs.files import RunError
from edagait_jax.runs.gaitfile import load_gait


@dataclasses.dataclass(frozen=True)
class RobustnessReport:
    """What :func:`robustness_of_files` measured.

    Attributes:
      num, seed, steps: robots drawn, the seed of their draws, steps of each replay.
      as_check: the robots are those of a run's robustness check (``optimize --check num``
        with check seed ``seed``), not the command's own draw.
      ranges: the perturbation ranges (:meth:`Perturbations.as_dict`).
      wall_s: seconds the replays took.
      gaits: one dict per file: ``gait``, ``success_rate``, ``ci95`` (95 % Wilson interval),
        ``median_steps``, ``q10_steps``, ``median_distance_m``.
      steps_walked: ``[G, num]`` steps each gait walked on each robot.
    """

    num: int
    seed: int
    steps: int
    ranges: dict[str, Any]
    wall_s: float
    gaits: list[dict[str, Any]]
    steps_walked: np.ndarray
    as_check: bool = False

    def to_json(self) -> dict[str, Any]:
        return dict(num=self.num, seed=self.seed, as_check=self.as_check, steps=self.steps,
                    ranges=self.ranges, wall_s=self.wall_s, gaits=self.gaits)

    def text(self) -> str:
        draw = f"the check's draw, check seed {self.seed}" if self.as_check else f"seed {self.seed}"
        lines = [f"{self.num} perturbed robots ({draw}), {self.steps}-step replays, "
                 f"{self.wall_s:.1f} s:"]
        for r in self.gaits:
            lines.append(f"  {r['gait']}: walks {r['success_rate']:.1%} (95 % CI "
                         f"{r['ci95'][0]:.1%} to {r['ci95'][1]:.1%}); steps walked median "
                         f"{r['median_steps']:.0f}, 10th percentile {r['q10_steps']:.0f}")
        return "\n".join(lines)


def load_gaits_of_one_robot(paths: Sequence[str | Path]):
    """``(decisions [G, D], config)`` of gait files that share one robot and gait timing;
    :class:`RunError` (naming the file) otherwise, or for a file that cannot be read."""
    loaded = [load_gait(Path(p)) for p in paths]
    cfg0 = loaded[0][1]
    for p, (_, cfg, _, _) in zip(paths, loaded, strict=True):
        if (cfg.spec, cfg.gait) != (cfg0.spec, cfg0.gait):
            raise RunError(f"{p}: another robot or gait timing than {paths[0]}; run "
                           "robustness on gaits of one robot at a time")
    return np.stack([d for d, _, _, _ in loaded]), cfg0


def robustness_of_files(paths: Sequence[str | Path], ranges, num: int, seed: int,
                        steps: int = 100, *, as_check: bool = False,
                        on_progress: Callable[[int, int], None] | None = None
                        ) -> RobustnessReport:
    """Replays every gait file on the same ``num`` robots drawn from ``ranges``
    (:class:`~edagait_jax.robots.Perturbations`) with ``seed``, ``steps`` steps each, with the
    fall thresholds of the first file's config; ``on_progress(done, total)`` as
    :func:`edagait_jax.robust.robustness` calls it.

    With ``as_check`` the robots are those of a run's robustness check
    (:func:`edagait_jax.robots.check_robots`: the default ranges, which ``ranges`` must be),
    so that a gait gets, walk for walk, what ``optimize --check num``
    with check seed ``seed`` and ``steps`` check steps reported; without it the command's own
    draw (``SeedSequence(seed)``), another set of robots."""
    from edagait_jax import robust
    from edagait_jax.robots import Perturbations, check_robots

    if as_check and ranges != Perturbations():
        raise ValueError("the check's robots are drawn from the default ranges: as_check takes "
                         "no other ranges")
    decisions, cfg = load_gaits_of_one_robot(paths)
    o = cfg.objective
    t0 = time.perf_counter()
    out = robust.robustness(cfg.spec, cfg.gait, decisions, ranges, num, seed, num_steps=steps,
                            robots=check_robots(cfg.spec, num, seed) if as_check else None,
                            height_ratio=o.fall_height_ratio, max_pitch=o.fall_pitch,
                            on_progress=on_progress)
    wall = time.perf_counter() - t0
    rows = []
    for i, p in enumerate(paths):
        walked = out["steps_walked"][i]
        lo, hi = out["interval"][i]
        rows.append(dict(gait=str(p), success_rate=float(out["success_rate"][i]),
                         ci95=[float(lo), float(hi)], median_steps=float(np.median(walked)),
                         q10_steps=float(np.quantile(walked, 0.1)),
                         median_distance_m=float(np.median(out["distance"][i]))))
    return RobustnessReport(num=num, seed=seed, steps=steps, ranges=ranges.as_dict(),
                            wall_s=wall, gaits=rows,
                            steps_walked=np.asarray(out["steps_walked"]), as_check=as_check)
