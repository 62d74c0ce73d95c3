algo: cql
datasets:
- sb3tap/hopper/medium-replay-v0
env: sb3tap/hopper/medium-replay-v0
seed: 0
profile: cpu
tensorboard_log: null
eval_freq: 10000
eval_episodes: 10
n_timesteps: 40000
params:
- min_q_weight:5.0
log_folder: logs
run_dir: benchmarks/results/cql_diagnostics/alpha5
resume: null
config_dir: null
device: auto
threads: 1
verbose: 1
progress_bar: false
