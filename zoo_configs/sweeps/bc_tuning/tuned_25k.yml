# The BC tuning check at the search's own budget (25k updates, an evaluation every 5k, the trials' settings): the tuned
# arm on fresh seeds 1-3, beside tuned.yml's check at the cpu budget (250k). See tuned.yml for the search.
#
#   MINARI_DATASETS_PATH=$PWD/../shared/datasets sb3-tap sweep zoo_configs/sweeps/bc_tuning/tuned_25k.yml --jobs 2 \
#       --conf-dir benchmarks/results/optimize/bc/sb3tap-hopper-medium-replay-v0/conf
name: bc_tuning_tuned_25k
log_folder: benchmarks/results/sweeps/bc_tuning/tuned_25k
profile: tuned
seeds: [1, 2, 3]
params: {n_timesteps: 25000, eval_freq: 5000}
datasets:
  - sb3tap/hopper/medium-replay-v0
algos:
  bc: {}
