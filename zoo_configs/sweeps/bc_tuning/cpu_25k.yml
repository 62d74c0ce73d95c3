# The BC tuning check at the search's own budget (25k updates, an evaluation every 5k, the trials' settings): the cpu
# arm on fresh seeds 1-3, beside cpu.yml's check at the cpu budget (250k). See tuned.yml for the search.
#
#   MINARI_DATASETS_PATH=$PWD/../shared/datasets sb3-tap sweep zoo_configs/sweeps/bc_tuning/cpu_25k.yml --jobs 2
name: bc_tuning_cpu_25k
log_folder: benchmarks/results/sweeps/bc_tuning/cpu_25k
profile: cpu
seeds: [1, 2, 3]
params: {n_timesteps: 25000, eval_freq: 5000}
datasets:
  - sb3tap/hopper/medium-replay-v0
algos:
  bc: {}
