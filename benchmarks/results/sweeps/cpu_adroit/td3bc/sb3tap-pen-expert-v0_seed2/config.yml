policy: MlpPolicy
n_timesteps: 80000
eval_freq: 8000
eval_episodes: 10
n_envs: 10
eval_deterministic: true
env_wrapper: null
checkpoint_freq: 8000
log_interval: 2000
batch_size: 256
learning_rate: 0.0003
gamma: 0.99
tau: 0.005
alpha: 2.5
policy_noise: 0.2
noise_clip: 0.5
policy_delay: 2
policy_kwargs:
  net_arch:
  - 256
  - 256
