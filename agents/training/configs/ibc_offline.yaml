# Config of recipes/ibc_offline.py and kan-policy train ibc|ibc_groupkan; every key is defined
# (and type-checked) by kan_policy/agents/training/config_schema.py.
defaults:
  - offline_schema
  - override hydra/job_logging: stdout
  - _self_

model:
  name: ibc

policy:
  # Diffusion Policy's IBC-DFO low-dim workspace: 2 observations, 1 executed action (H = To-1+Ta).
  horizon: 2
  n_obs_steps: 2
  n_action_steps: 1

optim:
  # Diffusion Policy's IBC: AdamW lr 1e-4, betas (0.95, 0.999), weight decay 1e-6, 500 warm-up
  # steps. At the cpu budget (4k steps of batch 256) lr 1e-3 learns faster; pass
  # optim.lr=1.0e-4 for Diffusion Policy's value.
  lr: 1.0e-3
  betas: [0.95, 0.999]
  weight_decay: 1.0e-6
  warmup_steps: 500

train:
  ema_max_decay: 0.0  # IBC uses no EMA: decay 0 makes the snapshots the trained weights
  # Set here, so a task's batch default (Push-T's 512) does not replace it: Table II (README) is
  # measured at 256, and an IBC step's cost grows with the batch times its negatives.
  batch_size: 256

hydra:
  output_subdir: null
  run:
    dir: .
