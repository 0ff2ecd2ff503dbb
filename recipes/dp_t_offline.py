"""DP-T, Diffusion Policy's TransformerForDiffusion (the KAN Policy transformer baseline), offline.

With no arguments: generates the Push-T scripted-expert demonstrations if missing, trains the
``cpu`` preset, evaluates the EMA policy on Diffusion Policy's 50 test seeds and prints a table.

    python recipes/dp_t_offline.py [env=KP/PushT-v0] [model.preset=paper] [train.steps=...]
    torchrun --nproc_per_node=2 recipes/dp_t_offline.py      # data-parallel (gloo on CPU)

Config: kan_policy/agents/training/configs/dp_t_offline.yaml (same as ``kan-policy train dp_t``).
"""

from kan_policy.agents.training.hydra_entry import hydra_main

main = hydra_main("dp_t_offline")

if __name__ == "__main__":
    main()
