"""Policies: DQN, CE-DQN and its message format, baselines, training and checkpoints."""
