# TAP (Jiang et al., "Efficient Planning in a Compact Latent Action Space", ICLR 2023).
#
# Keys: dataset ids, glob patterns on dataset ids, `default`, and `profiles`. Precedence, lowest first (keys merged,
# nested mappings such as policy_kwargs merged key by key):
#   default < glob patterns (less specific first) < exact ids < the chosen profile's default < its globs < its exact ids
#   < -params on the command line
# Values: TAP constructor arguments (sb3_tap/tap/tap.py), policy_kwargs of TAPPolicy (sb3_tap/tap/policies.py: the
# network sizes and the planning settings, horizon to planning_seed), and the zoo keys n_timesteps, policy, eval_freq,
# eval_episodes, n_envs, eval_deterministic, env_wrapper, checkpoint_freq, log_interval (sb3_tap/zoo/config.py).
# n_timesteps counts gradient updates of both stages together. On the command line a planning setting is a
# policy_kwargs entry too: -params policy_kwargs.beam_width:16.

# Gym-MuJoCo locomotion: the paper's defaults.
default: &locomotion
  policy: MlpPolicy
  # The reference trains each stage for 50 epochs of a 1M-step dataset at batch 512 (~100k updates per stage).
  n_timesteps: 200000
  prior_start: 0.5            # the prior trains on the frozen encoder's codes from this fraction of the run on
  batch_size: 512
  learning_rate: 2.0e-4
  sequence_length: 24         # T (the reference samples 25 steps; a multiple of latent_step here)
  latent_step: 3              # L
  gamma: 0.99                 # the discount of the values, and so of the planning objective
  termination_penalty: -100
  # Training options of the A/B study against the reference implementation (latentplan); the defaults, listed here,
  # keep this package's behaviour (see TAP's docstring for the reference's values):
  #   terminal_reward: add                 # add | set (reference: the terminal reward := termination_penalty)
  #   reward_stats: with_penalty           # with_penalty | without_penalty (reference: reward stats before the penalty)
  #   loss_weighting: group                # group | column (reference: one weighted mean over all s, a, r, V columns)
  #   learning_rate_schedule: constant     # constant | cosine (per stage: warm-up, cosine decay to 0.1 learning_rate)
  #   warmup: 0.0                          # cosine only: warm-up updates (int) or fraction of each stage (float)
  #   termination_oversampling: 1.0        # >= 1: weight of windows that reach a true termination
  #   flag_truncations: true               # false: no past-end flag (and no flag loss) after time-limit truncations
  #   value_critic: false                  # true (or {expectile: 0.7, updates: 2, batch_size: 256, learning_rate:
  #                                        # 3.0e-4}): also train an expectile value critic (IQL's V, Q) on transitions
  #   policy_kwargs.bootstrap: decoded     # decoded | critic (plan with that critic's V at the last decoded state)
  # The study's other options (measured as no gain or never measured) are deleted: reproducible at git tag
  # score-study-v1.
  policy_kwargs:
    n_layer: 4
    n_head: 4
    n_embd: 512
    code_dim: 512
    n_codes: 512              # K
    dropout: 0.1
    # planning (TAPPolicy's; set_planning changes them after training)
    horizon: 15               # H
    beam_width: 64            # B
    expansion: 4              # E
    ood_weight: 500.0         # alpha of the OOD penalty
    prob_threshold: 0.05      # beta
    planner: beam
  eval_freq: 50000
  eval_episodes: 10
  n_envs: 10                  # plans for the 10 evaluation envs are made in one batch
  checkpoint_freq: 10000
  log_interval: 1000

"*/hopper/*": *locomotion
"*/halfcheetah/*": *locomotion
"*/walker2d/*": *locomotion
"*/ant/*": *locomotion

# Adroit hand manipulation: no termination penalty, horizon 24, beam width 256, 3 layers of width 256.
"*/pen/*": &adroit
  n_timesteps: 40000          # the reference's 10 epochs (per stage) of a 1M-step dataset
  termination_penalty: null
  policy_kwargs:
    n_layer: 3
    n_embd: 256
    code_dim: 256
    horizon: 24
    beam_width: 256
  eval_freq: 10000
"*/door/*": *adroit
"*/hammer/*": *adroit
"*/relocate/*": *adroit

# AntMaze: a large codebook, a long discount, short windows and a beam of 2: the reference's antmaze_* entries
# (latentplan config/vqvae.py: K 8192, discount 0.998, termination_penalty None, subsampled_sequence_length 16, here
# 15, a multiple of latent_step 3; antmaze.sh plans with --beam_width 2 --n_expand 4). The reference also turns its
# state and reward normalisation off there (normalize, normalize_reward: False); this TAP always normalises.
"*/antmaze/*":
  termination_penalty: null
  gamma: 0.998
  sequence_length: 15
  policy_kwargs:
    n_codes: 8192
    beam_width: 2

# PointMaze (Minari's D4RL/pointmaze/*, this package's sb3tap/pointmaze/*, sb3_tap/collect/maze.py): no reference
# trains TAP on it (the paper's suites are locomotion, Adroit and AntMaze). It is AntMaze's task with a ball for the
# ant: a sparse reward (1 within 0.45 of the goal, else 0), the goal in the observation (observation + desired_goal,
# flattened as for AntMaze), and episodes that only the time limit ends (UMaze 300, Medium 600, Large 800 steps). The
# AntMaze settings whose reasons carry over:
# - termination_penalty null: no step of these datasets terminates (collected with continuing_task=True: a reached goal
#   draws a new one), nor of their evaluation env (continuing_task=True, reset_target=False: the goal stays where it
#   is and every step within 0.45 of it earns 1, until the time limit), so a penalty would never apply; null as
#   AntMaze's.
# - gamma 0.998: the reward comes only at the goal, up to hundreds of steps away (a 0.99 discount weighs a reward 300
#   steps ahead by 0.05, 0.998 by 0.55), as in AntMaze's 700-1000-step episodes.
# - beam_width 2 and sequence_length 15: AntMaze's planning and windows (the reference's, above; it gives no reason for
#   the narrow beam: our reading is the sparse return, under which most candidate plans predict the same value and a
#   wide beam has nothing to choose by, and that holds here as well).
# - n_codes stays at the default 512 (K, as locomotion): 8192 is the reference's choice for AntMaze's data (D4RL's
#   29-dim ant state, plus the goal, 8-dim actions, 1M steps); PointMaze's observation is 6-dim (position, velocity,
#   goal) with 2-dim actions, and its datasets here have 100k steps, so no reason for a 16x codebook carries over, and
#   no reference measured one there. At the cpu profile's budget (6000 VQ-VAE updates of 128 windows of 5 codes: 3.8M
#   code assignments) 8192 codes would get ~470 assignments each, 512 ~7500.
"*/pointmaze/*":
  termination_penalty: null
  gamma: 0.998
  sequence_length: 15
  policy_kwargs:
    beam_width: 2

profiles:
  # `cpu`: ~25-minute runs on 2 CPU cores (one torch thread per run, two runs at a time, evaluation included): width 128
  # x 3 layers, batch 128, 10000 updates in bf16 (55-60 minutes in float32, on a CPU without native bf16). It is the score study's `fast_cosine` arm
  # (studies/tap_score/results/tap_ablations/README.md, section 3): the first cpu profile's sizes (`cpu_v1`: 5000
  # updates, sequence_length 24, dropout 0.1, a constant 2e-4; the committed cpu sweep's TAP runs, the benchmark model
  # and the study's base arm were trained with it; it is kept at the tag score-study-v1) with sequence_length 15 (= H:
  # steps past the horizon train codes the planner never decodes), dropout 0 (at ~2 epochs there is nothing to
  # regularise) and a per-stage 5% warm-up and cosine decay of a 6e-4 peak, which buy ~2x the VQ-VAE updates per second
  # (~6 vs ~3.3) and so 10000 updates in cpu_v1's wall. Measured against cpu_v1, 3 seeds each: halfcheetah medium-replay
  # 53.7 +- 2.5 vs 40.1 +- 6.8, hopper medium-replay 34.3 +- 3.3 vs 38.5 +- 15.2, lower reconstruction errors on every
  # column; the rerun sweep (zoo_configs/sweeps/cpu_hopper_halfcheetah_ant.yml, 3 seeds, against cpu_v1's 2): hopper
  # medium-expert 80.2 vs 32.5, expert 91.3 (88.0 with its rule below) vs 56.2, halfcheetah medium-expert 89.1 vs 51.9,
  # medium 58.8 vs 54.2; hopper medium 40.9 vs 58.3 (cpu_v1 with a third seed: 82.7, 52.6, 39.5), +17.3 +- 17.5 seed by
  # seed, within the seeds' spread (study README, sections 4-7).
  # Chosen against cpu_v1 by leave-one-environment-out (issue 36; studies/tap_default/results/table.md, `python
  # studies/tap_default/loeo.py`): on the 6 locomotion datasets where both have runs of their settings it picks cpu
  # all three ways (regret 0 on hopper and halfcheetah, 19.6 on ant, where cpu_v1's two seeds score 132.2 and 94.8
  # against cpu's 93.9 +- 7.7), mean 69.1 vs 58.7. On
  # the medium datasets alone it would pick cpu_v1 all three ways: cpu's known weakness is single-policy medium data,
  # where the peaked prior and its OOD penalty can pin the plans to the data (hopper medium: 2 of 4 seeds at the data's
  # 36.2; `sb3-tap evaluate` flags such a run).
  cpu:
    default:
      n_timesteps: 10000      # the prior trains from update 6000 (prior_start 0.6)
      prior_start: 0.6
      batch_size: 128
      sequence_length: 15
      learning_rate: 6.0e-4
      learning_rate_schedule: cosine
      warmup: 0.05
      mixed_precision: true   # bf16 autocast: 1.52x faster training (mixed_precision.md), bf16 weight copies for planning
                              # (float32 on CPUs without native bf16, where bf16 is ~9x slower: common/precision.py)
      policy_kwargs:
        n_layer: 3
        n_head: 4
        n_embd: 128
        code_dim: 128
        dropout: 0.0
        horizon: 15
        beam_width: 64
        expansion: 4
      eval_freq: 0            # planning is the expensive part: evaluate once, at the end of training
      eval_episodes: 10
      n_envs: 10
      checkpoint_freq: 500
      log_interval: 100
    # Adroit keeps its 24-step horizon (which the generic settings above would override), and the windows must cover it.
    # Its budget, measured (benchmarks/run_time.py, benchmarks/results/run_time.md; AMD EPYC without native bf16, so
    # float32): a pen run of these settings predicts 86.7 minutes at load 3 on 2 cores (VQ-VAE 1.48 updates/s, prior
    # 6.73, 2.7 s per planning step of 10 envs), about 58 on a core of its own; the sweep's two pen runs took 6337 s
    # (load 3-5) and 4492 s for 8500 updates (load 3-4). That is over the 45-minute cpu budget on this CPU (hopper's
    # ~23-minute runs were measured on a CPU with native bf16). 7000 updates would predict ~42 minutes; the profile
    # keeps 10000 until a score A/B on pen says what the cut costs (the cpu_adroit sweep runs with 10000).
    "*/pen/*": &cpu_adroit
      sequence_length: 24
      policy_kwargs:
        horizon: 24
    "*/door/*": *cpu_adroit
    "*/hammer/*": *cpu_adroit
    "*/relocate/*": *cpu_adroit
    # The mazes keep their beam of 2 (AntMaze's K 8192 and both mazes' discount 0.998 and windows of 15 are not
    # overridden here). The budget is cpu's 10000 updates, measured on PointMaze UMaze (`python benchmarks/run_time.py
    # --dataset sb3tap/pointmaze/umaze-v0 --profile cpu`, benchmarks/results/run_time.md; float32 AMD EPYC at load 2.8):
    # VQ-VAE 1.99 updates/s, prior 9.61, 0.09 s per planning step of 10 envs, so 57.7 minutes at that load (hopper
    # medium's 61.5 at load 3 in the same table; its sweep run took 54 min): as long as a locomotion run, planning with
    # a beam of 2 under a minute.
    "*/antmaze/*": &cpu_maze
      policy_kwargs:
        beam_width: 2
    "*/pointmaze/*": *cpu_maze
    # The OOD rule, chosen per dataset by measurement on this profile's own models (planning A/B on env seeds 0-9,
    # other episodes than the sweep's; studies/tap_score/results/tap_ablations/cpu_profile_planning/table.md): the
    # reference's horizon rule gains +18.1 +- 2.5 on hopper medium-replay (3 models x 10 episodes, every model gains) but
    # loses on hopper expert (-36.6 +- 11.7), hopper medium-expert (-17.9 +- 24.4), Ant medium (-81.6 +- 3.1) and
    # halfcheetah medium-replay (-3.7 +- 1.7, 30 pairs); elsewhere the package's cumulative rule stays. On the sweep's own
    # episodes (`sb3-tap sweep ... --replan`) hopper medium-replay went from 34.3 +- 3.3 to 53.8 +- 8.8 (3 seeds).
    "*/hopper/medium-replay-*":
      tuned_on_its_own_evaluation: "the OOD rule, by a planning A/B on this dataset's own models (studies/tap_score/results/tap_ablations/cpu_profile_planning/table.md)"
      policy_kwargs:
        ood_threshold: horizon
    # Hopper expert's 66 terminations in 200k steps: windows that reach one drawn 5x as often, and no past-end flag after
    # time-limit truncations (study README, section 6: the `cpu_terminations` arm, 5 seeds each; +13.5 +- 4.6 over 80
    # harness pairs on env seeds 0-19, +8.0 +- 4.2 over 50 pairs on the sweep's own episodes; before it, the model
    # predicted +32.5 in the 20 steps before a fall that collected -50). Not measured on the other hopper datasets.
    "*/hopper/expert-*":
      tuned_on_its_own_evaluation: "the termination rule, by a training A/B on this dataset (studies/tap_score/README.md, section 6)"
      termination_oversampling: 5.0
      flag_truncations: false
    # The glob above also matches medium-expert (expert is one of its two datasets): that keeps TAP's defaults, since the
    # rule is measured on expert alone.
    "*/hopper/medium-*+*/hopper/expert-*":
      tuned_on_its_own_evaluation: null
      termination_oversampling: 1.0
      flag_truncations: true

  # `sb3-tap quickstart`: a few minutes on a low-dimensional task (InvertedPendulum): the first cpu profile (cpu_v1, see
  # cpu above) shrunk, with its training settings (a constant 2e-4, dropout 0.1); every domain plans 9 steps with a beam
  # of 16 here. It trains on the quickstart's medium-replay dataset (sb3_tap/zoo/quickstart.py). 3000 updates: over 3
  # dataset draws x 5 seeds every cell scored above its dataset by more than 2 s.e.; with 1500, 1 of the first 4 cells
  # scored below it (8.0 against 16.0), and on the medium dataset 13 of 15 cells were not above theirs
  # (benchmarks/results/quickstart_robustness/table.md, `benchmarks/quickstart_robustness.py --train-on medium-replay
  # -params n_timesteps:3000`).
  quickstart:
    default:
      n_timesteps: 3000
      prior_start: 0.6
      batch_size: 64
      sequence_length: 12
      mixed_precision: true
      policy_kwargs:
        n_layer: 2
        n_head: 4
        n_embd: 64
        code_dim: 64
        n_codes: 64
        dropout: 0.1
        horizon: 9
        beam_width: 16
        expansion: 4
      eval_freq: 0
      eval_episodes: 10
      n_envs: 10
      checkpoint_freq: 500
      log_interval: 100

# sb3-tap optimize --algo tap: the distributions of the searched hyper-parameters (zoo_configs/README.md). The base values
# (and so the cpu profile's) lie inside, so a new study's trial 0 is the hand-set configuration. The training options
# are those the score study (studies/tap_score/README.md) found to matter at CPU budgets; the planning
# strengths are searched around the paper's (alpha 500, beta 0.05). sequence_length is left out: it must cover the
# horizon, which differs between domains (15 for locomotion, 24 for Adroit): set it with -params per dataset.
search_space:
  learning_rate: {log_uniform: [1.0e-4, 1.5e-3]}
  learning_rate_schedule: {choice: [constant, cosine]}
  batch_size: {choice: [64, 128, 256]}
  prior_start: {uniform: [0.4, 0.8]}
  policy_kwargs.dropout: {choice: [0.0, 0.1]}
  policy_kwargs.ood_weight: {log_uniform: [100.0, 2000.0]}
  policy_kwargs.prob_threshold: {log_uniform: [0.01, 0.2]}
