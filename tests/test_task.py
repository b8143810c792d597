"""One env spec: bevnav.task.EnvSpec reaches the env, the run's config, the command line and
evaluation from its fields alone, so adding an env option is one field."""

import argparse
import dataclasses

import pytest
import tomllib

from bevnav.errors import BevnavError
from bevnav.robot.body import COLLISION_MODELS
from bevnav.robot.sensors import SENSORS
from bevnav.runs import TrainConfig, make_config
from bevnav.task import SPEC_FIELDS, EnvSpec

#: a value other than the default for each EnvSpec field that is a flag
CHANGED = {"world": "lobby", "pedestrians": 3, "sensor": "vlp16", "collision": "footprint", "max_steps": 77,
           "velocity_weight": 0.25, "progress_weight": 4.0, "cloud_history": 2, "history_stride": 3,
           "history_points": 128, "subgoals": 2.5, "stall_penalty": 0.3}
#: the fields that need a procedural world (and no pedestrians), checked on their own
PROCEDURAL = {"world": "proc:rooms:3", "new_world_every": 5}


def flag_fields() -> list[str]:
    return [f.name for f in dataclasses.fields(EnvSpec) if "help" in f.metadata]


def test_every_flag_field_is_covered_here_and_differs_from_its_default():
    assert sorted(flag_fields()) == sorted({**CHANGED, **PROCEDURAL})  # a new field with a help text: give it a value
    assert all(getattr(EnvSpec(), k) != v for k, v in {**CHANGED, **PROCEDURAL}.items())


def test_every_field_reaches_train_config_from_a_generated_flag_and_survives_config_toml(tmp_path):
    from bevnav.commands.train import add_arguments, config_from_args
    from bevnav.runs import read_config, write_config

    parser = argparse.ArgumentParser()
    add_arguments(parser)
    for changed in (CHANGED, PROCEDURAL):
        argv = [x for k, v in changed.items() for x in (f"--{k.replace('_', '-')}", str(v))]
        cfg = config_from_args(parser.parse_args(["--method", "sac-b", "--out", str(tmp_path), *argv]))
        assert {k: getattr(cfg.env, k) for k in changed} == changed
        write_config(cfg, tmp_path)
        saved = tomllib.loads((tmp_path / "config.toml").read_text())
        assert {k: saved["env"][k] for k in changed} == changed  # the task is the [env] table
        assert read_config(tmp_path) == cfg


def test_a_flag_not_given_leaves_the_recipe_value_and_a_bad_one_names_its_flag(capsys):
    from bevnav.cli import main
    from bevnav.commands.train import add_arguments, config_from_args

    parser = argparse.ArgumentParser()
    add_arguments(parser)
    tuned = config_from_args(parser.parse_args([]))
    assert (tuned.env.velocity_weight, tuned.env.progress_weight) == (0.5, 10.0)  # the default recipe's
    assert main(["train", "--history-points", "-1"]) == 2
    assert capsys.readouterr().err.strip() == "bevnav train: error: --history-points: must be >= 0, got -1"


def test_the_flags_choices_come_from_the_registries():
    from bevnav.cli import add_spec_arguments

    parser = argparse.ArgumentParser()
    add_spec_arguments(parser)
    acts = {a.dest: a for a in parser._actions}
    assert set(flag_fields()) <= set(acts)
    assert list(acts["sensor"].choices) == sorted(SENSORS)
    assert list(acts["collision"].choices) == list(COLLISION_MODELS)
    assert all(acts[k].default is None for k in flag_fields())  # "not given" stays visible


def test_the_env_poses_the_spec_it_was_given():
    from bevnav.envs import make_env, make_vec_env

    spec = EnvSpec("lobby", pedestrians=3, collision="footprint", max_steps=40, cloud_history=1, history_points=64)
    vec = make_vec_env(spec, num_envs=2, seed=0)
    assert vec.env_spec == spec and vec.world.num_pedestrians == 3
    assert vec.world.robot == COLLISION_MODELS["footprint"] and vec.core.max_steps == 40
    assert vec.reset(seed=0)[0]["points"].shape == (2, 1024 + 64, 3)
    one = make_env("lobby", pedestrians=3, max_steps=40)  # keywords change the default spec
    assert one.env_spec == EnvSpec("lobby", pedestrians=3, max_steps=40)
    with pytest.raises(BevnavError, match="env: unknown option 'pedestrian'"):
        make_env("square", pedestrian=2)
    with pytest.raises(BevnavError, match="pedestrians: must be >= 0, got -1"):
        EnvSpec(pedestrians=-1)


def test_configs_written_before_the_env_table_load_into_the_same_config():
    flat = {"method": "sac-b", "world": "lobby", "pedestrians": 5, "sensor": "vlp16", "max_steps": 300,
            "velocity_weight": 0.5, "cloud_history": 2}
    cfg = TrainConfig.from_dict(flat)
    assert cfg.env == EnvSpec("lobby", pedestrians=5, sensor="vlp16", max_steps=300, velocity_weight=0.5,
                              cloud_history=2)
    assert TrainConfig.from_dict(cfg.to_dict()) == cfg
    assert make_config("sac-b", world="lobby", pedestrians=5).env.pedestrians == 5  # flat keywords too
    with pytest.raises(BevnavError, match=r"config: unknown keys \['planet'\]"):
        TrainConfig.from_dict({**flat, "planet": "mars"})


def test_the_shipped_policy_s_flat_config_still_loads():
    from bevnav.pretrained import pretrained_path
    from bevnav.runs import open_policy

    policy = open_policy(pretrained_path())
    assert policy.env.sensor == "d435" and policy.env.world == "square"


def test_evaluation_keeps_the_policy_s_own_fields_and_resets_the_task_s():
    trained = EnvSpec("lobby", pedestrians=20, sensor="vlp16", collision="footprint", max_steps=900,
                      velocity_weight=0.5, progress_weight=10.0, cloud_history=3, history_stride=3)
    ev = trained.for_evaluation()
    assert (ev.world, ev.sensor, ev.collision, ev.cloud_history, ev.history_stride) == ("lobby", "vlp16", "footprint",
                                                                                       3, 3)
    assert (ev.pedestrians, ev.max_steps, ev.velocity_weight, ev.progress_weight) == (0, 500, 1.0, 1.0)
    assert trained.for_evaluation(world="square", pedestrians=5).pedestrians == 5
    assert set(SPEC_FIELDS) >= set(CHANGED)


#: a value other than the default for each flag of TrainConfig and SACConfig (bools: --no-NAME)
TRAIN_CHANGED = {"method": "sac-b", "steps": 1234, "seed": 7, "out": "runs/x", "preset": "paper", "device": "cpu",
                 "num_envs": 3, "warmup": 50, "updates_per_step": 0.75, "buffer_size": 5000, "eval_every": 999,
                 "eval_episodes": 3, "checkpoint_every": 777, "save_buffer": False, "keep_policies": False,
                 "log_every": 55, "threads": 1, "freeze_encoder_at": 2000, "frozen_updates_per_step": 2.0,
                 "frozen_batch_size": 64, "frozen_buffer_size": 50000, "init_from": "pretrained", "init_hold": 100}
SAC_CHANGED = {"k": 2, "aux_rows": 16, "n_step": 2, "pool": "max", "shift": 0.05, "lr_decay_every": 100,
               "bev_blocks": 3}


def test_the_run_and_learner_flags_are_generated_from_their_dataclasses_too():
    from bevnav.commands.train import add_arguments, config_from_args
    from bevnav.rl.sac import SACConfig

    def flags(cls):
        return sorted(f.name for f in dataclasses.fields(cls) if "help" in f.metadata)

    assert flags(TrainConfig) == sorted(TRAIN_CHANGED) and flags(SACConfig) == sorted(SAC_CHANGED)
    argv = []
    for k, v in {**TRAIN_CHANGED, **SAC_CHANGED}.items():
        argv += [f"--no-{k.replace('_', '-')}"] if v is False else [f"--{k.replace('_', '-')}", str(v)]
    parser = argparse.ArgumentParser()
    add_arguments(parser)
    cfg = config_from_args(parser.parse_args(argv))
    assert {k: getattr(cfg, k) for k in TRAIN_CHANGED} == TRAIN_CHANGED
    assert {k: getattr(cfg.sac, k) for k in SAC_CHANGED} == SAC_CHANGED
    assert all(getattr(TrainConfig(), k) != v for k, v in TRAIN_CHANGED.items())
