# TAP training A/B (issue: TAP's score), the cpu profile's base arm, further seeds: the profile unchanged. Its seeds
# 0-2 are the rerun sweep's TAP runs (zoo_configs/sweeps/cpu_hopper_halfcheetah_ant.yml: the same profile and
# evaluation); this file trains seeds 3 and 4 on hopper expert, against cpu_terminations' seeds 3 and 4 (in seed
# order, so a part that stops early is still paired). benchmarks/tap_training_ab.py reads both into the arm "base".
#
#   MINARI_DATASETS_PATH=$PWD/../shared/datasets sb3-tap sweep zoo_configs/sweeps/tap_training_ab/cpu_base.yml --jobs 2
name: tap_training_ab_cpu_base
log_folder: benchmarks/results/tap_ablations/training/cpu_base
profile: cpu
seeds: [3, 4]
datasets:
  - sb3tap/hopper/expert-v0
algos:
  tap: {}
