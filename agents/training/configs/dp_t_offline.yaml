# Training config of dp_t (and variants that train alike: agents/variants.py); every key
# is defined and type-checked by kan_policy/agents/training/config_schema.py.
defaults:
  - offline_schema
  - override hydra/job_logging: stdout
  - _self_

model:
  name: dp_t

optim:
  # TransformerForDiffusion on Push-T (Diffusion Policy): AdamW betas (0.9, 0.95), weight decay 0.1,
  # lr 1e-4 with 1,000 warm-up steps over 200k+ steps. At the cpu budget (4k steps of batch 256)
  # that lr left DP-T at score 0.16; lr 1e-3 with 200 warm-up steps learns (README, Results).
  # Pass optim.lr=1.0e-4 optim.warmup_steps=1000 for Diffusion Policy's values.
  lr: 1.0e-3
  betas: [0.9, 0.95]
  weight_decay: 1.0e-1
  warmup_steps: 200

hydra:
  output_subdir: null
  run:
    dir: .
