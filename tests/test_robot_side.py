"""The robot side stands alone: deploying a policy imports neither the simulator (its numba
world kernels), the envs, gymnasium, nor the training loop and evaluation."""

import json
import subprocess
import sys

HEAVY = ("bevnav.sim", "bevnav.envs", "bevnav.train", "bevnav.evaluate", "bevnav.reproduce", "gymnasium")

PROBE = """
import json, sys
import numpy as np
import bevnav, bevnav.deploy, bevnav.robot
import argparse
from bevnav.deploy.cloud import prepare_cloud
from bevnav.deploy.policy import TorchPolicy
from bevnav.pretrained import pretrained_path
import bevnav.commands.ros_node, bevnav.ros.node

parser = argparse.ArgumentParser()
bevnav.commands.ros_node.add_arguments(parser)
parser.parse_args(["--scripted"])  # `bevnav ros-node`'s options

rng = np.random.default_rng(0)
cloud = prepare_cloud(rng.uniform(-3, 3, (5000, 3)), np.eye(4), rng)  # a lidar-like cloud, base_link
policy = TorchPolicy(pretrained_path())
action = policy(cloud, np.array([3.0, 0.2], np.float32), np.zeros(2, np.float32))
heavy = sorted({m.split(".")[0] if m.startswith("gymnasium") else ".".join(m.split(".")[:2])
                for m in sys.modules if m.startswith(%r)})
print(json.dumps({"heavy": heavy, "action": [float(a) for a in action], "cloud": list(cloud.shape)}))
""" % (HEAVY,)


def test_a_pretrained_policy_drives_from_a_cloud_without_the_simulator_or_gymnasium():
    out = subprocess.run([sys.executable, "-c", PROBE], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]
    result = json.loads(out.stdout.strip().splitlines()[-1])
    assert result["heavy"] == [], result["heavy"]
    assert result["cloud"] == [1024, 3] and all(-1.0 <= a <= 1.0 for a in result["action"])


def test_import_bevnav_is_lazy_and_make_env_still_works():
    code = ("import sys, bevnav; lazy = 'bevnav.envs' not in sys.modules and 'gymnasium' not in sys.modules; "
            "env = bevnav.make_env('square', seed=0); print(lazy, type(env).__name__)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.split() == ["True", "NavEnv"]
