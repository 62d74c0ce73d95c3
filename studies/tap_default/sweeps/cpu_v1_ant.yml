# Issue 36, arm "cpu_v1" (sweeps/cpu_v1.yml's settings), its further seeds on ant medium: the one medium dataset where
# cpu_v1 had no run on the bf16 tables, so seed 0 (132.2, trained here) was its only evidence there.
# Same log folder as cpu_v1.yml: loeo.py reads every seed of it.
#
#   MINARI_DATASETS_PATH=$PWD/../shared/datasets sb3-tap sweep studies/tap_default/sweeps/cpu_v1_ant.yml   # resumes
name: tap_default_cpu_v1
log_folder: studies/tap_default/results/cpu_v1
profile: cpu
seeds: [1, 2]
datasets:
  - sb3tap/ant/medium-v0
algos:
  tap:
    params:
      n_timesteps: 5000
      sequence_length: 24
      learning_rate: 2.0e-4
      learning_rate_schedule: constant
      warmup: 0.0
      policy_kwargs: {dropout: 0.1}
