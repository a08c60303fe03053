"""The box world through the ecosystem's interfaces: a PettingZoo ``ParallelEnv``
(``pettingzoo``), a Gymnasium vector env (``gym_vector``) and a Stable-Baselines3
``VecEnv`` with its saved models as campaign policies (``sb3``)."""
