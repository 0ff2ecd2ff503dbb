"""IBC (Implicit Behavioural Cloning, DFO) and IBC+Group-KAN, offline, behind the DP/KP protocol.

    python recipes/ibc_offline.py [model.name=ibc_groupkan] [model.preset=paper] [ibc.dfo_iters=3]

Config: kan_policy/agents/training/configs/ibc_offline.yaml (same as ``kan-policy train ibc``).
"""

from kan_policy.agents.training.hydra_entry import hydra_main

main = hydra_main("ibc_offline")

if __name__ == "__main__":
    main()
