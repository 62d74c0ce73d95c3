policy: MlpPolicy
n_timesteps: 45000
eval_freq: 5000
eval_episodes: 10
n_envs: 10
eval_deterministic: true
env_wrapper: null
checkpoint_freq: 5000
log_interval: 1000
batch_size: 256
learning_rate: 0.0003
actor_lr_schedule: cosine
gamma: 0.99
tau: 0.005
expectile: 0.7
temperature: 0.5
max_weight: 100.0
reward_scaling: null
policy_kwargs:
  net_arch:
  - 256
  - 256
  actor_dropout: 0.1
