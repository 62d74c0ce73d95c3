algo: iql
datasets:
- sb3tap/hopper/medium-replay-v0
env: sb3tap/hopper/medium-replay-v0
seed: 0
profile: cpu
tensorboard_log: null
eval_freq: null
eval_episodes: null
n_timesteps: null
params:
- n_timesteps:100000
- eval_freq:10000
- eval_episodes:10
log_folder: logs
run_dir: benchmarks/results/sweeps/cpu_hopper_medium_replay_100k/iql/sb3tap-hopper-medium-replay-v0_seed0
resume: null
config_dir: null
device: auto
threads: 1
verbose: 1
progress_bar: false
