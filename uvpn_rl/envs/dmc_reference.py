"""Ground truth of the goal-conditioned dm-control tasks, for evaluation only (never used for training).

The reference of a (start, goal) pair is the **minimum time to reach the goal** (success radius included) from the
start, in seconds of simulated time, under the task's own actuation limits, for the discrete action set of
:class:`~uvpn_rl.envs.dmc.GoalDMControlEnv`:

* ``point_mass`` (:class:`PointMassReference`): exact minimum time. The mass is a linear, per-axis decoupled
  system (MuJoCo's Euler step with implicit damping: ``v' = a v + b u``, ``x' = x + dt v'``, with ``a``, ``b``
  read off the physics), so after ``T`` control steps from position ``p`` and velocity ``v`` the reachable
  positions have the convex hull ``p + F(T) v + S(T) * Oct``, ``Oct`` the octagon spanned by the 8 unit action
  directions, ``F(T)`` the coasting distance of a unit velocity and ``S(T)`` the distance covered from rest under a
  unit force. The minimum time is the first ``T`` at which that octagon comes within the success radius of the
  goal: a lower bound for every action sequence (the hull contains every reachable point), and reached, up to one
  control step, by alternating the two action directions next to the goal's bearing (each control step moves the
  mass by at most ``b dt``, ~0.002 m, far below the 0.03 m radius). It is computed in control steps, so it does
  not depend on ``action_repeat`` (the env checks success at every control step). Exact in free space: the arena
  is convex and a path from rest between two points inside it does not touch its walls; a start velocity driving
  the mass into a wall is not modelled (evaluation uses starts at rest).
* ``reacher`` (:class:`ReacherReference`): the joint-space geodesic. The time, at the joints' top speed
  (``gear / damping`` = 5 rad/s), of the shortest joint-space move (Chebyshev distance: the 8 actions drive both
  joints at once; shoulder angle wrapped, wrist within its limits) from the start configuration to any
  configuration whose fingertip lies within the success radius of the goal (both elbow solutions included; a grid of
  1-degree joint steps). A kinematic figure: it ignores the time to accelerate (~0.1 s) and the coupling between the
  links' inertias.

:func:`dmc_reference` builds each reference once per (domain, radius) and caches it in the process.
"""

from __future__ import annotations

import functools
import math

import numpy as np

__all__ = ["PointMassReference", "ReacherReference", "dmc_reference", "octagon_distance"]

#: The 8 unit action directions of point_mass (E, NE, N, ... as in ``uvpn_rl.envs.dmc._PointMass``).
_OCT = np.array([[math.cos(k * math.pi / 4), math.sin(k * math.pi / 4)] for k in range(8)])


def octagon_distance(z: np.ndarray, scale: np.ndarray) -> np.ndarray:
    """Euclidean distance from points ``z`` ``[..., 2]`` to the regular octagon ``scale * conv(8 unit directions)``
    (``scale`` broadcast against ``z[..., 0]``; 0 inside)."""
    z = np.asarray(z, np.float64)
    s = np.asarray(scale, np.float64)[..., None, None]
    a = s * _OCT  # [..., 8, 2] vertices
    b = s * np.roll(_OCT, -1, axis=0)
    e = b - a
    w = z[..., None, :] - a
    t = np.clip((w * e).sum(-1) / np.maximum((e * e).sum(-1), 1e-300), 0.0, 1.0)
    edge = np.linalg.norm(w - t[..., None] * e, axis=-1).min(-1)
    # inside: every edge has the point on its left (counter-clockwise vertices)
    cross = e[..., 0] * w[..., 1] - e[..., 1] * w[..., 0]
    inside = (cross >= 0).all(-1) & (np.broadcast_to(np.asarray(scale, np.float64), cross.shape[:-1]) > 0)
    return np.where(inside, 0.0, edge)


class PointMassReference:
    """Exact minimum time to the goal of dm-control ``point_mass`` (see the module doc).

    Args:
        success_radius: the env's success radius (metres).
        max_time_s: times beyond this are reported as ``inf`` (default 30 s: the arena's diagonal takes ~8 s).
    """

    def __init__(self, success_radius: float = 0.03, max_time_s: float = 30.0) -> None:
        from dm_control import suite

        env = suite.load("point_mass", "easy", task_kwargs={"random": 0})
        p = env.physics
        self.dt = float(env.control_timestep())
        n_sub = max(1, int(round(self.dt / p.timestep())))
        with p.reset_context():  # one step from rest under a unit force, one coasting step: v' = a v + b u
            p.data.qpos[:2] = 0.0
            p.data.qvel[:] = 0.0
        p.data.ctrl[:] = [1.0, 0.0]
        p.step(n_sub)
        self.b = float(p.data.qvel[0])
        p.data.ctrl[:] = 0.0
        p.step(n_sub)
        self.a = float(p.data.qvel[0]) / self.b
        self.top_speed = self.b / (1.0 - self.a)
        self.radius = float(success_radius)
        self.low, self.high = p.model.jnt_range[:2, 0].copy(), p.model.jnt_range[:2, 1].copy()
        steps = int(math.ceil(max_time_s / self.dt))
        t = np.arange(steps + 1)
        a_t = self.a ** t
        self.F = self.dt * np.concatenate([[0.0], np.cumsum(a_t[1:])])  # coasting distance of a unit velocity
        self.S = self.dt * np.concatenate([[0.0], np.cumsum(self.b * (1.0 - a_t[1:]) / (1.0 - self.a))])
        env.close()

    def control_steps(self, start: np.ndarray, goal: np.ndarray, start_velocity: np.ndarray | None = None,
                      chunk: int = 256) -> np.ndarray:
        """Minimum number of control steps (float; ``inf`` beyond ``max_time_s``) from ``start`` ``[N, 2]`` (with
        ``start_velocity`` ``[N, 2]``, default at rest) until the mass is within the success radius of ``goal``."""
        start, goal = np.atleast_2d(np.asarray(start, np.float64)), np.atleast_2d(np.asarray(goal, np.float64))
        vel = np.zeros_like(start) if start_velocity is None else np.atleast_2d(np.asarray(start_velocity,
                                                                                           np.float64))
        n = len(start)
        out = np.full(n, np.inf)
        d0 = goal - start
        todo = np.arange(n)
        # scan T in windows: most pairs are decided within the first few hundred control steps
        lo, window = 0, 128
        while len(todo) and lo < len(self.S):
            hi = min(lo + window, len(self.S))
            for i in range(0, len(todo), chunk):
                rows = todo[i:i + chunk]
                z = d0[rows, None, :] - self.F[None, lo:hi, None] * vel[rows, None, :]  # [n, T, 2]
                dist = octagon_distance(z, np.broadcast_to(self.S[lo:hi], z.shape[:2]))
                hit = dist < self.radius
                first = np.where(hit.any(1), hit.argmax(1) + lo, np.inf)
                out[rows] = np.minimum(out[rows], first)
            todo = todo[~np.isfinite(out[todo])]
            lo, window = hi, window * 2
        return out

    def time_to_goal(self, start: np.ndarray, goal: np.ndarray, start_velocity: np.ndarray | None = None) -> np.ndarray:
        """Minimum time in seconds (see :meth:`control_steps`)."""
        return self.control_steps(start, goal, start_velocity) * self.dt


class ReacherReference:
    """Joint-space geodesic of dm-control ``reacher`` in seconds at the joints' top speed (see the module doc).

    Args:
        success_radius: the env's success radius on the fingertip (metres).
        resolution_deg: joint grid step of the goal set.
    """

    def __init__(self, success_radius: float | None = None, resolution_deg: float = 1.0) -> None:
        from dm_control import suite

        env = suite.load("reacher", "easy", task_kwargs={"random": 0})
        m = env.physics.model
        self.dt = float(env.control_timestep())
        self.l1 = float(np.linalg.norm(m.body_pos[m.name2id("hand", "body")][:2]))
        self.l2 = float(np.linalg.norm(m.body_pos[m.name2id("finger", "body")][:2]))
        lo, hi = m.jnt_range[m.name2id("wrist", "joint")]
        self.wrist_low, self.wrist_high = float(lo), float(hi)
        speeds = m.actuator_gear[:, 0] / np.maximum(m.dof_damping[:2], 1e-12)
        self.top_speed = float(np.min(speeds))  # rad/s (5: gear 0.05 over damping 0.01)
        size = m.geom_size
        default_r = float(size[m.name2id("target", "geom"), 0] + size[m.name2id("finger", "geom"), 0])
        self.radius = float(success_radius) if success_radius is not None else default_r
        step = math.radians(resolution_deg)
        q1 = np.arange(-math.pi, math.pi, step)
        q2 = np.linspace(self.wrist_low, self.wrist_high, int(round((self.wrist_high - self.wrist_low) / step)) + 1)
        g1, g2 = np.meshgrid(q1, q2, indexing="ij")
        self.grid = np.stack([g1.ravel(), g2.ravel()], -1)
        self.grid_tip = self.fingertip(self.grid)
        from scipy.spatial import cKDTree

        self._tree = cKDTree(self.grid_tip)
        env.close()

    def fingertip(self, qpos: np.ndarray) -> np.ndarray:
        """Fingertip xy of joint configurations ``[N, 2]`` (planar two-link forward kinematics)."""
        q = np.atleast_2d(np.asarray(qpos, np.float64))
        return np.stack([self.l1 * np.cos(q[:, 0]) + self.l2 * np.cos(q[:, 0] + q[:, 1]),
                         self.l1 * np.sin(q[:, 0]) + self.l2 * np.sin(q[:, 0] + q[:, 1])], -1)

    def joint_distance(self, start_qpos: np.ndarray, goal_xy: np.ndarray) -> np.ndarray:
        """Radians: min over configurations with the fingertip within the radius of ``goal_xy`` of the Chebyshev
        joint distance from ``start_qpos`` (shoulder wrapped); 0 when the start already succeeds."""
        q = np.atleast_2d(np.asarray(start_qpos, np.float64))
        goal = np.atleast_2d(np.asarray(goal_xy, np.float64))
        out = np.empty(len(q))
        at_goal = np.linalg.norm(self.fingertip(q) - goal, axis=-1) < self.radius
        sets = self._tree.query_ball_point(goal, self.radius * (1.0 - 1e-9))
        for i in range(len(q)):
            if at_goal[i]:
                out[i] = 0.0
                continue
            if len(sets[i]) == 0:
                out[i] = np.inf
                continue
            g = self.grid[sets[i]]
            d1 = np.abs((g[:, 0] - q[i, 0] + math.pi) % (2 * math.pi) - math.pi)
            d2 = np.abs(g[:, 1] - q[i, 1])
            out[i] = float(np.maximum(d1, d2).min())
        return out

    def time_to_goal(self, start_qpos: np.ndarray, goal_xy: np.ndarray) -> np.ndarray:
        """Seconds at the top joint speed (see :meth:`joint_distance`)."""
        return self.joint_distance(start_qpos, goal_xy) / self.top_speed

    def control_steps(self, start_qpos: np.ndarray, goal_xy: np.ndarray) -> np.ndarray:
        """The same figure in control steps (float)."""
        return self.time_to_goal(start_qpos, goal_xy) / self.dt


@functools.lru_cache(maxsize=8)
def dmc_reference(domain: str, success_radius: float | None = None):
    """The cached reference of ``domain`` (``"point_mass"`` or ``"reacher"``) for ``success_radius``."""
    if domain == "point_mass":
        return PointMassReference(0.03 if success_radius is None else success_radius)
    if domain == "reacher":
        return ReacherReference(success_radius)
    raise ValueError(f"no dm-control reference for domain {domain!r}; expected 'point_mass' or 'reacher'")
