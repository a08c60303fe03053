"""Policies: the Policy protocol, DQN, CE-DQN, baselines, training and checkpoints."""
