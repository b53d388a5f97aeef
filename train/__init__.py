"""Training scripts for the learned baselines (see the README's Training section)."""
