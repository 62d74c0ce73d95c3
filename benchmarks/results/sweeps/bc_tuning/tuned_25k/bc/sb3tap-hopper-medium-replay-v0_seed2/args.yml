algo: bc
datasets:
- sb3tap/hopper/medium-replay-v0
env: sb3tap/hopper/medium-replay-v0
seed: 2
profile: tuned
tensorboard_log: null
eval_freq: null
eval_episodes: null
n_timesteps: null
params:
- n_timesteps:25000
- eval_freq:5000
log_folder: logs
run_dir: benchmarks/results/sweeps/bc_tuning/tuned_25k/bc/sb3tap-hopper-medium-replay-v0_seed2
resume: null
config_dir: benchmarks/results/optimize/bc/sb3tap-hopper-medium-replay-v0/conf
device: auto
threads: 1
verbose: 1
progress_bar: true
download: false
video_freq: null
