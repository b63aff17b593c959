"""Tests of the torch core (formation_env.torch_core) and its on-device PPO (agents.torch_ppo)."""
