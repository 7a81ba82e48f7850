from sb3_xddpg.xtd3.xtd3 import XTD3

__all__ = ["XTD3"]
