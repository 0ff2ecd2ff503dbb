# Config of recipes/bet_offline.py and kan-policy train bet|bet_groupkan; every key is defined
# (and type-checked) by kan_policy/agents/training/config_schema.py.
defaults:
  - offline_schema
  - override hydra/job_logging: stdout
  - _self_

model:
  name: bet

policy:
  # Diffusion Policy's BET low-dim workspace: a 3-step sequence, 3 observations, 1 executed action.
  horizon: 3
  n_obs_steps: 3
  n_action_steps: 1

optim:
  # MinGPT's optimizer in Diffusion Policy's BET: AdamW lr 1e-4, betas (0.9, 0.95), weight decay
  # 0.1, gradient clip 1.0, 500 warm-up steps. At the cpu budget (4k steps of batch 256) lr 1e-3
  # learns faster; pass optim.lr=1.0e-4 for Diffusion Policy's value.
  lr: 1.0e-3
  betas: [0.9, 0.95]
  weight_decay: 1.0e-1
  warmup_steps: 500
  clip_norm: 1.0

train:
  ema_max_decay: 0.0  # BET uses no EMA: decay 0 makes the snapshots the trained weights
  # Set here, so a task's batch default (Push-T's 512) does not replace it: Table II (README) is
  # measured at 256.
  batch_size: 256

hydra:
  output_subdir: null
  run:
    dir: .
