# Training config of dp_c (and variants that train alike: agents/variants.py); every key
# is defined and type-checked by kan_policy/agents/training/config_schema.py.
defaults:
  - offline_schema
  - override hydra/job_logging: stdout
  - _self_

model:
  name: dp_c

optim:
  # ConditionalUnet1D (Diffusion Policy): AdamW betas (0.95, 0.999), weight decay 1e-6, lr 1e-4
  # over 200k+ steps of batch 256. At the cpu budget (4k steps of batch 256, x0 prediction) lr 1e-3
  # learns faster; pass optim.lr=1.0e-4 for Diffusion Policy's value.
  lr: 1.0e-3
  betas: [0.95, 0.999]
  weight_decay: 1.0e-6
  warmup_steps: 500

hydra:
  output_subdir: null
  run:
    dir: .
