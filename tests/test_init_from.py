"""Fine-tuning (``bevnav train --init-from POLICY``): the run starts from the policy's encoder and
actor, its fresh critic trains alone for ``init_hold`` env steps, and a policy of another shape
is a one-line error naming the setting."""

import dataclasses

import pytest
import torch

from bevnav.rl.sac import SACAgent
from bevnav.init_from import init_from_policy, learned_on_differences
from bevnav.runs import CheckpointError, export_policy, load_policy
from bevnav.pretrained import pretrained_path
from bevnav.train import TrainLoop
from tests.tiny import tiny_goal_ahead_config


def _params(module: torch.nn.Module) -> dict:
    return {k: v.detach().clone() for k, v in module.state_dict().items()}


def _same(a: dict, b: dict) -> bool:
    return a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


@pytest.fixture
def policy(tmp_path):
    """A policy file of the tiny sac-b agent, its weights unlike a fresh agent's of seed 0."""
    cfg = tiny_goal_ahead_config(tmp_path / "source")
    torch.manual_seed(123)
    agent = SACAgent(cfg.sac)
    export_policy(tmp_path / "policy.pt", agent, cfg, step=4000)
    return tmp_path / "policy.pt", agent


def _loop(tmp_path, name, policy_path, **kw):
    cfg = dataclasses.replace(tiny_goal_ahead_config(tmp_path / name, steps=800), init_from=str(policy_path), **kw)
    (tmp_path / name).mkdir()
    return TrainLoop(cfg, tmp_path / name, resume=False, progress=False)


def test_a_run_starts_from_the_policy_and_its_critic_trains_alone_while_held(tmp_path, policy):
    path, source = policy
    loop = _loop(tmp_path, "held", path, init_hold=10**6)
    assert _same(_params(loop.agent.actor), _params(source.actor))
    assert _same(_params(loop.agent.encoder), _params(source.encoder))
    assert _same(_params(loop.agent.encoder_target), _params(source.encoder))
    critic0 = _params(loop.agent.critic)
    loop.run()
    assert loop.updates > 100
    assert _same(_params(loop.agent.actor), _params(source.actor))  # held: the actor never stepped
    assert not _same(_params(loop.agent.critic), critic0)

    free = _loop(tmp_path, "free", path, init_hold=0)
    free.run()
    assert not _same(_params(free.agent.actor), _params(source.actor))


def test_a_policy_of_another_shape_is_a_one_line_error_naming_the_setting(tmp_path, policy):
    path, _ = policy
    cfg = tiny_goal_ahead_config(tmp_path / "wide")
    cfg = dataclasses.replace(cfg, init_from=str(path), sac=dataclasses.replace(cfg.sac, hidden_dim=128))
    with pytest.raises(CheckpointError, match=r"hidden_dim 64 \(this run 128\)") as err:
        init_from_policy(SACAgent(cfg.sac), cfg)
    assert "\n" not in str(err.value) and str(path) in str(err.value)
    cfg = dataclasses.replace(cfg, init_from=str(tmp_path / "nothing.pt"))
    with pytest.raises(CheckpointError, match="no such checkpoint"):
        init_from_policy(SACAgent(cfg.sac), cfg)


def test_pretrained_names_the_shipped_policy():
    agent, cfg = load_policy(pretrained_path())
    fresh = SACAgent(cfg.sac)
    assert init_from_policy(fresh, dataclasses.replace(cfg, init_from="pretrained")) == pretrained_path()
    assert _same(_params(fresh.actor), _params(agent.actor))


def test_a_run_that_sees_otherwise_than_its_policy_is_told_how():
    _, cfg = load_policy(pretrained_path())
    same = dataclasses.replace(cfg, init_from="pretrained")
    assert learned_on_differences(same) == []
    unused = dataclasses.replace(same, env=same.env.replace(history_stride=3, history_points=256))
    assert learned_on_differences(unused) == []  # no past clouds on either side: how they would be kept is moot
    other = dataclasses.replace(unused, env=unused.env.replace(cloud_history=3))
    assert learned_on_differences(other) == ["cloud_history 3 (the policy's 0)", "history_stride 3 (the policy's 1)",
                                         "history_points 256 (the policy's 0)"]
