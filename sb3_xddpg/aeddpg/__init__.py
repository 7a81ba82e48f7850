from sb3_xddpg.aeddpg.aeddpg import AEDDPG

__all__ = ["AEDDPG"]
