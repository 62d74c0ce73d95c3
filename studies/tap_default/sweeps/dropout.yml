# Issue 36 ("a default that holds on data it was not tuned on"), arm "dropout": cpu with cpu_v1's dropout 0.1 (against 0), the other three settings cpu's.
# One of the candidate locomotion defaults, on the three medium datasets (studies/tap_default/README.md has the plan).
#
#   MINARI_DATASETS_PATH=$PWD/../shared/datasets sb3-tap sweep studies/tap_default/sweeps/dropout.yml --jobs 2
name: tap_default_dropout
log_folder: studies/tap_default/results/dropout
profile: cpu
seeds: [0]
datasets:  # hopper last: the score study's bf16 hopper runs stand in for it (loeo.REUSED)
  - sb3tap/halfcheetah/medium-v0
  - sb3tap/ant/medium-v0
  - sb3tap/hopper/medium-v0
algos:
  tap:
    params:
      policy_kwargs: {dropout: 0.1}
