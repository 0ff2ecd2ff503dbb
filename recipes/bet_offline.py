"""BET (Behavior Transformers) and BET+Group-KAN, offline, behind the same protocol as DP/KP.

    python recipes/bet_offline.py [model.name=bet_groupkan] [model.preset=paper] [bet.num_bins=32]

Config: kan_policy/agents/training/configs/bet_offline.yaml (same as ``kan-policy train bet``).
"""

from kan_policy.agents.training.hydra_entry import hydra_main

main = hydra_main("bet_offline")

if __name__ == "__main__":
    main()
