policy: MlpPolicy
n_timesteps: 12000
eval_freq: 1200
eval_episodes: 10
n_envs: 10
eval_deterministic: true
env_wrapper: null
checkpoint_freq: 1200
log_interval: 200
batch_size: 256
learning_rate: 0.0003
actor_learning_rate: 0.0001
gamma: 0.99
tau: 0.005
ent_coef: auto
backup_entropy: false
min_q_weight: 5.0
n_actions: 10
importance_sampling: true
lagrange: true
policy_bc_steps: 480
policy_kwargs:
  net_arch:
  - 256
  - 256
target_action_gap: 5.0
mixed_precision: true
