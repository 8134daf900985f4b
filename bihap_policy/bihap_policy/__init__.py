"""Bi-Hap policy: DDPG + HER training (PyTorch, CPU), checkpoints and the policy node."""
