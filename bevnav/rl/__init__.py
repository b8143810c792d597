"""The learner: SAC with auxiliary losses, the methods of the paper's tables, the replay buffer."""

from bevnav.rl.methods import METHODS, method_config
from bevnav.rl.replay import ReplayBuffer
from bevnav.rl.sac import SACAgent, SACConfig

__all__ = ["METHODS", "ReplayBuffer", "SACAgent", "SACConfig", "method_config"]
