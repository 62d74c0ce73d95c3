# The hand-set arm of the BC tuning check (see tuned.yml beside this file for the search and both commands): BC's cpu
# profile on hopper medium-replay, the same seeds and evaluation as the tuned arm.
#
#   MINARI_DATASETS_PATH=$PWD/../shared/datasets sb3-tap sweep zoo_configs/sweeps/bc_tuning/cpu.yml --jobs 2
name: bc_tuning_cpu
log_folder: benchmarks/results/sweeps/bc_tuning/cpu
profile: cpu
seeds: [1, 2, 3]
datasets:
  - sb3tap/hopper/medium-replay-v0
algos:
  bc: {}
