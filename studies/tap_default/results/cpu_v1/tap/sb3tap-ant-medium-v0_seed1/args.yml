algo: tap
datasets:
- sb3tap/ant/medium-v0
env: sb3tap/ant/medium-v0
seed: 1
profile: cpu
tensorboard_log: null
eval_freq: null
eval_episodes: null
n_timesteps: null
params:
- n_timesteps:5000
- sequence_length:24
- learning_rate:0.0002
- learning_rate_schedule:'constant'
- warmup:0.0
- policy_kwargs.dropout:0.1
log_folder: logs
run_dir: studies/tap_default/results/cpu_v1/tap/sb3tap-ant-medium-v0_seed1
resume: null
config_dir: null
device: auto
threads: 1
verbose: 1
progress_bar: true
download: false
video_freq: null
