from sb3_ppodice.ppodice.buffers import DiceDictRolloutBuffer, DiceRolloutBuffer
from sb3_ppodice.ppodice.policies import CnnPolicy, MlpPolicy, MultiInputPolicy
from sb3_ppodice.ppodice.ppodice import PPODICE

__all__ = ["PPODICE", "CnnPolicy", "DiceDictRolloutBuffer", "DiceRolloutBuffer", "MlpPolicy", "MultiInputPolicy"]
