from sb3_ppodice.reinforce.reinforce import REINFORCE, episode_returns, reinforce_loss

__all__ = ["REINFORCE", "episode_returns", "reinforce_loss"]
