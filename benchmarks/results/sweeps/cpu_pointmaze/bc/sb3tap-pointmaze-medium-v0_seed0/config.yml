policy: MlpPolicy
n_timesteps: 250000
eval_freq: 25000
eval_episodes: 10
n_envs: 10
eval_deterministic: true
env_wrapper: null
checkpoint_freq: 25000
log_interval: 5000
batch_size: 256
learning_rate: 0.001
policy_kwargs:
  net_arch:
  - 256
  - 256
