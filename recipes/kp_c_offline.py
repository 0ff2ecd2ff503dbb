"""KP-C, Diffusion Policy's 1-D U-Net with Emb-KAN stages at its core (paper Fig. 2), offline.

With no arguments: generates the Push-T scripted-expert demonstrations if missing, trains the
``cpu`` preset, evaluates the EMA policy on Diffusion Policy's 50 test seeds and prints a table.

    python recipes/kp_c_offline.py [env=KP/PushT-v0] [model.preset=paper] [train.steps=...]
    torchrun --nproc_per_node=2 recipes/kp_c_offline.py      # data-parallel (gloo on CPU)
    python recipes/kp_c_offline.py processes=2               # the same, ranks started here

Config: kan_policy/agents/training/configs/kp_c_offline.yaml (same as ``kan-policy train kp_c``).
"""

from kan_policy.agents.training.hydra_entry import hydra_main

main = hydra_main("kp_c_offline")

if __name__ == "__main__":
    main()
