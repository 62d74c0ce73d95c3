# The issue's comparison table on a CPU budget: TAP (2 seeds) against IQL, CQL, TD3+BC and BC (1 seed each) on the
# shared D4RL-style Hopper and HalfCheetah datasets, every run with its algorithm's `cpu` profile (zoo_configs/*.yml).
#
#   export MINARI_DATASETS_PATH=$PWD/../shared/datasets
#   sb3-tap sweep zoo_configs/sweeps/cpu_hopper_halfcheetah.yml --jobs 2      # rerun the same command to resume
#   sb3-tap plot --sweep zoo_configs/sweeps/cpu_hopper_halfcheetah.yml
name: cpu_hopper_halfcheetah
# Run directories live under benchmarks/results so that finished runs (result.json, evaluations.npz, config.yml)
# are committed and a later session's sweep skips them; model zips and tensorboard events stay local (.gitignore).
log_folder: benchmarks/results/sweeps/cpu_hopper_halfcheetah
profile: cpu
seeds: [0]
datasets:
  - sb3tap/hopper/medium-v0
  - sb3tap/hopper/medium-replay-v0
  - [sb3tap/hopper/medium-v0, sb3tap/hopper/expert-v0]
  - sb3tap/hopper/expert-v0
  - sb3tap/halfcheetah/medium-v0
  - sb3tap/halfcheetah/medium-replay-v0
  - [sb3tap/halfcheetah/medium-v0, sb3tap/halfcheetah/expert-v0]
algos:
  tap:
    seeds: [0, 1]
    profile: cpu_v1   # the cpu profile these runs were trained with (tap.yml's cpu is now the score study's faster one)
  iql: {}
  cql: {}
  td3bc: {}
  bc: {}
