# Trajectory Transformer (Janner, Li & Levine, NeurIPS 2021), optional baseline. Precedence and zoo keys: see tap.yml.
# Values: TT constructor arguments (sb3_tap/baselines/tt/tt.py) and TTPolicy's policy_kwargs.

default:
  policy: MlpPolicy
  n_timesteps: 100000
  batch_size: 256
  learning_rate: 6.0e-4
  termination_penalty: -100
  eval_freq: 0
  eval_episodes: 10
  n_envs: 10
  checkpoint_freq: 10000
  log_interval: 1000

profiles:
  cpu:
    default:
      n_timesteps: 3000
      checkpoint_freq: 500
      log_interval: 100
