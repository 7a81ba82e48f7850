from sb3_xddpg.aetd3.aetd3 import AETD3

__all__ = ["AETD3"]
