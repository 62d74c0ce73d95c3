algo: bc
datasets:
- sb3tap/hopper/medium-replay-v0
env: sb3tap/hopper/medium-replay-v0
seed: 0
profile: cpu
tensorboard_log: null
eval_freq: 5000
eval_episodes: 10
n_timesteps: 25000
params:
- learning_rate:0.0003878773990220734
- batch_size:256
- policy_kwargs.net_arch:[256, 256, 256]
log_folder: logs
run_dir: benchmarks/results/optimize/bc/sb3tap-hopper-medium-replay-v0/trials/bc-sb3tap-hopper-medium-replay-v0/trial_0015
resume: null
config_dir: null
device: auto
threads: 1
verbose: 0
progress_bar: false
download: false
video_freq: null
