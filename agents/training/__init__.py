"""Offline training as library code: the config schema, the run assembly and its entry points.

``offline_run.run(cfg)`` trains one variant from a validated config (demonstrations -> window
buffer -> loss -> optimizer/EMA -> Trainer with hooks -> snapshots -> test evaluation);
``hydra_entry.compose_config`` builds that config from a variant's YAML (shipped in
``configs/``) and ``key=value`` overrides, as ``kan-policy train`` does.
"""
