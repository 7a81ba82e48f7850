from sb3_xddpg.xddpg.xddpg import XDDPG

__all__ = ["XDDPG"]
