"""What ``bevnav reproduce`` trains and evaluates (:class:`ReproduceConfig`, shared by every run
of a table) and the :class:`~bevnav.runs.TrainConfig` of each run."""

from __future__ import annotations

import pathlib
from dataclasses import dataclass, field

from bevnav.reproduce.tables import RunSpec

#: what each job sets before its first numba/torch import: one thread per task, so the cores go
#: to parallel tasks (set in the job, not as a Ray runtime_env, which costs seconds per worker)
WORKER_ENV = {"NUMBA_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


@dataclass
class ReproduceConfig:
    """What `bevnav reproduce` trains and evaluates; shared by every run of a table.

    ``train`` holds :class:`bevnav.runs.TrainConfig` fields and ``sac`` SACConfig fields that
    override the defaults (tests use tiny ones). The defaults match the long runs (docs/experiments.md):
    4 envs, 0.5 updates per env step, one thread, and ``bevnav train``'s ``tuned`` recipe
    (:data:`bevnav.runs.RECIPES`): the training reward weighting (0.5, 10) and flattened BEV
    pooling (``pool="flatten"``: with the paper's max pool the ``cpu`` preset learns no obstacle
    avoidance, docs/perception.md "Pooling"; ``--pool max`` restores it). Written out here, not
    read from there: a finished run is reused only while its config matches these values.
    """

    out: str = "runs/reproduce"
    seeds: int = 3
    preset: str = "cpu"
    steps: int = 200_000
    episodes: int = 100  # evaluation episodes per setting (the paper: 100)
    episode_seed: int = 0  # seed of the fixed evaluation episode set
    eval_envs: int = 10
    eval_max_steps: int = 500  # evaluation episode limit (the training one: train["max_steps"], 500)
    device: str = "cpu"
    collision: str = "disc"  # the evaluations' collision model (bevnav.sim.world.COLLISION_MODELS)
    same_code: bool = False  # an evaluation counts as done only if this code version wrote it
    train: dict = field(default_factory=lambda: {"num_envs": 4, "updates_per_step": 0.5, "threads": 1,
                                                 "velocity_weight": 0.5, "progress_weight": 10.0})
    sac: dict = field(default_factory=lambda: {"pool": "flatten"})


def run_config(spec: RunSpec, rc: ReproduceConfig):
    """The :class:`TrainConfig` of one run: ``spec``'s method, seed and K in Square-World."""
    from bevnav.runs import make_config

    sac = dict(rc.sac)
    if spec.k is not None:
        sac["k"] = spec.k
    return make_config(spec.method, rc.preset, world="square", pedestrians=0, steps=rc.steps, seed=spec.seed,
                       out=str(pathlib.Path(rc.out) / spec.name), device=rc.device,
                       **{"sac_overrides": sac, **rc.train})
