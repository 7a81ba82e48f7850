from sb3_xddpg.aeddpg import AEDDPG
from sb3_xddpg.aetd3 import AETD3
from sb3_xddpg.common.buffers import DictSplitReplayBuffer, SplitReplayBuffer
from sb3_xddpg.common.callbacks import EnvStepCallback
from sb3_xddpg.ga import GA
from sb3_xddpg.version import __version__
from sb3_xddpg.xddpg import XDDPG
from sb3_xddpg.xtd3 import XTD3

__all__ = [
    "AEDDPG",
    "AETD3",
    "GA",
    "XDDPG",
    "XTD3",
    "DictSplitReplayBuffer",
    "EnvStepCallback",
    "SplitReplayBuffer",
    "__version__",
]
