"""The simulator interface: decision vectors ``[P, D]`` in, per-gait results ``[P]`` out.

Every backend (:class:`~edagait_jax.sim.mjx.MjxSimulator`,
:class:`~edagait_jax.sim.native.NativeSimulator`) drives the robot with the controls of
:mod:`edagait_jax.sim.controls` and records :class:`~edagait_jax.sim.trajectory.Samples` at the
sample poses. How a batch reaches the physics is the simulator's own business: padding to the
batch it has compiled for (with copies of the last gait, whose results are dropped: a few extra
rollouts cost less than a new compile), chunks, devices.

Three calls:

* ``simulate(decisions [P, D]) -> Samples`` with a leading ``[P]`` axis: what the physics recorded;
* ``trajectories(decisions [P, D]) -> Trajectory`` ``[P]``: the samples turned into link frames,
  accelerations and world-frame forces (:func:`~edagait_jax.sim.trajectory.make_trajectory_fn`);
* ``evaluate(decisions [P, D], per_gait, robots=None) -> pytree [P]``: ``per_gait(decision [D],
  traj: Trajectory) -> pytree`` applied to every gait inside the simulator's own batched
  programs; with ``robots`` (:class:`~edagait_jax.robots.Robots`, M of them) every gait on every
  robot, a pytree ``[P, M]``. MJX
  traces rollout, trajectory and ``per_gait`` into one jitted program (one device round trip,
  which is what makes the GPU fast); native MuJoCo runs the C rollout, then the trajectory and
  ``per_gait`` as two jitted programs over the padded batch. ``per_gait`` should be one function
  object per use (built once, e.g. in a constructor): each distinct function compiles its own
  program.
"""

from __future__ import annotations

import abc
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp

from edagait_jax.biped.gait import GaitConfig
from edagait_jax.biped.spec import BipedSpec
from edagait_jax.robots import Robots
from edagait_jax.sim.trajectory import Samples, Trajectory


def trajectory_only(decision, traj: Trajectory) -> Trajectory:
    """The ``per_gait`` function of :meth:`Simulator.trajectories`: the trajectory itself."""
    del decision
    return traj


def pad_rows(x: jax.Array, rows: int) -> jax.Array:
    """``x [P, ...]`` -> ``[rows, ...]`` (``rows >= P``), padded with copies of the last row."""
    p = x.shape[0]
    if rows == p:
        return x
    return jnp.concatenate([x, jnp.broadcast_to(x[-1:], (rows - p,) + x.shape[1:])])


class Simulator(abc.ABC):
    """A batched gait simulator (one robot, one gait timing).

    Attributes:
      spec, gait: the robot and the gait timing it simulates.
    """

    spec: BipedSpec
    gait: GaitConfig
    #: whether :meth:`evaluate` takes ``robots`` (perturbed robots, one per rollout)
    supports_robots: bool = True
    #: whether it is native MuJoCo, the reference every replay and check uses
    native_mujoco: bool = False

    @abc.abstractmethod
    def simulate(self, decisions) -> Samples:
        """Simulate ``decisions [P, D]``; return :class:`Samples` with a leading ``[P]`` axis."""

    @abc.abstractmethod
    def evaluate(self, decisions, per_gait: Callable[[jax.Array, Trajectory], Any],
                 robots: Robots | None = None) -> Any:
        """Simulate ``decisions [P, D]`` and apply ``per_gait(decision [D], traj)`` to each gait.

        ``decision`` is the row as given (unclipped); the simulator drove the robot with it
        clipped into the joint limits.

        Args:
          decisions: ``[P, D]``.
          per_gait: ``per_gait(decision [D], traj) -> pytree``, one function object per use.
          robots: optionally M perturbed robots (:class:`~edagait_jax.robots.Robots`): every
            gait is simulated on each of them (a simulator with ``supports_robots`` False
            raises ValueError).

        Returns:
          ``per_gait``'s pytree with a leading ``[P]`` axis on every leaf, ``[P, M]`` with
          ``robots``.
        """

    def trajectories(self, decisions) -> Trajectory:
        """Simulate ``decisions [P, D]``; return a :class:`Trajectory` with a leading ``[P]``."""
        return self.evaluate(decisions, trajectory_only)

    def traced_trajectory(self) -> Callable | None:
        """``trajectory(decision [D]) -> Trajectory`` as a traceable JAX function (jit/vmap-able),
        where the simulator has one (MJX); None where the physics is not JAX (native)."""
        return None

    @abc.abstractmethod
    def reset(self) -> None:
        """Forget compiled programs and padded shapes (the next call compiles for its P)."""
