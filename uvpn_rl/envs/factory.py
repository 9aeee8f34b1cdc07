"""Build any goal-conditioned environment of uvpn_rl from its slice of the config (``make_env(cfg.env)``)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Optional

from torchrl.envs import EnvBase

from .._config import Choice, check
from .._config import as_config

__all__ = ["EnvConfig", "EnvKind", "ObsMode", "ActionMode", "make_env", "EnvFactory"]


class EnvKind(Choice):
    """Environment families (``env.kind``)."""

    maze = "maze"  # the paper's point-mass Maze (uvpn_rl.envs.maze)
    dmc = "dmc"  # dm-control (uvpn_rl.envs.dmc)
    street = "street"  # street views of a real city (uvpn_rl.envs.street; the [street] extra)
    gym = "gym"  # any goal-conditioned gymnasium env, OGBench's mazes included (uvpn_rl.envs.gym_goal)

    @property
    def has_oracle(self) -> bool:
        """Batched envs with an exact geodesic oracle (evaluation pairs, value accuracy, planning cost)."""
        return self in (EnvKind.maze, EnvKind.street)


class ObsMode(Choice):
    """Observation kinds (``env.obs_mode``)."""

    state = "state"
    pixels = "pixels"
    both = "both"  # the maze only


class ActionMode(Choice):
    """Action sets (``env.action_mode``)."""

    discrete = "discrete"
    continuous = "continuous"


ENV_KINDS = EnvKind.names()


@dataclass
class EnvConfig:
    """Environment config (the ``env`` group); option files hold only what differs from these defaults."""

    kind: EnvKind = EnvKind.maze  # maze (the paper's point-mass Maze) | dmc (dm-control) | street | gym
    name: str = ""  # gym: a gymnasium env id or an OGBench env / dataset name (pointmaze-large-navigate-v0)
    goal_key: str = "goal"  # gym: the reset-info (or dict-observation) key of the goal observation
    layout: Any = "c_maze"  # maze: layout name, YAML path or {"size", "walls"} mapping
    city: str = "manhattan"  # street: manhattan | helsinki | path of a .graphml / .osm.pbf street map
    max_views: Optional[int] = None  # street: square sub-area around the centre holding about this many views
    view_radius: float = 80.0  # street: how far the agent sees (metres)
    domain: str = "point_mass"  # dmc: domain name (point_mass, reacher)
    task: str = "easy"  # dmc: task name
    obs_mode: ObsMode = ObsMode.state  # state | pixels | both (the maze only)
    action_mode: ActionMode = ActionMode.discrete  # discrete (a fixed direction set) | continuous
    num_directions: int = 8  # size of the discrete action set
    step_size: float = 0.1  # length of one move: maze, arena units ([-1, 1]^2); street, metres between views
    success_radius: Optional[float] = None  # arrival radius (maze: step_size; dmc: task default; street: the view)
    max_steps: int = 100  # episode length before truncation
    image_size: int = 64  # side of pixel observations
    action_repeat: int = 1  # dmc: control steps (0.02 s each) per env step (the env stops a repeat on success)
    frame_stack: int = 1  # dmc pixels: the renders of the last k env steps in one observation (3 k channels), so
    #   that it shows the velocity a single frame lacks; the goal at rest is its render k times
    num_envs: int = 8  # maze, street: episodes batched in one env (dmc envs are single)
    seed: int = 0  # env seed (collectors offset it per worker)

    def __post_init__(self) -> None:
        self.kind, self.obs_mode = EnvKind.parse(self.kind, "env.kind"), ObsMode.parse(self.obs_mode, "env.obs_mode")
        self.action_mode = ActionMode.parse(self.action_mode, "env.action_mode")
        check(self.num_directions >= 1, f"env.num_directions must be >= 1, got {self.num_directions}")
        check(self.max_steps >= 1, f"env.max_steps must be >= 1, got {self.max_steps}")
        check(self.num_envs >= 1, f"env.num_envs must be >= 1, got {self.num_envs}")
        check(self.step_size > 0, f"env.step_size must be > 0, got {self.step_size}")
        check(self.action_repeat >= 1, f"env.action_repeat must be >= 1, got {self.action_repeat}")
        check(isinstance(self.frame_stack, int) and self.frame_stack >= 1,
              f"env.frame_stack must be an int >= 1, got {self.frame_stack!r}")
        check(self.frame_stack == 1 or (self.kind == EnvKind.dmc and self.obs_mode == ObsMode.pixels),
              f"env.frame_stack={self.frame_stack} needs env.kind=dmc with obs_mode=pixels (got kind={self.kind}, "
              f"obs_mode={self.obs_mode}): state observations hold the velocity, maze and street moves have none")
        check(self.kind == EnvKind.maze or self.obs_mode != ObsMode.both,
              f"{self.kind} obs_mode must be 'state' or 'pixels', got {self.obs_mode!r}")
        check(self.kind != EnvKind.street or self.action_mode == ActionMode.discrete,
              f"street env.action_mode must be 'discrete' (moves between views), got {self.action_mode!r}")
        check(self.max_views is None or self.max_views >= 2,
              f"env.max_views must be >= 2 or null, got {self.max_views}")
        check(self.kind != EnvKind.gym or bool(self.name),
              "env.kind=gym needs env.name: a gymnasium env id or an OGBench name (e.g. pointmaze-large-navigate-v0)")
        check(self.kind != EnvKind.gym or self.obs_mode == ObsMode.state,
              f"gym env.obs_mode must be 'state', got {self.obs_mode!r}")
        check(self.kind != EnvKind.gym or self.success_radius is None,
              f"env.success_radius={self.success_radius}: a gym env's success is its own (the step info)")
        check(self.view_radius > 0, f"env.view_radius must be > 0 metres, got {self.view_radius}")


def make_env(cfg: Any = None, *, seed: int | None = None, device: Any = "cpu") -> EnvBase:
    """A TorchRL env from an :class:`EnvConfig` (or mapping). ``seed`` overrides ``cfg.seed``."""
    cfg = as_config(cfg, EnvConfig)
    seed = cfg.seed if seed is None else seed
    if cfg.kind == "maze":
        from .maze import MazeEnv

        return MazeEnv(cfg.layout, batch_size=[cfg.num_envs], obs_mode=cfg.obs_mode, action_mode=cfg.action_mode,
                       num_directions=cfg.num_directions, step_size=cfg.step_size,
                       success_radius=cfg.success_radius, max_steps=cfg.max_steps, image_size=cfg.image_size,
                       seed=seed, device=device)
    if cfg.kind == "dmc":
        from .dmc import make_dmc_env

        kwargs = {} if cfg.success_radius is None else {"success_radius": cfg.success_radius}
        return make_dmc_env(cfg.domain, cfg.task, from_pixels=cfg.obs_mode == "pixels", image_size=cfg.image_size,
                            max_steps=cfg.max_steps, num_directions=cfg.num_directions,
                            discrete=cfg.action_mode == "discrete", action_repeat=cfg.action_repeat,
                            frame_stack=cfg.frame_stack, seed=seed,
                            device=device, **kwargs)
    if cfg.kind == "street":
        from .street import StreetEnv

        return StreetEnv(cfg.city, batch_size=[cfg.num_envs], obs_mode=cfg.obs_mode, num_directions=cfg.num_directions,
                         spacing=cfg.step_size, max_views=cfg.max_views, view_radius=cfg.view_radius,
                         success_radius=cfg.success_radius, max_steps=cfg.max_steps, image_size=cfg.image_size,
                         seed=seed, device=device)
    if cfg.kind == "gym":
        from .gym_goal import GoalGymEnv

        return GoalGymEnv(cfg.name, action_mode=cfg.action_mode.value, num_directions=cfg.num_directions,
                          max_steps=cfg.max_steps, goal_key=cfg.goal_key, seed=seed, device=device)
    raise ValueError(f"unknown env kind {cfg.kind!r}; expected one of {ENV_KINDS}")


class EnvFactory:
    """A picklable ``create_env_fn`` for (spawned) collector workers: ``EnvFactory(cfg)()`` builds the env."""

    def __init__(self, cfg: Any = None, seed: int | None = None) -> None:
        self.cfg = as_config(cfg, EnvConfig)
        self.seed = seed

    def __call__(self, **kwargs) -> EnvBase:
        return make_env(self.cfg, seed=kwargs.pop("seed", self.seed), **kwargs)

    def __repr__(self) -> str:
        return f"EnvFactory({self.cfg})"
