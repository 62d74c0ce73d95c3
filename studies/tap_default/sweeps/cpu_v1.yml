# Issue 36 ("a default that holds on data it was not tuned on"), arm "cpu_v1": the first cpu profile's values on today's code (cpu with all four of its changes undone: sequence length 24, dropout 0.1, a constant 2e-4, 5000 updates).
# One of the candidate locomotion defaults, on the three medium datasets (studies/tap_default/README.md has the plan).
#
#   MINARI_DATASETS_PATH=$PWD/../shared/datasets sb3-tap sweep studies/tap_default/sweeps/cpu_v1.yml --jobs 2
name: tap_default_cpu_v1
log_folder: studies/tap_default/results/cpu_v1
profile: cpu
seeds: [0]
datasets:  # ant first: the only medium dataset without a cpu_v1 run (the bf16 tables have hopper and halfcheetah)
  - sb3tap/ant/medium-v0
  - sb3tap/halfcheetah/medium-v0
  - sb3tap/hopper/medium-v0
algos:
  tap:
    params:
      n_timesteps: 5000
      sequence_length: 24
      learning_rate: 2.0e-4
      learning_rate_schedule: constant
      warmup: 0.0
      policy_kwargs: {dropout: 0.1}
