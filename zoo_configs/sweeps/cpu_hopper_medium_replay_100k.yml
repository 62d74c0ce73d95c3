# The baselines issue's open question on a longer CPU budget: are IQL and CQL above BC on hopper medium-replay once
# they train for 100k updates (the cpu profiles stop at 12k-45k)? Every run: the algorithm's `cpu` profile with
# n_timesteps raised to 100k and an evaluation (10 episodes) every 10k updates, so the table comes with learning curves.
#
#   export MINARI_DATASETS_PATH=$PWD/../shared/datasets
#   sb3-tap sweep zoo_configs/sweeps/cpu_hopper_medium_replay_100k.yml --jobs 2    # rerun the same command to resume
#   sb3-tap plot --sweep zoo_configs/sweeps/cpu_hopper_medium_replay_100k.yml
name: cpu_hopper_medium_replay_100k
log_folder: benchmarks/results/sweeps/cpu_hopper_medium_replay_100k
profile: cpu
seeds: [0]
params: {n_timesteps: 100000, eval_freq: 10000, eval_episodes: 10}
datasets:
  - sb3tap/hopper/medium-replay-v0
algos:
  cql: {}
  iql: {seeds: [0, 1]}
  bc: {seeds: [0, 1, 2]}
