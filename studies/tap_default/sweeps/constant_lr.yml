# Issue 36 ("a default that holds on data it was not tuned on"), arm "constant_lr": cpu with cpu_v1's constant 2e-4 (against a cosine 6e-4 with 5% warm-up), the other three settings cpu's.
# One of the candidate locomotion defaults, on the three medium datasets (studies/tap_default/README.md has the plan).
#
#   MINARI_DATASETS_PATH=$PWD/../shared/datasets sb3-tap sweep studies/tap_default/sweeps/constant_lr.yml --jobs 2
name: tap_default_constant_lr
log_folder: studies/tap_default/results/constant_lr
profile: cpu
seeds: [0]
datasets:  # hopper last: the score study's bf16 hopper runs stand in for it (loeo.REUSED)
  - sb3tap/halfcheetah/medium-v0
  - sb3tap/ant/medium-v0
  - sb3tap/hopper/medium-v0
algos:
  tap:
    params:
      learning_rate: 2.0e-4
      learning_rate_schedule: constant
      warmup: 0.0
