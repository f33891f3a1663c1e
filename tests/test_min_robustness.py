"""``--min-robustness R``: the chance-constrained confirmation (edagait_jax.confirm).

Laws checked:
* the certificate's bound is the one-sided Clopper-Pearson bound: with every robot walked it
  is ``(1 - level) ** (1 / n)`` (149 robots certify 98 % at 95 %, 148 do not), and it equals
  scipy's exact binomial test's confidence interval;
* the test is sequential: a gait that walks on every robot is certified after exactly the
  fewest robots that can certify R; one fall moves that to the count on which one fall still
  certifies; a second fall rejects it at the end of the batch of 16 robots that holds it;
* the certificate keeps its level over both looks: the exact probability of certifying a gait
  whose share is R (or a little below) is at most 1 - level for R from 0.5 to 0.99 (the two
  looks each at the level, as before, exceed it: 7 % at 95 %), and that probability is the
  class's: summed over every outcome of the robots (R = 0.5, all 2^9 of them) and against a
  Monte Carlo of the class on Bernoulli robots;
* each gait meets robots of its own (another gait, other robots; the same gait, the same);
* a run with --min-robustness hands over the certificate of its gait (best_gait.json,
  config.json, the last line) and resumes bit for bit after Ctrl-C (SIGINT to a real
  process); bad values are one line and exit 2;
* a sweep under ``confirm.min_robustness`` hands over each run's gait as ``optimize`` does
  (one hand-over, runs/handover.py): every run's best_gait.json and config.json hold the
  certificate of its gait, the one ``optimize`` with that run's seed hands over;
* in the study of docs/results.md section 10 (docs/data/robust_front/front.csv), every gait
  certified at R walks on at least a share R minus its 95 % interval's width of the 1,000
  held-out robots (the promise the certificate makes, checked on robots it never met).
"""

import csv
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from interrupt import sigint_when
from scipy.stats import binomtest

from edagait_jax.biped.gait import GaitConfig
from edagait_jax.biped.spec import BipedSpec
from edagait_jax.cli import main
from edagait_jax.confirm import (
    CertifiedReplay,
    certificate_design,
    certify_probability,
    lower_bound,
    robots_needed,
)
from edagait_jax.sim.replay import ReplayResult


def test_the_bound_is_clopper_pearson():
    for n in (1, 14, 149, 300):
        assert lower_bound(n, n) == pytest.approx(0.05 ** (1 / n), rel=1e-12)
    for k, n in ((3, 10), (97, 100), (235, 236)):
        want = binomtest(k, n).proportion_ci(0.90, method="exact").low  # two-sided 90 %
        assert lower_bound(k, n, 0.95) == pytest.approx(want, rel=1e-9)
    assert lower_bound(0, 10) == 0.0
    assert robots_needed(0.98) == 149 and lower_bound(148, 148) < 0.98 <= lower_bound(149, 149)
    assert robots_needed(0.98, failures=1) == 236


class _Scripted:
    """A stand-in replay: robot i of a call walks unless i (counted over all calls) is in
    ``falls``; it records how many robots it replayed."""

    num_steps = 100

    def __init__(self, falls=()):
        self.falls, self.seen = set(falls), 0

    def __call__(self, x, robots=None):
        n = 1 if robots is None else robots.num
        idx = np.arange(self.seen, self.seen + n) if robots is not None else np.array([0])
        if robots is not None:
            self.seen += n
        walks = np.array([i not in self.falls for i in idx])[None]
        steps = np.where(walks, 100, 37)
        if robots is None:
            return ReplayResult(steps[0], np.zeros(1), walks[0])
        return ReplayResult(steps, np.zeros_like(steps, float), walks)


@pytest.mark.parametrize("falls, tried, certified", [
    ((), 170, True),  # every robot walks: certified at the fewest that can (170)
    ((5,), 262, True),  # one fall: certified where one fall still certifies
    ((5, 40), 48, False),  # a second fall makes 98 % impossible: rejected after its batch
])
def test_the_certification_is_sequential(falls, tried, certified):
    replay = _Scripted(falls)
    cert = CertifiedReplay(replay, BipedSpec(), 0.98, batch=16)
    c = cert.certify(np.zeros(18))
    assert (c["robots"], c["certified"]) == (tried, certified) and replay.seen == tried
    assert c["walks"] == tried - len(falls)
    assert c["lower_bound"] == pytest.approx(lower_bound(c["walks"], tried, c["look_level"]))
    assert c["fewest_steps"] == (37 if falls else 100)
    assert (cert.min_robots, cert.max_robots) == (170, 262) and c["level"] == 0.95


@pytest.mark.parametrize("level", [0.95, 0.9])
def test_the_certificate_keeps_its_level(level):
    alpha = 1.0 - level
    for share in (0.5, 0.8, 0.9, 0.95, 0.98, 0.99):
        first, second, look = certificate_design(share, level)
        assert level <= look <= 1.0 - alpha / 2.0
        for p in (share, share - 0.005, share - 0.02):  # at R and a little below it
            assert certify_probability(p, first, second) <= alpha + 1e-12, (share, p)
        # each look a one-sided Clopper-Pearson test at look: the bound reaches R at first
        # robots with none fallen and at second with one, not one robot earlier
        assert lower_bound(first, first, look) >= share > lower_bound(first - 1, first - 1, look)
        assert lower_bound(second - 1, second, look) >= share > lower_bound(
            second - 2, second - 1, look)
        if share >= 0.8:  # two looks each at the level, the former rule, break the promise
            old = certify_probability(share, robots_needed(share, level),
                                      robots_needed(share, level, failures=1))
            assert old > 1.3 * alpha
    # hand values: 98 % at 95 %: 0.98^n <= 1 - look first at n = 170 (0.98^169 = 0.0329)
    assert certificate_design(0.98)[:2] == (170, 262)
    assert certify_probability(0.98, 149, 236) == pytest.approx(0.0751, abs=5e-4)


class _Bernoulli(_Scripted):
    """A stand-in replay whose robots walk independently with probability ``share``."""

    def __init__(self, share, rng):
        super().__init__()
        self.share, self.rng = share, rng

    def __call__(self, x, robots=None):
        if robots is None:
            return ReplayResult(np.array([100]), np.zeros(1), np.array([True]))
        walks = (self.rng.random(robots.num) < self.share)[None]
        return ReplayResult(np.where(walks, 100, 37), np.zeros((1, robots.num)), walks)


def test_the_certificates_probability_is_the_class_s():
    # exact: every outcome of the 9 robots the R = 0.5 certificate can meet, each weighted by
    # its probability at a share of 0.5, run through the class
    cert = CertifiedReplay(_Scripted(), BipedSpec(), 0.5)
    assert (cert.min_robots, cert.max_robots) == (5, 9)
    total = 0.0
    for code in range(2 ** 9):
        falls = {i for i in range(9) if code >> i & 1}
        cert.first = cert.exact = _Scripted(falls)
        total += cert.certify(np.zeros(18))["certified"] * 0.5 ** 9
    assert total == pytest.approx(certify_probability(0.5, 5, 9), rel=1e-12)
    # Monte Carlo at R = 0.8 on robots of share 0.8 and 0.9 (binomial standard errors)
    rng = np.random.default_rng(0)
    for share in (0.8, 0.9):
        cert = CertifiedReplay(_Bernoulli(share, rng), BipedSpec(), 0.8)
        n = 3000
        hits = sum(cert.certify(np.zeros(18))["certified"] for _ in range(n))
        want = certify_probability(share, cert.min_robots, cert.max_robots)
        assert abs(hits / n - want) < 4 * np.sqrt(want * (1 - want) / n), (share, hits / n, want)


def test_each_gait_meets_robots_of_its_own():
    cert = CertifiedReplay(_Scripted(), BipedSpec(), 0.9)
    a, b = cert.robots(np.zeros(18)), cert.robots(np.full(18, 0.01))
    again = cert.robots(np.zeros(18))
    assert a.num == b.num == cert.max_robots == certificate_design(0.9)[1]
    assert not np.array_equal(a.mass_scale, b.mass_scale)
    assert np.array_equal(a.mass_scale, again.mass_scale)


RUN = ["--population", "8", "--selected", "4", "--backend", "mujoco", "--check", "5",
       "--no-figures", "--no-progress", "--min-robustness", "0.8", "--set", "gait.num_steps=1",
       "--set", "objective.replay_steps=20", "--set", "objective.check_steps=20",
       "--checkpoint-every", "1"]


G = 12  # generations of the runs below: enough for a Ctrl-C to land inside the loop


def test_a_run_hands_over_its_certificate_and_resumes_bit_for_bit_after_ctrl_c(tmp_path, capsys):
    """A straight run, and the same run as a real process sent SIGINT once metrics.csv has 2
    rows (exit 130), then ``edagait resume``: the same gait, certificate and metrics rows."""
    assert main(["optimize", *RUN, "--generations", str(G), "--out", str(tmp_path / "a")]) == 0
    out = capsys.readouterr().out
    doc = json.loads((tmp_path / "a" / "best_gait.json").read_text())
    c = doc["certificate"]
    assert c["min_robustness"] == 0.8 and c["robots"] >= 14 and 0 <= c["walks"] <= c["robots"]
    assert c["certified"] == (c["lower_bound"] >= 0.8)
    assert "certified to walk on >= 80 %" in out and f"{c['walks']} of {c['robots']}" in out
    summary = json.loads((tmp_path / "a" / "config.json").read_text())["summary"]
    assert summary["certificate"] == {k: v for k, v in c.items() if k != "note"}
    b = tmp_path / "b"
    proc = subprocess.Popen([sys.executable, "-m", "edagait_jax.cli", "optimize", *RUN,
                             "--generations", str(G), "--out", str(b)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    rows = b / "metrics.csv"
    err = sigint_when(proc, lambda: rows.is_file() and len(rows.read_text().splitlines()) >= 3)
    assert proc.returncode == 130 and "interrupted at generation" in err, err
    assert main(["resume", str(b), "--no-progress", "--no-figures"]) == 0
    resumed = json.loads((b / "best_gait.json").read_text())
    assert resumed["decision"] == doc["decision"] and resumed["certificate"] == c
    rows = [(tmp_path / r / "metrics.csv").read_text().splitlines() for r in ("a", "b")]
    drop = rows[0][0].split(",").index("elapsed_s")
    strip = lambda lines: [",".join(v for i, v in enumerate(r.split(",")) if i != drop)
                           for r in lines]
    assert strip(rows[0]) == strip(rows[1])


def test_a_sweep_certifies_each_runs_gait_as_optimize_does(tmp_path):
    common = ["--backend", "mujoco", "--generations", "3", "--check", "0", "--no-progress",
              "--set", "gait.num_steps=1", "--set", "confirm.replay_steps=20",
              "--set", "confirm.min_robustness=0.6"]
    assert main(["sweep", *common, "--populations", "8", "--learning-rates", "0.01",
                 "--seeds", "0,1", "--out", str(tmp_path / "sweep")]) == 0
    runs = sorted((tmp_path / "sweep" / "runs").iterdir())
    assert len(runs) == 2
    for run in runs:
        c = json.loads((run / "best_gait.json").read_text())["certificate"]
        assert c["min_robustness"] == 0.6 and 0 <= c["walks"] <= c["robots"]
        assert c["certified"] == (c["lower_bound"] >= 0.6)
        summary = json.loads((run / "config.json").read_text())["summary"]
        assert summary["certificate"] == {k: v for k, v in c.items() if k != "note"}
    seed0 = next(r for r in runs if r.name.endswith("seed0"))
    assert main(["optimize", *common, "--population", "8", "--selected", "4", "--seed", "0",
                 "--no-figures", "--out", str(tmp_path / "alone")]) == 0
    alone = json.loads((tmp_path / "alone" / "best_gait.json").read_text())
    swept = json.loads((seed0 / "best_gait.json").read_text())
    assert swept["decision"] == alone["decision"]
    assert swept["certificate"] == alone["certificate"]


@pytest.mark.parametrize("value, why", [("1.5", "strictly between 0 and 1"),
                                        ("0", "strictly between 0 and 1"),
                                        ("-0.2", "strictly between 0 and 1")])
def test_bad_values_are_one_line_and_exit_2(value, why, tmp_path, capsys):
    rc = main(["optimize", "--min-robustness", value, "--out", str(tmp_path / "x")])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and why in err[0], err


def test_without_the_long_replay_it_is_refused(tmp_path, capsys):
    rc = main(["optimize", "--min-robustness", "0.9", "--set", "objective.replay_steps=0",
               "--out", str(tmp_path / "x")])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "replay_steps > 0" in err[0], err
    assert not (tmp_path / "x").exists()


def test_gait_config_default_is_unaffected():
    assert GaitConfig().num_steps == 4  # the runs above shorten it; the default stays


FRONT = Path(__file__).resolve().parents[1] / "docs" / "data" / "robust_front" / "front.csv"


def test_the_studys_certified_gaits_walk_on_held_out_robots():
    rows = [r for r in csv.DictReader(FRONT.open()) if r["design"].startswith("R=")
            and r["certified"] == "True"]
    assert rows, "the study has no certified gait"
    for r in rows:
        level, share = float(r["design"][2:]), float(r["share"])
        width = float(r["ci_hi"]) - float(r["ci_lo"])
        assert int(r["robots"]) == 1000 and share >= level - width, r


def test_the_certificate_line_says_the_level_the_look_level_and_what_to_try():
    from edagait_jax.runs.gaitfile import certificate_line

    c = dict(min_robustness=0.98, level=0.95, look_level=0.9676, walks=170, robots=170,
             lower_bound=0.9801, certified=True)
    line = certificate_line(c)
    assert line.startswith("certified to walk on >= 98 % of perturbed robots at 95 %")
    assert "170 of 170" in line and "each look at 96.8 %" in line and "try" not in line
    failed = certificate_line({**c, "walks": 40, "robots": 48, "lower_bound": 0.76,
                               "certified": False})
    assert failed.startswith("NOT certified") and "lower bound 76.0 %" in failed
    assert "--min-robustness" in failed and "--preset robust" in failed
