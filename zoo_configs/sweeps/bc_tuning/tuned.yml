# The first real use of sb3-tap optimize (issue 14): tune BC on hopper medium-replay with cheap trials, then check
# the tuned profile against the hand-set cpu profile at the cpu budget on fresh seeds (1-3; the search trained seed 0).
#
# 1. the search (20 trials of 25k updates, 5 evaluations of 10 episodes each; trial 0 is the cpu profile itself):
#
#   export MINARI_DATASETS_PATH=$PWD/../shared/datasets
#   sb3-tap optimize --algo bc --dataset sb3tap/hopper/medium-replay-v0 --profile cpu -n 25000 --n-evaluations 5 \
#       --objective-last 2 --n-trials 20 --n-startup-trials 5 --sampler tpe --pruner median --seed 0 \
#       --log-folder benchmarks/results
#
#   -> benchmarks/results/optimize/bc/sb3tap-hopper-medium-replay-v0/ (trials.md, best_profile.yml, conf/bc.yml, plots)
#
# 2. this file: the tuned profile (it extends cpu: 250k updates) with the search's conf folder, and cpu.yml beside it:
#
#   sb3-tap sweep zoo_configs/sweeps/bc_tuning/tuned.yml --jobs 2 \
#       --conf-dir benchmarks/results/optimize/bc/sb3tap-hopper-medium-replay-v0/conf
#   sb3-tap sweep zoo_configs/sweeps/bc_tuning/cpu.yml --jobs 2
name: bc_tuning_tuned
log_folder: benchmarks/results/sweeps/bc_tuning/tuned
profile: tuned
seeds: [1, 2, 3]
datasets:
  - sb3tap/hopper/medium-replay-v0
algos:
  bc: {}
