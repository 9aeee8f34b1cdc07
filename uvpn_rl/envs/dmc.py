"""Goal-conditioned dm-control environments (``point_mass`` and ``reacher``, task ``easy``) as TorchRL envs.

The factory :func:`make_dmc_env` returns a :class:`GoalDMControlEnv`, a TorchRL :class:`~torchrl.envs.EnvBase`
that drives a ``dm_control.suite`` physics directly and emits the same keys as the uvpn_rl Maze, so downstream
code (graph memory, planners, losses) is env-agnostic.

Headless rendering: ``MUJOCO_GL`` defaults to ``egl`` (set before ``dm_control`` is imported). Renders use a
small offscreen buffer (``image_size`` square), no shadows, no reflections, no skybox and no anti-aliasing.
"""

from __future__ import annotations

import math
import os

os.environ.setdefault("MUJOCO_GL", "egl")

from typing import Any, Sequence  # noqa: E402

import numpy as np  # noqa: E402
import torch  # noqa: E402
from dm_control import suite  # noqa: E402
from tensordict import TensorDict, TensorDictBase  # noqa: E402
from torchrl.data import Bounded, Categorical, Composite, Unbounded  # noqa: E402
from torchrl.envs import EnvBase  # noqa: E402

__all__ = ["GoalDMControlEnv", "make_dmc_env", "SUPPORTED"]

#: Supported ``(domain, tasks)`` pairs.
SUPPORTED: dict[str, tuple[str, ...]] = {"point_mass": ("easy",), "reacher": ("easy",)}

#: Reset-time request keys (tensordict keys or keyword arguments of ``env.reset``). They are deliberately
#: distinct from the observation keys, so a stale ``"goal_position"`` carried in a rollout tensordict is never
#: mistaken for a request.
RESET_GOAL_POSITION = "desired_goal_position"
RESET_GOAL_QPOS = "desired_goal_qpos"
RESET_INIT_QPOS = "init_qpos"

_MIN_IMAGE_SIZE = 16
_RENDER_FLAGS = {"shadow": False, "reflection": False, "skybox": False}
_DIAG = 1.0 / math.sqrt(2.0)


class _Domain:
    """Per-domain physical conventions (what is observed, where the effector is, how goals are drawn)."""

    obs_dim: int
    default_max_steps = 200
    action_table: np.ndarray

    def __init__(self, physics):
        self.physics = physics

    def observation(self, qpos: np.ndarray, qvel: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def position(self) -> np.ndarray:
        raise NotImplementedError

    def position_of(self, qpos: np.ndarray) -> np.ndarray:
        """Effector xy for a configuration (forward kinematics through the physics, state restored)."""
        raise NotImplementedError

    def sample_qpos(self, rng: np.random.Generator) -> np.ndarray:
        raise NotImplementedError

    def check_qpos(self, qpos: np.ndarray, name: str) -> np.ndarray:
        raise NotImplementedError

    def qpos_from_position(self, xy: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def default_success_radius(self) -> float:
        raise NotImplementedError


class _PointMass(_Domain):
    """``point_mass``: observation ``[x, y, vx, vy]``; position = mass xy; actions = 8 unit compass directions."""

    obs_dim = 4
    default_max_steps = 500  # the mass tops out at ~0.1 m/s: a greedy policy crosses the arena in ~250 steps
    # E, NE, N, NW, W, SW, S, SE (x right, y up in the fixed top-down camera's world frame)
    action_table = np.array(
        [[math.cos(k * math.pi / 4), math.sin(k * math.pi / 4)] for k in range(8)], dtype=np.float64
    )
    action_table[np.abs(action_table) < 1e-12] = 0.0

    def __init__(self, physics):
        super().__init__(physics)
        lo_hi = physics.model.jnt_range[:2]  # root_x, root_y slide limits (+-0.29)
        self.low, self.high = lo_hi[:, 0].copy(), lo_hi[:, 1].copy()
        self.goal_margin = 0.02  # goals drawn away from the walls

    def observation(self, qpos, qvel):
        return np.concatenate([qpos[:2], qvel[:2]]).astype(np.float32)

    def position(self):
        return self.physics.data.qpos[:2].astype(np.float32)

    def position_of(self, qpos):
        return np.asarray(qpos[:2], dtype=np.float32)

    def sample_qpos(self, rng):
        return rng.uniform(self.low + self.goal_margin, self.high - self.goal_margin)

    def check_qpos(self, qpos, name):
        qpos = _as_vec2(qpos, name)
        if np.any(qpos < self.low) or np.any(qpos > self.high):
            raise ValueError(
                f"{name}={qpos.tolist()} is outside the point_mass arena "
                f"[{self.low.tolist()}, {self.high.tolist()}]."
            )
        return qpos

    def qpos_from_position(self, xy):
        return self.check_qpos(xy, RESET_GOAL_POSITION)

    def default_success_radius(self):
        return 0.03


class _Reacher(_Domain):
    """``reacher``: observation ``[cos q1, sin q1, cos q2, sin q2, dq1, dq2]`` (goal-independent, unlike
    dm-control's ``to_target``); position = fingertip xy; actions = the 8 nonzero sign patterns of {-1,0,1}^2."""

    obs_dim = 6
    action_table = np.array(
        [[a, b] for a in (-1.0, 0.0, 1.0) for b in (-1.0, 0.0, 1.0) if (a, b) != (0.0, 0.0)], dtype=np.float64
    )

    def __init__(self, physics):
        super().__init__(physics)
        m = physics.model
        self.finger = m.name2id("finger", "geom")
        self.target = m.name2id("target", "geom")
        self.wrist_low, self.wrist_high = m.jnt_range[m.name2id("wrist", "joint")].copy()
        # link lengths from the model: hand body offset (upper arm) and finger body offset (forearm)
        self.l1 = float(np.linalg.norm(m.body_pos[m.name2id("hand", "body")][:2]))
        self.l2 = float(np.linalg.norm(m.body_pos[m.name2id("finger", "body")][:2]))

    def observation(self, qpos, qvel):
        return np.array(
            [math.cos(qpos[0]), math.sin(qpos[0]), math.cos(qpos[1]), math.sin(qpos[1]), qvel[0], qvel[1]],
            dtype=np.float32,
        )

    def position(self):
        return self.physics.data.geom_xpos[self.finger, :2].astype(np.float32)

    def position_of(self, qpos):
        p = self.physics
        state = p.get_state()
        p.data.qpos[:2] = qpos
        p.forward()
        xy = p.data.geom_xpos[self.finger, :2].astype(np.float32)
        p.set_state(state)
        p.forward()
        return xy

    def sample_qpos(self, rng):
        return np.array([rng.uniform(-math.pi, math.pi), rng.uniform(self.wrist_low, self.wrist_high)])

    def check_qpos(self, qpos, name):
        qpos = _as_vec2(qpos, name)
        if not self.wrist_low <= qpos[1] <= self.wrist_high:
            raise ValueError(
                f"{name}={qpos.tolist()}: wrist angle {qpos[1]:.4f} rad is outside the joint range "
                f"[{self.wrist_low:.4f}, {self.wrist_high:.4f}]."
            )
        return qpos

    def qpos_from_position(self, xy):
        """Analytic two-link inverse kinematics (elbow solution with wrist angle >= 0)."""
        xy = _as_vec2(xy, RESET_GOAL_POSITION)
        r = float(np.hypot(*xy))
        cos_q2 = (r * r - self.l1**2 - self.l2**2) / (2 * self.l1 * self.l2)
        if not -1.0 <= cos_q2 <= 1.0 or math.acos(max(-1.0, min(1.0, cos_q2))) > self.wrist_high:
            raise ValueError(
                f"{RESET_GOAL_POSITION}={xy.tolist()} is not reachable by the reacher "
                f"(distance {r:.4f} from the shoulder)."
            )
        q2 = math.acos(cos_q2)
        q1 = math.atan2(xy[1], xy[0]) - math.atan2(self.l2 * math.sin(q2), self.l1 + self.l2 * math.cos(q2))
        return np.array([q1, q2])

    def default_success_radius(self):
        # dm-control's own reacher success: the finger touches the target (target radius + finger radius).
        size = self.physics.model.geom_size
        return float(size[self.target, 0] + size[self.finger, 0])


def _as_vec2(x: Any, name: str) -> np.ndarray:
    arr = np.asarray(x.detach().cpu() if isinstance(x, torch.Tensor) else x, dtype=np.float64).reshape(-1)
    if arr.shape != (2,) or not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be 2 finite numbers, got {np.asarray(x).tolist()}.")
    return arr


class GoalDMControlEnv(EnvBase):
    """A goal-conditioned dm-control task (unbatched, ``batch_size=[]``) with Maze-compatible keys.

    Output keys (reset and step):
        * ``"observation"`` float32 ``[obs_dim]``: the physical state (point_mass ``[x, y, vx, vy]``; reacher
          ``[cos q1, sin q1, cos q2, sin q2, dq1, dq2]``). Present in state mode, and in pixel mode when
          ``pixels_only=False``.
        * ``"goal"`` float32 ``[obs_dim]``: the observation of the goal state (goal configuration at rest),
          alongside ``"observation"``.
        * ``"pixels"`` / ``"goal_pixels"`` uint8 ``[3 k, H, W]`` (pixel mode, ``k = frame_stack``): top-down
          renders of the current and the goal state. The dm-control target marker is hidden, so pixels show the
          state only. With ``frame_stack`` k > 1 ``"pixels"`` holds the renders of the last k env steps, oldest
          first (as torchrl's ``CatFrames``; at reset the first render repeated), so that the motion between them
          shows the velocity a single frame lacks; ``"goal_pixels"`` is the goal at rest, its render k times.
        * ``"position"`` / ``"goal_position"`` float32 ``[2]``: point-mass xy or reacher fingertip xy
          (ground truth for evaluation).
        * ``"success"`` bool ``[1]``: ``||position - goal_position|| < success_radius``.
        * ``"step_count"`` int64 ``[1]``: env steps since the reset (0 at reset), as the Maze's: with TorchRL's
          ``("collector", "traj_ids")`` it tells the graph which stored states follow each other (its trajectory
          edges).
        * ``"reward"`` float32 ``[1]`` = ``success - 1``; ``"terminated"`` = success after a step;
          ``"truncated"`` after ``max_steps`` steps; ``"done"`` = either (always False at reset).

    Input key: ``"action"``: int64 scalar index into :attr:`action_table` (discrete, default), or float32
    ``[2]`` in ``[-1, 1]`` (``discrete=False``; out-of-range values are clipped by the actuators).

    Reset requests (optional keys of the reset tensordict, or keyword arguments of ``env.reset``):
        * ``"desired_goal_position"`` ``[2]``: goal effector xy (point_mass: mass xy; reacher: fingertip xy,
          solved by inverse kinematics);
        * ``"desired_goal_qpos"`` ``[2]``: goal joint configuration;
        * ``"init_qpos"`` ``[2]``: start configuration (default: dm-control's random start).
        Without a request the goal is drawn from the env's seeded generator (uniform over the point-mass
        arena, or uniform joint angles for the reacher), never already solved at the start.
    """

    def __init__(
        self,
        domain: str = "point_mass",
        task: str = "easy",
        *,
        from_pixels: bool = False,
        pixels_only: bool = True,
        image_size: int = 64,
        max_steps: int | None = None,
        success_radius: float | None = None,
        discrete: bool = True,
        action_repeat: int = 1,
        frame_stack: int = 1,
        seed: int | None = None,
        device: torch.device | str = "cpu",
    ):
        if domain not in SUPPORTED:
            raise ValueError(f"Unknown dm-control domain {domain!r}; supported: {sorted(SUPPORTED)}.")
        if task not in SUPPORTED[domain]:
            raise ValueError(f"Unknown task {task!r} for domain {domain!r}; supported: {list(SUPPORTED[domain])}.")
        if from_pixels and (not isinstance(image_size, int) or image_size < _MIN_IMAGE_SIZE):
            raise ValueError(f"image_size={image_size!r} is too small: need an int >= {_MIN_IMAGE_SIZE}.")
        if not isinstance(action_repeat, int) or action_repeat < 1:
            raise ValueError(f"action_repeat={action_repeat!r} must be an int >= 1.")
        if not isinstance(frame_stack, int) or isinstance(frame_stack, bool) or frame_stack < 1:
            raise ValueError(f"frame_stack={frame_stack!r} must be an int >= 1.")
        if frame_stack > 1 and not from_pixels:
            raise ValueError(f"frame_stack={frame_stack} needs pixel observations (from_pixels=True): a state "
                             f"observation already holds the velocity.")
        if max_steps is not None and (not isinstance(max_steps, int) or max_steps < 1):
            raise ValueError(f"max_steps={max_steps!r} must be None or an int >= 1.")
        if success_radius is not None and not success_radius > 0:
            raise ValueError(f"success_radius={success_radius!r} must be > 0.")
        super().__init__(device=device, batch_size=torch.Size([]))
        self.domain, self.task_name = domain, task
        self.from_pixels, self.image_size, self.discrete = bool(from_pixels), int(image_size), bool(discrete)
        self.pixels_only = bool(pixels_only) and self.from_pixels
        self.action_repeat = action_repeat
        self.frame_stack = int(frame_stack)
        self._frames: list[torch.Tensor] = []  # the last frame_stack renders, oldest first

        self._env = suite.load(domain, task, task_kwargs={"random": 0, "time_limit": float("inf")})
        self.physics = self._env.physics
        self._task = self._env.task
        self._n_sub_steps = max(1, int(round(self._env.control_timestep() / self.physics.timestep())))
        self._dom: _Domain = _PointMass(self.physics) if domain == "point_mass" else _Reacher(self.physics)
        self.max_steps = int(max_steps) if max_steps is not None else self._dom.default_max_steps
        self.success_radius = float(success_radius) if success_radius is not None else None
        self.action_table = torch.as_tensor(self._dom.action_table, dtype=torch.float32)
        self._action_table_np = self._dom.action_table
        self._target_geom = self.physics.model.name2id("target", "geom")
        if self.from_pixels:
            self._setup_cheap_rendering()

        self._make_specs()
        self._t = 0
        self._goal_qpos = np.zeros(2)
        self._goal_xy = np.zeros(2, dtype=np.float32)
        self._goal_td: TensorDict | None = None
        self.set_seed(seed)

    # ------------------------------------------------------------------ setup
    def _setup_cheap_rendering(self) -> None:
        m = self.physics.model
        m.vis.quality.shadowsize = 0
        m.vis.quality.offsamples = 0  # no multisample anti-aliasing
        m.vis.global_.offwidth = self.image_size
        m.vis.global_.offheight = self.image_size
        m.geom_rgba[self._target_geom, 3] = 0.0  # the goal is given by goal_pixels, not drawn in the scene
        self._camera = m.name2id("fixed", "camera")

    def _make_specs(self) -> None:
        d, dev, n = self._dom.obs_dim, self.device, self.image_size
        obs = {}
        if not self.pixels_only:
            obs["observation"] = Unbounded(shape=(d,), dtype=torch.float32, device=dev)
            obs["goal"] = Unbounded(shape=(d,), dtype=torch.float32, device=dev)
        if self.from_pixels:
            c = 3 * self.frame_stack
            px = lambda: Bounded(0, 255, shape=(c, n, n), dtype=torch.uint8, device=dev)  # noqa: E731
            obs["pixels"], obs["goal_pixels"] = px(), px()
        obs["position"] = Unbounded(shape=(2,), dtype=torch.float32, device=dev)
        obs["goal_position"] = Unbounded(shape=(2,), dtype=torch.float32, device=dev)
        obs["success"] = Categorical(2, shape=(1,), dtype=torch.bool, device=dev)
        obs["step_count"] = Bounded(0, self.max_steps, shape=(1,), dtype=torch.int64, device=dev)
        self.observation_spec = Composite(obs, shape=())
        if self.discrete:
            self.action_spec = Categorical(len(self.action_table), shape=(), dtype=torch.int64, device=dev)
        else:
            self.action_spec = Bounded(-1.0, 1.0, shape=(2,), dtype=torch.float32, device=dev)
        self.reward_spec = Unbounded(shape=(1,), dtype=torch.float32, device=dev)
        flag = lambda: Categorical(2, shape=(1,), dtype=torch.bool, device=dev)  # noqa: E731
        self.done_spec = Composite(done=flag(), terminated=flag(), truncated=flag(), shape=())

    def _set_seed(self, seed: int | None) -> None:
        task_ss, goal_ss = np.random.SeedSequence(seed).spawn(2)
        self._task._random = np.random.RandomState(task_ss.generate_state(1)[0])  # dm-control start states
        self._rng = np.random.default_rng(goal_ss)  # goals

    # ------------------------------------------------------------------ helpers
    @property
    def radius(self) -> float:
        """Success radius on ``position`` (domain default when ``success_radius`` is None)."""
        return self.success_radius if self.success_radius is not None else self._dom.default_success_radius()

    def _render(self) -> torch.Tensor:
        img = self.physics.render(
            self.image_size, self.image_size, camera_id=self._camera, render_flag_overrides=_RENDER_FLAGS
        )
        return torch.from_numpy(np.ascontiguousarray(img.transpose(2, 0, 1))).to(self.device)

    def _stacked(self, frame: torch.Tensor, reset: bool) -> torch.Tensor:
        """``frame`` pushed onto the last ``frame_stack`` renders (filling them at reset), the stack ``[3 k, H, W]``."""
        if self.frame_stack == 1:
            return frame
        if reset or not self._frames:
            self._frames = [frame] * self.frame_stack
        else:
            self._frames = self._frames[1:] + [frame]
        return torch.cat(self._frames, dim=0)

    def _render_at_rest(self, qpos: np.ndarray) -> torch.Tensor:
        """The observation of configuration ``qpos`` at rest: its render ``frame_stack`` times."""
        img = self._render_qpos(qpos)
        return img.repeat(self.frame_stack, 1, 1) if self.frame_stack > 1 else img

    def _render_qpos(self, qpos: np.ndarray) -> torch.Tensor:
        p = self.physics
        state = p.get_state()
        p.data.qpos[:2] = qpos
        p.data.qvel[:] = 0.0
        p.forward()
        img = self._render()
        p.set_state(state)
        p.forward()
        return img

    def _success(self, pos: np.ndarray) -> bool:
        return bool(np.hypot(*(pos - self._goal_xy)) < self.radius)

    def _state_td(self, success: bool, reset: bool = False) -> dict:
        p, dev = self.physics, self.device
        out = {}
        pos = self._dom.position()
        if not self.pixels_only:
            out["observation"] = torch.from_numpy(self._dom.observation(p.data.qpos, p.data.qvel)).to(dev)
        if self.from_pixels:
            out["pixels"] = self._stacked(self._render(), reset)
        out["position"] = torch.from_numpy(pos).to(dev)
        for k, v in self._goal_td.items():
            out[k] = v.clone()
        out["success"] = torch.tensor([success], device=dev)
        out["step_count"] = torch.tensor([self._t], dtype=torch.int64, device=dev)
        return out

    def _request(self, tensordict: TensorDictBase | None, kwargs: dict, key: str):
        if key in kwargs and kwargs[key] is not None:
            return kwargs[key]
        if tensordict is not None and key in tensordict.keys():
            return tensordict.get(key)
        return None

    # ------------------------------------------------------------------ EnvBase API
    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        kwargs.pop("set_state", None)
        req_pos = self._request(tensordict, kwargs, RESET_GOAL_POSITION)
        req_qpos = self._request(tensordict, kwargs, RESET_GOAL_QPOS)
        req_init = self._request(tensordict, kwargs, RESET_INIT_QPOS)
        if req_pos is not None and req_qpos is not None:
            raise ValueError(f"Pass either {RESET_GOAL_POSITION!r} or {RESET_GOAL_QPOS!r} at reset, not both.")
        # validate requests before touching the physics: a bad request leaves the env as it was
        goal_qpos = None
        if req_qpos is not None:
            goal_qpos = self._dom.check_qpos(req_qpos, RESET_GOAL_QPOS)
        elif req_pos is not None:
            goal_qpos = self._dom.qpos_from_position(req_pos)
        init_qpos = self._dom.check_qpos(req_init, RESET_INIT_QPOS) if req_init is not None else None

        self._env.reset()  # dm-control's seeded random start (reset_context + task.initialize_episode)
        p = self.physics
        if init_qpos is not None:
            with p.reset_context():
                p.data.qpos[:2] = init_qpos
                p.data.qvel[:] = 0.0
        start_xy = self._dom.position()
        if goal_qpos is None:
            for _ in range(100):  # a drawn goal is never solved at the start
                goal_qpos = self._dom.sample_qpos(self._rng)
                if np.hypot(*(self._dom.position_of(goal_qpos) - start_xy)) >= self.radius:
                    break
        self._goal_qpos = np.asarray(goal_qpos, dtype=np.float64)
        self._goal_xy = self._dom.position_of(self._goal_qpos)
        if self.domain == "reacher":  # keep dm-control's (hidden) target on our goal
            p.model.geom_pos[self._target_geom, :2] = self._goal_xy
            p.forward()
        dev = self.device
        goal = {"goal_position": torch.from_numpy(self._goal_xy.copy()).to(dev)}
        if not self.pixels_only:
            goal["goal"] = torch.from_numpy(self._dom.observation(self._goal_qpos, np.zeros(2))).to(dev)
        if self.from_pixels:
            goal["goal_pixels"] = self._render_at_rest(self._goal_qpos)
        self._goal_td = goal
        self._t = 0
        success = self._success(start_xy)
        out = self._state_td(success, reset=True)
        false = torch.zeros(1, dtype=torch.bool, device=dev)
        # done is never set at reset (TorchRL rejects done-after-reset); a start that already satisfies a
        # requested goal shows success=True and terminates at the first step.
        out.update(done=false, terminated=false.clone(), truncated=false.clone())
        return TensorDict(out, batch_size=[], device=dev)

    def _ctrl(self, action: torch.Tensor) -> np.ndarray:
        if self.discrete:
            if action.numel() != 1:
                raise ValueError(
                    f"action must be a scalar index, got shape {tuple(action.shape)}: {action.tolist()}."
                )
            a = int(action.reshape(()).item())
            if not 0 <= a < len(self._action_table_np):
                raise ValueError(
                    f"action index {a} is out of range [0, {len(self._action_table_np) - 1}] for {self.domain}."
                )
            return self._action_table_np[a]
        a = action.detach().to("cpu", torch.float64).numpy().reshape(-1)
        if a.shape != (2,) or not np.all(np.isfinite(a)):
            raise ValueError(f"continuous action must be 2 finite numbers, got {action.tolist()}.")
        return np.clip(a, -1.0, 1.0)

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        ctrl = self._ctrl(tensordict.get("action"))
        p = self.physics
        success = False
        for _ in range(self.action_repeat):
            self._task.before_step(ctrl, p)
            p.step(self._n_sub_steps)
            self._task.after_step(p)
            success = self._success(self._dom.position())
            if success:
                break
        self._t += 1
        truncated = (not success) and self._t >= self.max_steps
        dev = self.device
        out = self._state_td(success)
        out.update(
            reward=torch.tensor([float(success) - 1.0], dtype=torch.float32, device=dev),
            done=torch.tensor([success or truncated], device=dev),
            terminated=torch.tensor([success], device=dev),
            truncated=torch.tensor([truncated], device=dev),
        )
        return TensorDict(out, batch_size=[], device=dev)

    # ------------------------------------------------------------------ utilities
    def set_physics_qpos(self, qpos: Sequence[float]) -> None:
        """Puts the physics at configuration ``qpos`` (velocity 0) without ending the episode (tests, demos)."""
        qpos = self._dom.check_qpos(qpos, "qpos")
        p = self.physics
        p.data.qpos[:2] = qpos
        p.data.qvel[:] = 0.0
        p.forward()
        if self.from_pixels and self.frame_stack > 1:  # at rest there: the stack holds its render only
            self._frames = [self._render()] * self.frame_stack

    @property
    def step_duration(self) -> float:
        """Simulated seconds of one env step: ``action_repeat`` control steps."""
        return self.action_repeat * float(self._env.control_timestep())

    def sample_configurations(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """``n`` configurations ``[n, 2]`` drawn as the env draws its goals (point_mass: uniform over the arena
        away from the walls; reacher: uniform joint angles), from ``rng``."""
        return np.stack([self._dom.sample_qpos(rng) for _ in range(int(n))]) if n else np.zeros((0, 2))

    def effector_position(self, qpos: np.ndarray) -> np.ndarray:
        """Effector xy ``[n, 2]`` (point mass / fingertip) of configurations ``[n, 2]``."""
        return np.stack([self._dom.position_of(q) for q in np.asarray(qpos, np.float64).reshape(-1, 2)])

    @torch.no_grad()
    def observation_at(self, qpos, key: str = "observation") -> torch.Tensor:
        """Observations (``key``: ``"observation"`` or ``"pixels"``) of configurations ``[n, 2]`` at rest, as the
        env would emit them (the physics is left as it was)."""
        q = np.asarray(qpos.detach().cpu() if isinstance(qpos, torch.Tensor) else qpos, np.float64).reshape(-1, 2)
        if key in ("pixels", "goal_pixels"):
            if not self.from_pixels:
                raise ValueError("observation_at(key='pixels') needs an env built with from_pixels=True")
            if not len(q):
                return torch.zeros(0, 3 * self.frame_stack, self.image_size, self.image_size, dtype=torch.uint8)
            return torch.stack([self._render_at_rest(x) for x in q])
        obs = [torch.from_numpy(self._dom.observation(x, np.zeros(2))) for x in q]
        return torch.stack(obs).to(self.device) if obs else torch.zeros(0, self._dom.obs_dim)

    def reference(self):
        """The task's ground truth (evaluation only): :func:`uvpn_rl.envs.dmc_reference.dmc_reference` for this
        domain and success radius (built once per process)."""
        from .dmc_reference import dmc_reference

        return dmc_reference(self.domain, self.radius)

    def reference_steps(self, start_qpos: np.ndarray, goal_qpos: np.ndarray) -> np.ndarray:
        """Reference time to the goal, from configurations at rest, in env steps (control steps over
        ``action_repeat``, rounded up: the env stops a repeated action as soon as it succeeds); float, ``inf``
        where the reference cannot reach."""
        ref = self.reference()
        start = np.asarray(start_qpos, np.float64).reshape(-1, 2)
        goal_xy = self.effector_position(goal_qpos)
        start_arg = start if self.domain == "reacher" else self.effector_position(start)
        return np.ceil(ref.control_steps(start_arg, goal_xy) / self.action_repeat - 1e-9)

    def reference_time(self, start_qpos: np.ndarray, goal_qpos: np.ndarray) -> np.ndarray:
        """Reference time to the goal in seconds of simulated time, from configurations at rest (``inf``: never)."""
        ref = self.reference()
        start = np.asarray(start_qpos, np.float64).reshape(-1, 2)
        goal_xy = self.effector_position(goal_qpos)
        start_arg = start if self.domain == "reacher" else self.effector_position(start)
        return ref.time_to_goal(start_arg, goal_xy)

    @property
    def goal_qpos(self) -> np.ndarray:
        """Joint configuration of the current goal."""
        return self._goal_qpos.copy()

    def close(self, *, raise_if_closed: bool = True) -> None:
        """Closes the env and frees its MuJoCo data and renderer now. dm-control keeps one OpenGL context and one
        render thread per physics that has rendered, until garbage collection or interpreter exit otherwise; the env
        must not be used after this."""
        physics = self.__dict__.get("physics")
        if physics is not None:
            physics.free()  # its rendering contexts (if any) and its MjData; a second call is a no-op
        super().close(raise_if_closed=raise_if_closed)

    def __repr__(self) -> str:
        mode = f"pixels {self.image_size}x{self.image_size}" if self.from_pixels else "state"
        if self.frame_stack > 1:
            mode += f" x {self.frame_stack} frames"
        return (f"{type(self).__name__}({self.domain}-{self.task_name}, {mode}, "
                f"{'discrete' if self.discrete else 'continuous'}, max_steps={self.max_steps})")


def make_dmc_env(
    domain: str = "point_mass",
    task: str = "easy",
    *,
    from_pixels: bool = False,
    pixels_only: bool = True,
    image_size: int = 64,
    max_steps: int | None = None,
    success_radius: float | None = None,
    num_directions: int = 8,
    discrete: bool = True,
    action_repeat: int = 1,
    frame_stack: int = 1,
    seed: int | None = None,
    device: torch.device | str = "cpu",
) -> GoalDMControlEnv:
    """Builds a goal-conditioned dm-control env (see :class:`GoalDMControlEnv` for keys).

    Args:
        domain, task: ``"point_mass"`` or ``"reacher"``, task ``"easy"``.
        from_pixels: emit ``"pixels"``/``"goal_pixels"`` (uint8 ``[3 * frame_stack, image_size, image_size]``).
        pixels_only: in pixel mode, drop ``"observation"``/``"goal"`` (default True).
        image_size: square render size, >= 16.
        max_steps: steps before ``truncated`` (default: point_mass 500, reacher 200).
        success_radius: success distance on ``position`` (default: point_mass 0.03; reacher target +
            finger radius, dm-control's own success test).
        num_directions: size of the discrete action set; only 8 is supported (the fixed direction sets).
        discrete: discrete action index (default) or continuous 2-D action in ``[-1, 1]``.
        action_repeat: control steps per env step (stops early on success).
        frame_stack: pixel mode: the renders of the last ``frame_stack`` env steps in ``"pixels"`` (channels
            ``3 * frame_stack``, oldest first), so that an observation shows the velocity; the goal at rest is its
            render repeated (default 1: one frame, no velocity).
        seed: seeds dm-control's start states and the goal generator (None: fresh entropy).
        device: device of the output tensors (the simulation runs on CPU).

    Returns:
        a :class:`GoalDMControlEnv` that passes ``torchrl.envs.utils.check_env_specs``. Goals are drawn at
        each reset from the seeded generator, or requested by the caller:
        ``env.reset(TensorDict({"desired_goal_position": xy}))`` (or ``env.reset(desired_goal_position=xy)``;
        also ``"desired_goal_qpos"`` and ``"init_qpos"``, see :class:`GoalDMControlEnv`).

    Example:
        >>> env = make_dmc_env("point_mass", seed=0)
        >>> td = env.reset(desired_goal_position=[0.1, -0.2])
        >>> td["goal"]  # the observation of the mass at rest at the goal
        tensor([ 0.1000, -0.2000,  0.0000,  0.0000])
    """
    if num_directions != 8:
        raise ValueError(f"num_directions={num_directions!r}: only the fixed 8-direction action set is supported.")
    return GoalDMControlEnv(
        domain, task, from_pixels=from_pixels, pixels_only=pixels_only, image_size=image_size,
        max_steps=max_steps, success_radius=success_radius, discrete=discrete, action_repeat=action_repeat,
        frame_stack=frame_stack, seed=seed, device=device,
    )
