"""The underwater world: a batched TorchRL multi-AUV tracking environment, gymnasium and PettingZoo
views, its frames (``render``) and a scripted expert.

Nothing here imports ``sdamarl``: any TorchRL code can use the world.
"""

from envs.assignment import ASSIGNMENTS, asma_assignment, balanced_assignment, resolve_assignment
from envs.auv_tracking import AUVTrackingEnv
from envs.config import SCENARIOS, WorldConfig, build_world_config
from envs.expert import PursuitExpert
from envs.gym_vector import AUVTrackingGymEnv, AUVTrackingVectorEnv
from envs.pettingzoo_view import AUVTrackingParallelEnv
from envs.sonar import SonarModel

__all__ = [
    "ASSIGNMENTS",
    "SCENARIOS",
    "AUVTrackingEnv",
    "AUVTrackingGymEnv",
    "AUVTrackingParallelEnv",
    "AUVTrackingVectorEnv",
    "PursuitExpert",
    "SonarModel",
    "WorldConfig",
    "asma_assignment",
    "balanced_assignment",
    "build_world_config",
    "resolve_assignment",
]
