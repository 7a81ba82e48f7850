from sb3_xddpg.aeddpg import AEDDPG
from sb3_xddpg.common.buffers import DictSplitReplayBuffer, SplitReplayBuffer
from sb3_xddpg.common.callbacks import EnvStepCallback
from sb3_xddpg.ga import GA
from sb3_xddpg.version import __version__
from sb3_xddpg.xddpg import XDDPG

__all__ = ["AEDDPG", "GA", "XDDPG", "DictSplitReplayBuffer", "EnvStepCallback", "SplitReplayBuffer", "__version__"]
