"""The navigation task as data: :class:`EnvSpec`, everything that defines what an env poses
(the world, its pedestrians, the robot's sensor and collision model, the episode limit, the
training reward's weights, the past clouds in each observation), and :class:`RewardConfig`.

One spec reaches every consumer: :func:`bevnav.envs.make_env` / :func:`~bevnav.envs.make_vec_env`
and the env classes, the episode loop (:func:`bevnav.evaluate.run_episodes`), training
(``TrainConfig.env``, the ``[env]`` table of a run's config.toml), evaluation and the ROS
simulator; the command line's flags for it are generated from the fields
(:func:`bevnav.commands.flags.add_dataclass_arguments`), help and choices included. Adding an
env option is one field here (its ``help`` in the field's metadata) and the code that uses it.

Simulator-free (it imports only :mod:`bevnav.robot`), so a run's config loads on the robot
side without the simulator.
"""

from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass, field
from typing import Any

from bevnav.errors import BevnavError
from bevnav.robot.body import COLLISION_MODELS, STOPPED_SPEED, RobotConfig, robot_config
from bevnav.robot.history import HistoryConfig, history_config
from bevnav.robot.sensors import SENSORS, SensorConfig


@dataclass(frozen=True)
class RewardConfig:
    """Paper eq. 1: ``velocity_weight * (v - |w|) + progress_weight * (d_prev - d)`` per step.

    The defaults are the paper's (1, 1); the official code uses ``velocity_weight`` 0.5. Both
    make goal-seeking hard to learn: the speed term pays for driving in any direction and
    charges every turn, while progress pays at most 0.1 per step, so agents learn to drive
    fast and straight (experiments/reward_ablation.py, docs/experiments.md "Does it learn?"). bevnav's training
    recipe uses (0.5, 10): ``10 (d_prev - d)`` is potential-based shaping with potential
    ``-10 d`` plus a ``10 (1 - gamma) d`` per-step distance penalty, so it rewards nothing the
    task does not want; evaluation always scores the defaults (the paper's reward).
    This departs from DESIGN.md's reward for training only."""

    goal_radius: float = 0.2  # eta_D, m
    goal_reward: float = 80.0  # r_g
    collision_reward: float = -100.0  # r_c
    velocity_weight: float = 1.0
    progress_weight: float = 1.0  # weight of d_prev - d (1.0 in the paper and the official code)
    stall_penalty: float = 0.0  # ours, not eq. 1's: a cost per step while v < stall_speed
    stall_speed: float = STOPPED_SPEED  # m/s, as the evaluation counts time stopped


def _members(world: str) -> list:
    """:func:`bevnav.sim.scenario.world_members`, imported only for a world name with a ``+``."""
    from bevnav.sim.scenario import world_members  # here: the robot side never needs it

    return world_members(world)


def _help(text: str, **more) -> dict:
    """A field's metadata: its ``--flag`` help (``choices``: a callable giving the registry's names)."""
    return {"help": text, **more}


@dataclass(frozen=True)
class EnvSpec:
    """What an env poses. The defaults are the paper's Square-World task (D435, 0.3 m disc,
    500 steps, eq. 1's reward). ``world`` is a name (``square``, ``lobby``), a scenario TOML, a
    map_server YAML, ``barn:N`` or ``proc:FAMILY:SEED``, or a :class:`bevnav.sim.scenario.Scenario`."""

    world: Any = field(default="square", metadata=_help(
        "square, lobby, a scenario TOML, a map_server map YAML, barn:N (BARN world N) or proc:FAMILY:SEED "
        "(a procedural world)"))
    pedestrians: int = field(default=0, metadata=_help("walking pedestrians"))
    sensor: str | SensorConfig = field(default="d435", metadata=_help(
        "the robot's sensor: the paper's D435 depth camera (85 deg) or a VLP-16 lidar (front 180 deg)",
        choices=lambda: sorted(SENSORS)))
    collision: str = field(default="disc", metadata=_help(
        "collision model: a 0.3 m disc about base_link or the P3-DX's 0.44 x 0.38 m rectangle",
        choices=lambda: list(COLLISION_MODELS)))
    max_steps: int = field(default=500, metadata=_help("episode limit in steps (10 per second)"))
    depth_image: bool = False  # observations carry the depth image too (set by the method's encoder)
    velocity_weight: float = field(default=1.0, metadata=_help(
        "training reward: weight of eq. 1's v - |w| term (paper 1.0, official code 0.5)"))
    progress_weight: float = field(default=1.0, metadata=_help(
        "training reward: weight of eq. 1's d_prev - d term (paper 1.0)"))
    stall_penalty: float = field(default=0.0, metadata=_help(
        "training reward: a cost per step while the robot drives slower than 0.05 m/s (turning in place "
        "included), against policies that halt before clutter; 0: none (eq. 1)"))
    cloud_history: int = field(default=0, metadata=_help(
        "append this many past clouds to each observation's, moved into the current frame with the robot's "
        "motion (a memory of what left the view; point-cloud methods)", metavar="FRAMES"))
    history_stride: int = field(default=1, metadata=_help("steps between those past clouds", metavar="STEPS"))
    history_points: int = field(default=0, metadata=_help(
        "keep N points of each past cloud (a uniform sample; 0: all)", metavar="N"))
    new_world_every: int = field(default=0, metadata=_help(
        "with a procedural world (proc:FAMILY:SEED): each env plays a new world of the family every N of its "
        "episodes, its seed drawn from the env's episode stream below the held-out seeds (1,000,000 on), so a "
        "run rarely sees a layout twice; with a mix A+B (e.g. proc:field:0+square) each new world is one of "
        "them, a procedural one with a new seed; 0: the one world", metavar="N"))
    subgoals: float = field(default=0.0, metadata=_help(
        "hand the policy, in place of the goal, the point this many metres along the path the env's planner "
        "finds to it (re-planned when the robot strays 1 m from it), as move_base and Nav2 hand a local "
        "controller their global plan; 0: the goal itself", metavar="M"))

    def __post_init__(self):
        for name, low in (("pedestrians", 0), ("max_steps", 1), ("cloud_history", 0), ("history_stride", 1),
                          ("history_points", 0), ("new_world_every", 0), ("subgoals", 0), ("stall_penalty", 0)):
            if getattr(self, name) < low:
                raise BevnavError(f"{name}: must be >= {low}, got {getattr(self, name)}")
        if not isinstance(self.sensor, SensorConfig) and self.sensor not in SENSORS:  # a name, or your own sensor
            raise BevnavError(f"sensor: unknown sensor {self.sensor!r} (choose from {', '.join(SENSORS)})")
        mix = isinstance(self.world, str) and "+" in self.world and len(_members(self.world)) > 1
        if mix and not self.new_world_every:
            raise BevnavError(f"world: a mix of worlds ({self.world!r}) needs new_world_every")
        if self.new_world_every and not mix and not (isinstance(self.world, str) and self.world.startswith("proc:")):
            raise BevnavError(f"new_world_every: needs a procedural world (proc:FAMILY:SEED) or a mix of worlds "
                              f"(A+B, e.g. proc:field:0+square), got {self.world!r}")
        if mix and self.pedestrians:
            raise BevnavError(f"new_world_every with pedestrians: one procedural world with pedestrian routes "
                              f"(proc:lanes:0), not a mix, got {self.world!r}")
        if self.new_world_every and self.pedestrians:
            from bevnav.sim.procedural import CROWD_FAMILIES, parse_proc_name  # here: the robot side never needs it

            if parse_proc_name(self.world)[0] not in CROWD_FAMILIES:
                raise BevnavError(f"new_world_every with pedestrians: only {', '.join(f'proc:{f}' for f in CROWD_FAMILIES)} "
                                  f"worlds have pedestrian routes, got {self.world!r}")
        if self.collision not in COLLISION_MODELS:
            raise BevnavError(f"collision: unknown collision model {self.collision!r} "
                              f"(choose from {', '.join(COLLISION_MODELS)})")

    def robot(self) -> RobotConfig:
        """The robot of :attr:`collision` (:data:`bevnav.robot.body.COLLISION_MODELS`)."""
        return robot_config(self.collision)

    def reward(self) -> RewardConfig:
        """The training reward (eq. 1 with this spec's weights)."""
        return RewardConfig(velocity_weight=self.velocity_weight, progress_weight=self.progress_weight,
                            stall_penalty=self.stall_penalty)

    def history(self) -> HistoryConfig | None:
        """The past clouds of each observation, or None."""
        return history_config(self.cloud_history, self.history_stride, self.history_points)

    def replace(self, **changes) -> "EnvSpec":
        """A copy with ``changes`` (EnvSpec fields; an unknown name is a one-line error)."""
        unknown = sorted(set(changes) - set(SPEC_FIELDS))
        if unknown:
            raise BevnavError(f"env: unknown option {unknown[0]!r} (EnvSpec has {', '.join(SPEC_FIELDS)})")
        return dataclasses.replace(self, **changes)

    def for_evaluation(self, **changes) -> "EnvSpec":
        """The task a policy trained on this one is evaluated on: its world, sensor, collision
        model, depth image, subgoals and past clouds (the policy's own), with the paper's reward, no
        pedestrians and 500 steps (EnvSpec's defaults) where ``changes`` do not say otherwise."""
        own = ("sensor", "collision", "depth_image", "subgoals", *HISTORY_FIELDS)
        # (a new world every N episodes is a training distribution: an evaluation keeps its world
        # unless told, a mix's first world)
        world = self.world
        if isinstance(world, str) and "+" in world:
            world = _members(world)[0]
        return EnvSpec(world=changes.pop("world", world), **{k: getattr(self, k) for k in own}).replace(**changes)

    def to_dict(self) -> dict:
        """The fields as a TOML-ready dict (``world`` as its name)."""
        d = dataclasses.asdict(self)
        if not isinstance(self.world, (str, os.PathLike)):  # a Scenario object: its name
            d["world"] = self.world.name
        else:
            d["world"] = str(self.world)
        return d


#: the names of :class:`EnvSpec`'s fields
SPEC_FIELDS = tuple(f.name for f in dataclasses.fields(EnvSpec))
#: the fields of the past clouds in each observation (:meth:`EnvSpec.history`)
HISTORY_FIELDS = ("cloud_history", "history_stride", "history_points")


def env_spec(spec: EnvSpec | Any | None = None, **changes) -> EnvSpec:
    """``spec`` (an :class:`EnvSpec`, a world name or path, or None for the default) with
    ``changes``: how the env constructors read their arguments."""
    if spec is None:
        spec = EnvSpec()
    elif not isinstance(spec, EnvSpec):  # the world and the changes at once: a mix needs its new_world_every
        return EnvSpec().replace(**{"world": spec, **changes})
    return spec.replace(**changes) if changes else spec
