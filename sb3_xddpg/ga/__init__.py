from sb3_xddpg.ga.ga import GA
from sb3_xddpg.ga.policies import GAPolicy, MlpPolicy

__all__ = ["GA", "GAPolicy", "MlpPolicy"]
