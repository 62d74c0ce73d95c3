policy: MlpPolicy
n_timesteps: 25000
eval_freq: 5000
eval_episodes: 10
n_envs: 10
eval_deterministic: true
env_wrapper: null
checkpoint_freq: 25000
log_interval: 5000
batch_size: 64
learning_rate: 0.0002972680187540301
policy_kwargs:
  net_arch:
  - 512
  - 512
