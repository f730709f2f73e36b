"""Detectors: AdapGraspNet, the -M baselines, matching, losses, the registry and the checkpoint format."""
