default:
  policy: MlpPolicy
  n_timesteps: 1000000
  batch_size: 256
  learning_rate: 0.001
  policy_kwargs:
    net_arch:
    - 256
    - 256
  eval_freq: 5000
  eval_episodes: 10
  n_envs: 10
  checkpoint_freq: 50000
  log_interval: 5000
profiles:
  cpu:
    default:
      n_timesteps: 250000
      eval_freq: 25000
      checkpoint_freq: 25000
      log_interval: 5000
  tuned:
    extends: cpu
    default:
      learning_rate: 0.0002972680187540301
      batch_size: 64
      policy_kwargs:
        net_arch:
        - 512
        - 512
resources:
  num_cpus: 1
  num_gpus: 0
  cuda:
    num_gpus: 1
search_space:
  learning_rate:
    log_uniform:
    - 0.0001
    - 0.003
  batch_size:
    choice:
    - 64
    - 128
    - 256
    - 512
  policy_kwargs.net_arch:
    choice:
    - - 256
      - 256
    - - 256
      - 256
      - 256
    - - 512
      - 512
