"""Push-T: Diffusion Policy's planar pushing task (env, scripted expert, importer, rendering)."""
