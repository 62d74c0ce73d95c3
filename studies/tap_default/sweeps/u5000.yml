# Issue 36 ("a default that holds on data it was not tuned on"), arm "u5000": cpu with cpu_v1's 5000 updates (against 10000; the prior from update 3000), the other three settings cpu's.
# One of the candidate locomotion defaults, on the three medium datasets (studies/tap_default/README.md has the plan).
#
#   MINARI_DATASETS_PATH=$PWD/../shared/datasets sb3-tap sweep studies/tap_default/sweeps/u5000.yml --jobs 2
name: tap_default_u5000
log_folder: studies/tap_default/results/u5000
profile: cpu
seeds: [0]
datasets:  # hopper last: the score study's bf16 hopper runs stand in for it (loeo.REUSED)
  - sb3tap/halfcheetah/medium-v0
  - sb3tap/ant/medium-v0
  - sb3tap/hopper/medium-v0
algos:
  tap:
    params:
      n_timesteps: 5000
