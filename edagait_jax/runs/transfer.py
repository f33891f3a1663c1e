"""Gait files replayed in a second physics engine (``edagait transfer``): Drake beside MuJoCo.

Each gait file is replayed as it plays (:class:`~edagait_jax.sim.replay.Replay`, native
MuJoCo) and in Drake (:class:`~edagait_jax.sim.drake.DrakeReplay`: the plant built from the
same compiled ``MjModel``, the same servo, targets and fall test) at the contact matched to
MuJoCo's (:func:`~edagait_jax.sim.contact_match.nominal_contact`) and at other settings:

    report = transfer_files(["runs/a/best_gait.json"], steps=100, scales=(1.0, 4.0))
    print(report.text())

:func:`transfer_grid` replays over a grid of contact stiffness, friction and time step;
:func:`transfer_robots` replays on the robustness check's robots in both engines and compares
the shares that walk, each with its 95 % Wilson interval.
"""

from __future__ import annotations

import dataclasses
import itertools
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from edagait_jax.runs.files import RunError
from edagait_jax.runs.gaitfile import load_gait

__all__ = ["GRID_FRICTIONS", "GRID_SCALES", "GRID_SUBSTEPS", "TransferReport",
           "matched_contact_of", "transfer_files", "transfer_grid", "transfer_robots"]

#: The grid of ``--grid``: stiffness as multiples of the matched one, friction (None: the
#: model's; 0.5 the low end of the robots' friction range), Drake steps per MuJoCo step.
GRID_SCALES = (0.25, 1.0, 4.0)
GRID_FRICTIONS = (None, 0.5)
GRID_SUBSTEPS = (1, 2)


def matched_contact_of(cfg, *, scale: float = 1.0, friction: float | None = None,
                       substeps: int = 1):
    """The Drake contact of a gait file's robot: the stiffness and dissipation matched to
    MuJoCo's (:func:`~edagait_jax.sim.contact_match.nominal_contact`), the stiffness times
    ``scale``."""
    from edagait_jax.sim.contact_match import nominal_contact
    from edagait_jax.sim.drake import DrakeContact

    m = nominal_contact(cfg.spec, cfg.gait)
    return DrakeContact(stiffness=scale * m.stiffness, dissipation=m.dissipation,
                        friction=friction, substeps=substeps)


def _replays(cfg, steps: int, contact):
    """``(MuJoCo's replay, Drake's at contact)`` of a gait file's robot with its config's fall
    thresholds (Drake's None without a contact)."""
    from edagait_jax.sim.drake import DrakeReplay
    from edagait_jax.sim.replay import long_replay

    o = cfg.objective
    kw = dict(height_ratio=o.fall_height_ratio, max_pitch=o.fall_pitch)
    return (long_replay(cfg.spec, cfg.gait, steps, **kw),
            None if contact is None else DrakeReplay(cfg.spec, cfg.gait, steps,
                                                     contact=contact, **kw))


def _load(path) -> tuple[np.ndarray, Any]:
    """``(decision [D], config)`` of a gait file; :class:`RunError` naming it if unreadable."""
    decision, cfg, _, _ = load_gait(Path(path))
    return decision, cfg


def _settings(contact, scale: float, model) -> dict[str, Any]:
    """The Drake settings of a row: stiffness (and its multiple of the matched one),
    dissipation, friction, time step."""
    mu = contact.friction if contact.friction is not None else float(
        model.geom_friction[:, 0].max())
    return dict(stiffness_scale=scale, stiffness=contact.stiffness,
                dissipation=contact.dissipation, friction=mu,
                timestep=float(model.opt.timestep) / contact.substeps)


def _row(name: str, res, settings: dict | None = None) -> dict[str, Any]:
    """One engine's replay of one gait (``res``: a :class:`ReplayResult` of ``[1]``)."""
    return dict(engine=name, steps_walked=int(res.steps_walked[0]),
                distance_m=float(res.distance[0]), walks=bool(res.walks[0]), **(settings or {}))


@dataclasses.dataclass(frozen=True)
class TransferReport:
    """What the transfer replays measured.

    Attributes:
      kind: ``"files"`` (:func:`transfer_files`), ``"grid"`` (:func:`transfer_grid`) or
        ``"robots"`` (:func:`transfer_robots`).
      steps: steps of each replay.
      wall_s: seconds the replays took.
      gaits: one dict per file: ``gait``, ``rows`` (one dict per engine and setting:
        ``engine``, ``steps_walked``, ``distance_m``, ``walks``, and for Drake
        ``stiffness_scale``, ``stiffness``, ``dissipation``, ``friction``, ``timestep``; on
        robots ``robots``, ``walked``, ``share``, ``ci95`` instead of the steps and distance)
        and, on robots, ``agree`` (robots on which both engines walk or both fall).
      robots: on robots, how many (0 otherwise).
      seed: on robots, the check seed of their draw (0 otherwise).
    """

    kind: str
    steps: int
    wall_s: float
    gaits: list[dict[str, Any]]
    robots: int = 0
    seed: int = 0

    def to_json(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    def text(self) -> str:
        if self.kind == "robots":
            return self._robots_text()
        lines = [f"{self.steps}-step replays, {self.wall_s:.1f} s:"]
        for g in self.gaits:
            lines.append(f"  {g['gait']}:")
            lines.append(f"    {'engine':<8} {'k x':>5} {'k N/m':>9} {'d s/m':>6} {'mu':>5} "
                         f"{'dt ms':>6} {'steps':>6} {'distance m':>11}")
            for r in g["rows"]:
                if r["engine"] == "mujoco":
                    lines.append(f"    {'mujoco':<8} {'':>5} {'':>9} {'':>6} {'':>5} {'':>6} "
                                 f"{r['steps_walked']:>6} {r['distance_m']:>11.3f}")
                else:
                    lines.append(f"    {'drake':<8} {r['stiffness_scale']:>5g} "
                                 f"{r['stiffness']:>9.3g} {r['dissipation']:>6.2f} "
                                 f"{r['friction']:>5.2f} {1e3 * r['timestep']:>6.2f} "
                                 f"{r['steps_walked']:>6} {r['distance_m']:>11.3f}")
        return "\n".join(lines)

    def _robots_text(self) -> str:
        lines = [f"the robustness check's {self.robots} robots (check seed {self.seed}), "
                 f"{self.steps}-step replays, {self.wall_s:.1f} s:"]
        for g in self.gaits:
            lines.append(f"  {g['gait']}:")
            for r in g["rows"]:
                name = "mujoco" if r["engine"] == "mujoco" else (
                    f"drake (k {r['stiffness']:.3g} N/m, d {r['dissipation']:.2f} s/m)")
                lines.append(f"    {name}: walks on {r['walked']}/{r['robots']} = "
                             f"{r['share']:.1%} (95 % CI {r['ci95'][0]:.1%} to "
                             f"{r['ci95'][1]:.1%})")
            lines.append(f"    the engines agree on {g['agree']}/{self.robots} robots")
        return "\n".join(lines)


def transfer_files(paths: Sequence[str | Path], steps: int = 100,
                   scales: Sequence[float] = (1.0,), *,
                   on_progress: Callable[[int, int], None] | None = None) -> TransferReport:
    """Each gait file replayed ``steps`` steps in MuJoCo and in Drake at the matched contact
    with its stiffness times each of ``scales``. :class:`RunError` for a file that cannot be
    read, before any replay."""
    return transfer_grid(paths, steps, scales=scales, frictions=(None,), substeps=(1,),
                         on_progress=on_progress, kind="files")


def transfer_grid(paths: Sequence[str | Path], steps: int = 100, *,
                  scales: Sequence[float] = GRID_SCALES,
                  frictions: Sequence[float | None] = GRID_FRICTIONS,
                  substeps: Sequence[int] = GRID_SUBSTEPS,
                  on_progress: Callable[[int, int], None] | None = None,
                  kind: str = "grid") -> TransferReport:
    """Each gait file replayed in MuJoCo and in Drake over the grid ``scales`` (the matched
    stiffness times each) x ``frictions`` (None: the model's) x ``substeps`` (Drake's time
    step: the model's divided by each). :class:`RunError` for a file that cannot be read,
    before any replay."""
    loaded = [_load(p) for p in paths]
    cells = list(itertools.product(scales, frictions, substeps))
    t0 = time.perf_counter()
    gaits, total = [], len(paths) * (1 + len(cells))
    for a, (p, (decision, cfg)) in enumerate(zip(paths, loaded, strict=True)):
        if on_progress is not None:
            on_progress(a * (1 + len(cells)), total)
        mj, _ = _replays(cfg, steps, None)
        rows = [_row("mujoco", mj(decision[None]))]
        for b, (scale, mu, sub) in enumerate(cells):
            if on_progress is not None:
                on_progress(a * (1 + len(cells)) + b + 1, total)
            contact = matched_contact_of(cfg, scale=scale, friction=mu, substeps=sub)
            _, dk = _replays(cfg, steps, contact)
            rows.append(_row("drake", dk(decision[None]), _settings(contact, scale, dk.model)))
        gaits.append(dict(gait=str(p), rows=rows))
    if on_progress is not None:
        on_progress(total, total)
    return TransferReport(kind, steps, time.perf_counter() - t0, gaits)


def _shifted(on_progress, offset: int, total: int):
    """``on_progress`` of one replay's count within the whole command's ``total``."""
    if on_progress is None:
        return None
    return lambda done, _of: on_progress(offset + done, total)


def transfer_robots(paths: Sequence[str | Path], num: int, steps: int = 100,
                    seed: int | None = None, *,
                    on_progress: Callable[[int, int], None] | None = None) -> TransferReport:
    """Each gait file replayed on the robustness check's ``num`` robots
    (:func:`~edagait_jax.robots.check_robots`, check seed ``seed``, default the file's
    ``check.seed``) in MuJoCo and in Drake at the matched contact: each robot's
    Drake plant built from its perturbed ``MjModel``, its servo filters and pushes as the
    native replay applies them. The shares that walk all ``steps``, each with its 95 % Wilson
    interval (:func:`edagait_jax.robust.wilson_interval`), and the robots the engines agree on.
    """
    from edagait_jax.robots import check_robots
    from edagait_jax.robust import wilson_interval

    loaded = [_load(p) for p in paths]
    seeds = {int(cfg.check.seed if seed is None else seed) for _, cfg in loaded}
    if len(seeds) != 1:
        raise RunError("the gait files have different check seeds; give one with --seed")
    check_seed = seeds.pop()
    t0 = time.perf_counter()
    gaits = []
    for a, (p, (decision, cfg)) in enumerate(zip(paths, loaded, strict=True)):
        robots = check_robots(cfg.spec, num, check_seed)
        contact = matched_contact_of(cfg)
        mj, dk = _replays(cfg, steps, contact)
        total = len(paths) * 2 * num
        res = [mj(decision[None], robots, on_progress=_shifted(on_progress, 2 * a * num, total)),
               dk(decision[None], robots,
                  on_progress=_shifted(on_progress, (2 * a + 1) * num, total))]
        rows = []
        for name, r in (("mujoco", res[0]), ("drake", res[1])):
            k = int(np.sum(r.walks[0]))
            row = dict(engine=name, robots=num, walked=k, share=k / num,
                       ci95=list(wilson_interval(k, num)),
                       median_steps=float(np.median(r.steps_walked[0])))
            if name == "drake":  # the friction is each robot's own
                row.update(_settings(contact, 1.0, dk.model), friction=None)
            rows.append(row)
        agree = int(np.sum(res[0].walks[0] == res[1].walks[0]))
        gaits.append(dict(gait=str(p), rows=rows, agree=agree))
    return TransferReport("robots", steps, time.perf_counter() - t0, gaits, robots=num,
                          seed=check_seed)
