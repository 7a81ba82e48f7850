from sb3_xddpg.ga.ga import GA
from sb3_xddpg.ga.policies import CnnPolicy, GAPolicy, MlpPolicy, MultiInputPolicy

__all__ = ["GA", "CnnPolicy", "GAPolicy", "MlpPolicy", "MultiInputPolicy"]
