# sb3-tap optimize, study bc-sb3tap-hopper-medium-replay-v0: best of 21 finished trials is trial 19 (objective 33.52; n_timesteps 25000, eval_freq 5000, eval_episodes 10).
# Paste under profiles: of zoo_configs/bc.yml, or train it with
#   sb3-tap train --algo bc --dataset sb3tap/hopper/medium-replay-v0 --conf-dir benchmarks/results/optimize/bc/sb3tap-hopper-medium-replay-v0/conf --profile tuned
tuned:
  extends: cpu
  default:
    learning_rate: 0.0002972680187540301
    batch_size: 64
    policy_kwargs:
      net_arch:
      - 512
      - 512
